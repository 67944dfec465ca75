"""Velocities from positions, for sources that record poses but no velocities.

Shapes: A actors, T timesteps. Positions in metres, times in seconds, velocities in metres
per second, all in the world frame. Steps are "consecutive" when both are valid and adjacent
on the time base; differences never bridge a gap in a track.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from lonplan.geometry import FloatArray

BoolArray = npt.NDArray[np.bool_]

SMOOTHING_WEIGHTS = (0.25, 0.5, 0.25)
"""Light smoothing of the differenced velocities: a [1, 2, 1] / 4 kernel over the valid
neighbours (renormalized where a neighbour is missing)."""


def _shift(arr: np.ndarray, offset: int, fill: float | bool) -> np.ndarray:
    """``out[:, t] = arr[:, t + offset]`` along axis 1, ``fill`` where that is off the end."""
    out = np.full_like(arr, fill)
    t = arr.shape[1]
    if offset > 0:
        out[:, : t - offset] = arr[:, offset:]
    elif offset < 0:
        out[:, -offset:] = arr[:, : t + offset]
    else:
        out[...] = arr
    return out


def velocity_from_positions(
    xy_m: FloatArray, valid: BoolArray, timestamps_s: FloatArray, smooth: bool = True
) -> FloatArray:
    """Finite-difference velocities of tracks on a common time base.

    Central differences where both neighbours are valid, one-sided where only one is, zero
    at isolated steps; then (``smooth``) a [1, 2, 1] / 4 average over valid neighbours.

    Args:
        xy_m: (A,T,2) positions; entries at invalid steps are ignored.
        valid: (A,T) True where the position was observed.
        timestamps_s: (T,) strictly increasing times.
        smooth: apply the light smoothing.

    Returns:
        (A,T,2) velocities, zero at invalid steps.
    """
    xy = np.asarray(xy_m, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool)
    ts = np.asarray(timestamps_s, dtype=np.float64)
    if xy.ndim != 3 or xy.shape[2] != 2 or ok.shape != xy.shape[:2] or ts.shape != xy.shape[1:2]:
        raise ValueError(
            f"expected xy_m (A,T,2), valid (A,T), timestamps_s (T,); got {xy.shape}, "
            f"{ok.shape}, {ts.shape}"
        )
    xy = np.where(ok[..., None], xy, 0.0)
    t_row = np.broadcast_to(ts, ok.shape)
    has_prev = ok & _shift(ok, -1, False)
    has_next = ok & _shift(ok, 1, False)
    # Each step's difference spans [lo, hi]: the neighbours where present, else the step itself.
    lo_xy = np.where(has_prev[..., None], _shift(xy, -1, 0.0), xy)
    hi_xy = np.where(has_next[..., None], _shift(xy, 1, 0.0), xy)
    lo_t = np.where(has_prev, _shift(t_row, -1, 0.0), t_row)
    hi_t = np.where(has_next, _shift(t_row, 1, 0.0), t_row)
    span_s = hi_t - lo_t
    moving = span_s > 0
    vel = np.zeros_like(xy)
    vel[moving] = (hi_xy[moving] - lo_xy[moving]) / span_s[moving][:, None]
    if smooth:
        w_prev, w_mid, w_next = SMOOTHING_WEIGHTS
        wp = np.where(has_prev, w_prev, 0.0)
        wn = np.where(has_next, w_next, 0.0)
        total = wp + w_mid + wn
        vel = (
            wp[..., None] * _shift(vel, -1, 0.0) + w_mid * vel + wn[..., None] * _shift(vel, 1, 0.0)
        ) / total[..., None]
    return np.where(ok[..., None], vel, 0.0)
