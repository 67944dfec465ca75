"""Path occupancy: an actor's candidate paths with a probability per cell (what LON predicts).

Also the actor's kinematic state at the prediction time (:class:`ActorState`), which the
timing of most likely paths starts from.

Shapes: P paths, K cells, R horizons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from lonplan.errors import SceneError
from lonplan.geometry import FloatArray
from lonplan.paths import LanePath
from lonplan.scene import ActorKind, Scene

ACCEL_WINDOW_S = 1.0
"""Acceleration along the heading is the least-squares slope of the speed over this window."""


@dataclass(frozen=True, eq=False)
class ActorState:
    """An actor's kinematic state at one time step, in the world frame.

    Attributes:
        kind: what the actor is (decides its acceleration and jerk limits in timing).
        xy_m: (2,) center position.
        heading_rad: heading, counter-clockwise from +x.
        speed_mps: speed along the heading (>= 0 for an actor moving forwards).
        accel_mps2: acceleration along the heading (the slope of the speed over the last
            ``ACCEL_WINDOW_S`` seconds of valid history; 0 with a single valid step).
        length_m / width_m: footprint size.
    """

    kind: ActorKind
    xy_m: FloatArray
    heading_rad: float
    speed_mps: float
    accel_mps2: float
    length_m: float
    width_m: float

    def __post_init__(self) -> None:
        xy = np.asarray(self.xy_m, dtype=np.float64)
        if xy.shape != (2,) or not np.isfinite(xy).all():
            raise SceneError(f"ActorState.xy_m must be a finite (2,) position, got {self.xy_m!r}")
        for name in ("heading_rad", "speed_mps", "accel_mps2"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise SceneError(f"ActorState.{name} must be finite, got {value}")
        for name in ("length_m", "width_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise SceneError(f"ActorState.{name} must be > 0, got {value}")
        set_ = object.__setattr__  # frozen: normalized copies are set once, here
        set_(self, "xy_m", xy)
        set_(self, "kind", ActorKind(self.kind))
        for name in ("heading_rad", "speed_mps", "accel_mps2", "length_m", "width_m"):
            set_(self, name, float(getattr(self, name)))


def actor_state(scene: Scene, actor_id: str, t_index: int) -> ActorState:
    """The actor's :class:`ActorState` at ``t_index`` from its track.

    Speed is the velocity's component along the heading (negative when reversing); the
    acceleration is the least-squares slope of that speed over the valid steps of the last
    ``ACCEL_WINDOW_S`` seconds (0 if there is only one).

    Raises:
        SceneError: unknown actor, bad ``t_index``, or the actor not observed there.
    """
    track = scene.track(actor_id)
    t = scene.check_t_index(t_index)
    if not track.valid[t]:
        raise SceneError(
            f"scene {scene.scene_id!r}: actor {actor_id!r} is not observed at t_index {t}"
        )
    times = scene.timestamps_s
    window = (times >= times[t] - ACCEL_WINDOW_S - 1e-9) & (np.arange(len(times)) <= t)
    steps = np.flatnonzero(window & track.valid)
    heading = track.heading_rad[steps]
    along = np.einsum(
        "ij,ij->i", track.velocity_mps[steps], np.stack([np.cos(heading), np.sin(heading)], 1)
    )
    accel = 0.0
    if len(steps) >= 2:
        dt = times[steps] - times[steps].mean()
        accel = float(np.dot(dt, along - along.mean()) / np.dot(dt, dt))
    return ActorState(
        kind=track.kind,
        xy_m=track.xy_m[t].copy(),
        heading_rad=float(track.heading_rad[t]),
        speed_mps=float(along[-1]),
        accel_mps2=accel,
        length_m=track.length_m,
        width_m=track.width_m,
    )


@dataclass(frozen=True, eq=False)
class PathOccupancy:
    """An actor's predicted occupancy along its candidate paths at one horizon.

    Attributes:
        actor_id / t_index: the actor-frame.
        horizon_s: the horizon of ``p``.
        paths: (P,) candidate paths.
        p: (P, K) occupancy probability of each cell within the horizon, shared cells
            averaged over their paths; 0 for invalid cells.
        p_by_horizon: (P, R, K) the same for every horizon the model predicts.
        horizons_s: (R,) those horizons.
        cell_keys: (P, K) cell identities (shared between paths).
        cell_valid: (P, K) False past dead ends.
        state: the actor's state at ``t_index`` (None where the producer has none).
    """

    actor_id: str
    t_index: int
    horizon_s: float
    paths: tuple[LanePath, ...]
    p: FloatArray = field(repr=False)
    p_by_horizon: FloatArray = field(repr=False)
    horizons_s: tuple[float, ...]
    cell_keys: npt.NDArray[np.int64] = field(repr=False)
    cell_valid: npt.NDArray[np.bool_] = field(repr=False)
    state: ActorState | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        shape = (len(self.paths), self.p.shape[1] if self.p.ndim == 2 else -1)
        for name in ("p", "cell_keys", "cell_valid"):
            got = getattr(self, name).shape
            if got != shape:
                raise ValueError(f"PathOccupancy.{name} must have shape {shape}, got {got}")
        if not np.isfinite(self.p).all() or (self.p < 0).any() or (self.p > 1).any():
            raise ValueError("PathOccupancy.p must be finite probabilities in [0, 1]")

    def unique_cells(self) -> dict[int, float]:
        """cell_key -> probability, over the valid cells."""
        keys = self.cell_keys[self.cell_valid]
        return dict(zip(keys.tolist(), self.p[self.cell_valid].tolist(), strict=True))
