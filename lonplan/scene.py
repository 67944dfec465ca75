"""Scenes: a lane map, the tracks of every actor on a common time base, and the SDV.

Shapes: T timesteps, A actors. Positions in metres in the world (map) frame; invalid steps
hold zeros and are marked False in ``valid`` (no NaN sentinels).
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from lonplan.errors import SceneError
from lonplan.geometry import FloatArray
from lonplan.map.lane_map import LaneKind, LaneMap


class ActorKind(str, enum.Enum):
    """What an actor is; decides default size and which lanes it may use."""

    VEHICLE = "vehicle"
    BUS = "bus"
    MOTORCYCLIST = "motorcyclist"
    CYCLIST = "cyclist"
    PEDESTRIAN = "pedestrian"
    STATIC = "static"
    UNKNOWN = "unknown"

    @property
    def lane_kinds(self) -> frozenset[LaneKind]:
        """Lane kinds this actor may drive in (none for pedestrians and static objects)."""
        return _LANE_KINDS[self]

    @property
    def default_size_m(self) -> tuple[float, float]:
        """(length, width) used where a source has no sizes (AV2 motion forecasting)."""
        return _DEFAULT_SIZE_M[self]


_VEHICLE_LANES = frozenset({LaneKind.VEHICLE, LaneKind.BUS})
_LANE_KINDS: dict[ActorKind, frozenset[LaneKind]] = {
    ActorKind.VEHICLE: _VEHICLE_LANES,
    ActorKind.BUS: _VEHICLE_LANES,
    ActorKind.MOTORCYCLIST: _VEHICLE_LANES,
    ActorKind.CYCLIST: frozenset({LaneKind.BIKE, LaneKind.VEHICLE, LaneKind.BUS}),
    ActorKind.PEDESTRIAN: frozenset(),
    ActorKind.STATIC: frozenset(),
    ActorKind.UNKNOWN: frozenset(),
}
# Typical sizes (length, width) in metres: a mid-size car, a city bus, a motorcycle, a bicycle.
_DEFAULT_SIZE_M: dict[ActorKind, tuple[float, float]] = {
    ActorKind.VEHICLE: (4.5, 1.9),
    ActorKind.BUS: (12.0, 2.55),
    ActorKind.MOTORCYCLIST: (2.2, 0.8),
    ActorKind.CYCLIST: (1.8, 0.6),
    ActorKind.PEDESTRIAN: (0.6, 0.6),
    ActorKind.STATIC: (1.0, 1.0),
    ActorKind.UNKNOWN: (1.0, 1.0),
}

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Track:
    """One actor's states on the scene's time base.

    Attributes:
        track_id: unique id within the scene.
        kind: actor kind.
        xy_m: (T,2) center position.
        heading_rad: (T,) heading, counter-clockwise from +x.
        velocity_mps: (T,2) velocity in the world frame.
        valid: (T,) True where the actor was observed; other entries hold zeros.
        length_m / width_m: footprint size (oriented rectangle).
    """

    track_id: str
    kind: ActorKind
    xy_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    velocity_mps: FloatArray = field(repr=False)
    valid: BoolArray = field(repr=False)
    length_m: float
    width_m: float

    def __post_init__(self) -> None:
        tid = self.track_id
        xy = np.asarray(self.xy_m, dtype=np.float64)
        heading = np.asarray(self.heading_rad, dtype=np.float64)
        vel = np.asarray(self.velocity_mps, dtype=np.float64)
        valid = np.asarray(self.valid, dtype=bool)
        t = len(valid)
        for name, arr, shape in (
            ("xy_m", xy, (t, 2)),
            ("heading_rad", heading, (t,)),
            ("velocity_mps", vel, (t, 2)),
        ):
            if arr.shape != shape:
                raise SceneError(f"track {tid!r}: {name} must have shape {shape}, got {arr.shape}")
            bad = ~np.isfinite(arr.reshape(t, -1)).all(axis=1) & valid
            if bad.any():
                raise SceneError(
                    f"track {tid!r}: {name} is NaN or infinite at valid steps "
                    f"{np.flatnonzero(bad)[:5].tolist()}"
                )
        for name, value in (("length_m", self.length_m), ("width_m", self.width_m)):
            if not (np.isfinite(value) and value > 0):
                raise SceneError(f"track {tid!r}: {name} must be > 0, got {value}")
        if not valid.any():
            raise SceneError(f"track {tid!r}: has no valid step")
        zero = ~valid
        set_ = object.__setattr__  # frozen: normalized copies are set once, here
        set_(self, "xy_m", np.where(zero[:, None], 0.0, xy))
        set_(self, "heading_rad", np.where(zero, 0.0, heading))
        set_(self, "velocity_mps", np.where(zero[:, None], 0.0, vel))
        set_(self, "valid", valid)
        set_(self, "kind", ActorKind(self.kind))
        set_(self, "length_m", float(self.length_m))
        set_(self, "width_m", float(self.width_m))

    @property
    def speed_mps(self) -> FloatArray:
        """(T,) speed; 0 at invalid steps."""
        return np.linalg.norm(self.velocity_mps, axis=1)

    def valid_indices(self) -> npt.NDArray[np.int64]:
        """Indices of the valid steps."""
        return np.flatnonzero(self.valid)


@dataclass(frozen=True, eq=False)
class Scene:
    """A map, every actor's track on one time base, and which actor is the SDV.

    Attributes:
        scene_id: unique name of the scene.
        map: the lane map.
        timestamps_s: (T,) strictly increasing times in seconds.
        tracks: track id -> :class:`Track`, each with T steps.
        sdv_id: id of the self-driving vehicle's track (None where a source has none).
        source: where the scene was read from (a path), for messages.
    """

    scene_id: str
    map: LaneMap
    timestamps_s: FloatArray = field(repr=False)
    tracks: Mapping[str, Track] = field(repr=False)
    sdv_id: str | None = None
    source: str = ""
    _ids: tuple[str, ...] = field(init=False, repr=False)
    _dt_s: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        ts = np.asarray(self.timestamps_s, dtype=np.float64)
        where = f"scene {self.scene_id!r}" + (f" ({self.source})" if self.source else "")
        if ts.ndim != 1 or len(ts) < 1:
            raise SceneError(f"{where}: timestamps_s must be a non-empty (T,) array")
        if not np.isfinite(ts).all() or (np.diff(ts) <= 0).any():
            raise SceneError(f"{where}: timestamps_s must be finite and strictly increasing")
        for tid, track in self.tracks.items():
            if tid != track.track_id:
                raise SceneError(f"{where}: track stored as {tid!r} has id {track.track_id!r}")
            if len(track.valid) != len(ts):
                raise SceneError(
                    f"{where}: track {tid!r} has {len(track.valid)} steps, scene has {len(ts)}"
                )
        if self.sdv_id is not None and self.sdv_id not in self.tracks:
            raise SceneError(f"{where}: SDV id {self.sdv_id!r} is not a track")
        object.__setattr__(self, "timestamps_s", ts)
        object.__setattr__(self, "_ids", tuple(self.tracks))
        object.__setattr__(self, "_dt_s", float(np.median(np.diff(ts))) if len(ts) > 1 else 0.0)

    @property
    def num_steps(self) -> int:
        """T, the number of timesteps."""
        return len(self.timestamps_s)

    @property
    def dt_s(self) -> float:
        """Median time step."""
        return self._dt_s

    @property
    def duration_s(self) -> float:
        """Time from the first to the last step."""
        return float(self.timestamps_s[-1] - self.timestamps_s[0])

    @property
    def track_ids(self) -> tuple[str, ...]:
        """All track ids, in the source's order."""
        return self._ids

    def track(self, track_id: str) -> Track:
        """The track with this id; :class:`SceneError` if there is none."""
        try:
            return self.tracks[track_id]
        except KeyError:
            raise SceneError(f"scene {self.scene_id!r}: no track {track_id!r}") from None

    def check_t_index(self, t_index: int) -> int:
        """Validate a time index (negative indices count from the end); returns it >= 0."""
        t = int(t_index)
        if t < 0:
            t += self.num_steps
        if not 0 <= t < self.num_steps:
            raise SceneError(
                f"scene {self.scene_id!r}: t_index {t_index} outside [0, {self.num_steps})"
            )
        return t

    def t_index_at(self, time_s: float) -> int:
        """Index of the step nearest to ``time_s`` seconds after the scene's first step."""
        return int(np.argmin(np.abs(self.timestamps_s - self.timestamps_s[0] - time_s)))

    def horizon_steps(self, horizon_s: float) -> int:
        """Number of steps that span ``horizon_s`` seconds at this scene's rate."""
        return round(horizon_s / self.dt_s) if self.dt_s > 0 else 0
