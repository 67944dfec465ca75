"""Comfort of the executed SDV motion, against nuPlan's ``ego_is_comfortable`` bounds.

The bounds are nuPlan's (and NAVSIM's) values: longitudinal acceleration in [-4.05, 2.40]
m/s^2, |lateral acceleration| <= 4.89 m/s^2, |longitudinal jerk| <= 4.13 m/s^3, |jerk
magnitude| <= 8.37 m/s^3, |yaw rate| <= 0.95 rad/s, |yaw acceleration| <= 1.93 rad/s^2.

Signals come from the executed states (what the SDV did, whoever drove it), sampled every
``dt``: the speed's and the unwrapped heading's derivatives by Savitzky-Golay filters, as in
nuPlan (windows: acceleration 7 samples of order 2, jerk 15 of order 2, yaw rate 5 of order
2, yaw acceleration 5 of order 3; odd windows, nuPlan uses 8 for the acceleration). Lateral
acceleration is speed times yaw rate; the jerk magnitude is the norm of the derivatives of
the longitudinal and lateral accelerations. A step is *comfortable* when every channel is
within its bound there.

Shapes: T executed steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.signal import savgol_filter

from lonplan.errors import ConfigError
from lonplan.geometry import FloatArray

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class ComfortBounds:
    """Per-channel comfort limits (SI units); ``NUPLAN`` holds nuPlan's values."""

    min_lon_accel_mps2: float = -4.05
    max_lon_accel_mps2: float = 2.40
    max_abs_lat_accel_mps2: float = 4.89
    max_abs_lon_jerk_mps3: float = 4.13
    max_abs_mag_jerk_mps3: float = 8.37
    max_abs_yaw_rate_radps: float = 0.95
    max_abs_yaw_accel_radps2: float = 1.93

    def __post_init__(self) -> None:
        if not self.min_lon_accel_mps2 < 0 < self.max_lon_accel_mps2:
            raise ConfigError(
                "ComfortBounds: need min_lon_accel_mps2 < 0 < max_lon_accel_mps2, got "
                f"{self.min_lon_accel_mps2}, {self.max_lon_accel_mps2}"
            )


NUPLAN_COMFORT = ComfortBounds()
"""nuPlan's ``ego_is_comfortable`` thresholds."""

CHANNELS: tuple[str, ...] = (
    "lon_accel",
    "lat_accel",
    "lon_jerk",
    "mag_jerk",
    "yaw_rate",
    "yaw_accel",
)


@dataclass(frozen=True, eq=False)
class ComfortSignals:
    """Executed kinematics per step (T,) and which steps keep each bound.

    Attributes:
        lon_accel_mps2 / lat_accel_mps2: accelerations along and across the heading.
        lon_jerk_mps3 / mag_jerk_mps3: longitudinal jerk and jerk magnitude.
        yaw_rate_radps / yaw_accel_radps2: heading rate and its derivative.
        within: channel name (``CHANNELS``) -> (T,) True where the bound holds.
    """

    lon_accel_mps2: FloatArray
    lat_accel_mps2: FloatArray
    lon_jerk_mps3: FloatArray
    mag_jerk_mps3: FloatArray
    yaw_rate_radps: FloatArray
    yaw_accel_radps2: FloatArray
    within: dict[str, BoolArray]

    @property
    def comfortable(self) -> BoolArray:
        """(T,) True where every channel is within its bound."""
        steps = len(self.lon_accel_mps2)
        ok = np.ones(steps, dtype=bool)
        for mask in self.within.values():
            ok &= mask
        return ok


def _derivative(x: FloatArray, window: int, order: int, deriv: int, dt_s: float) -> FloatArray:
    """Savitzky-Golay derivative; the window shrinks (odd, > order) for short signals."""
    n = len(x)
    w = min(window, n if n % 2 else n - 1)
    if w <= order:
        if deriv == 0:
            return x.copy()
        out = x.copy()
        for _ in range(deriv):
            out = np.gradient(out, dt_s) if len(out) > 1 else np.zeros_like(out)
        return out
    return np.asarray(
        savgol_filter(x, w, order, deriv=deriv, delta=dt_s, mode="interp"), dtype=np.float64
    )


def comfort_signals(
    speed_mps: npt.ArrayLike,
    heading_rad: npt.ArrayLike,
    dt_s: float,
    bounds: ComfortBounds = NUPLAN_COMFORT,
) -> ComfortSignals:
    """Comfort channels of an executed motion sampled every ``dt_s``.

    Args:
        speed_mps: (T,) speed along the heading.
        heading_rad: (T,) heading (wrapped or not; it is unwrapped here).
        dt_s: sampling interval.
        bounds: the limits.

    Returns:
        The channels and their per-step bound checks.

    Raises:
        ValueError: the inputs differ in length, are not finite, or ``dt_s <= 0``.
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    h = np.asarray(heading_rad, dtype=np.float64)
    if v.shape != h.shape or v.ndim != 1:
        raise ValueError(
            f"speed_mps and heading_rad must be (T,) arrays of one length, got {v.shape}, {h.shape}"
        )
    if not (np.isfinite(v).all() and np.isfinite(h).all()):
        raise ValueError("speed_mps and heading_rad must be finite")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    h = np.unwrap(h)
    lon_a = _derivative(v, 7, 2, 1, dt_s)
    yaw_rate = _derivative(h, 5, 2, 1, dt_s)
    yaw_accel = _derivative(h, 5, 3, 2, dt_s)
    lat_a = v * yaw_rate
    lon_j = _derivative(lon_a, 15, 2, 1, dt_s)
    lat_j = _derivative(lat_a, 15, 2, 1, dt_s)
    mag_j = np.hypot(lon_j, lat_j)
    b = bounds
    within = {
        "lon_accel": (lon_a >= b.min_lon_accel_mps2) & (lon_a <= b.max_lon_accel_mps2),
        "lat_accel": np.abs(lat_a) <= b.max_abs_lat_accel_mps2,
        "lon_jerk": np.abs(lon_j) <= b.max_abs_lon_jerk_mps3,
        "mag_jerk": mag_j <= b.max_abs_mag_jerk_mps3,
        "yaw_rate": np.abs(yaw_rate) <= b.max_abs_yaw_rate_radps,
        "yaw_accel": np.abs(yaw_accel) <= b.max_abs_yaw_accel_radps2,
    }
    return ComfortSignals(
        lon_accel_mps2=lon_a,
        lat_accel_mps2=lat_a,
        lon_jerk_mps3=lon_j,
        mag_jerk_mps3=mag_j,
        yaw_rate_radps=yaw_rate,
        yaw_accel_radps2=yaw_accel,
        within=within,
    )
