"""Hand-crafted actor and path features (paper III-D-1b/c, DESIGN section 6).

Actor features (``ACTOR_FEATURES``, one vector per actor-frame): speed, longitudinal
acceleration, yaw rate, heading variance over the past 3 s, mean speed over the past 3 s,
size, kind (one-hot), and the relation to the SDV (distance, relative speed, is-SDV).

Path features (``PATH_FEATURES``, one vector per path): the curvature profile along the path
at fixed arc lengths, the path's length, its intersections and branches ahead (count and
distance to the first), the start lane's width and speed limit, and the actor's
path-relative state (lateral offset, heading error, longitudinal and lateral velocity and
acceleration) now and 1, 2 and 3 s ago. Past positions are projected onto the path's
centerline extended backwards along its initial tangent, since the path starts at the
actor's current projection.

Features are float32; missing history (a track younger than 3 s) repeats the oldest known
state, so that every feature is finite. Normalization statistics are fitted on a training
split (:class:`FeatureNormalizer`) and saved with the model.

Shapes: P paths, T timesteps, F_a = len(ACTOR_FEATURES), F_p = len(PATH_FEATURES).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import shapely

from lonplan.errors import ConfigError, SceneError
from lonplan.geometry import FloatArray, wrap_angle
from lonplan.map.lane_map import LaneMap
from lonplan.paths import LanePath
from lonplan.scene import ActorKind, Scene, Track

Float32Array = npt.NDArray[np.float32]

HISTORY_S = 3.0
HISTORY_OFFSETS_S = (0.0, 1.0, 2.0, 3.0)
CURVATURE_STATIONS_M = (0.0, 5.0, 10.0, 20.0, 30.0, 45.0, 60.0, 80.0, 100.0, 130.0, 160.0, 190.0)
_CURVATURE_WINDOW_M = 4.0
_KINDS = (ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST, ActorKind.CYCLIST)

ACTOR_FEATURES: tuple[str, ...] = (
    "speed_mps",
    "accel_mps2",
    "yaw_rate_radps",
    "heading_var_3s",
    "mean_speed_3s_mps",
    "length_m",
    "width_m",
    *(f"kind_{k.value}" for k in _KINDS),
    "sdv_distance_m",
    "sdv_rel_speed_mps",
    "is_sdv",
)
PATH_FEATURES: tuple[str, ...] = (
    *(f"curvature_{s:g}m" for s in CURVATURE_STATIONS_M),
    "max_abs_curvature",
    "length_m",
    "valid_cells",
    "num_intersection_lanes",
    "dist_to_intersection_m",
    "num_branch_points",
    "dist_to_branch_m",
    "start_lane_width_m",
    "speed_limit_mps",
    "has_speed_limit",
    "num_lanes",
    *(
        f"{name}_{dt:g}s"
        for dt in HISTORY_OFFSETS_S
        for name in ("lat_offset_m", "heading_err_rad", "v_lon_mps", "v_lat_mps")
    ),
    "a_lon_mps2",
    "a_lat_mps2",
)
_FAR_M = 200.0  # distance feature value when there is no intersection / branch ahead


@dataclass(frozen=True)
class ActorFrameFeatures:
    """Features of one actor-frame.

    Attributes:
        actor: (F_a,) float32 actor features.
        paths: (P, F_p) float32 path features, one row per candidate path.
    """

    actor: Float32Array
    paths: Float32Array


def _history_steps(scene: Scene, track: Track, t: int) -> npt.NDArray[np.int64]:
    """Indices of the steps HISTORY_OFFSETS_S before t, falling back to the oldest valid."""
    steps = np.array(
        [t - round(dt / scene.dt_s) if scene.dt_s > 0 else t for dt in HISTORY_OFFSETS_S]
    )
    valid_before = np.flatnonzero(track.valid[: t + 1])
    oldest = valid_before[0]
    steps = np.maximum(steps, oldest)
    # Snap each to the nearest valid step at or after it (gaps in a track).
    pos = np.searchsorted(valid_before, steps)
    return valid_before[np.minimum(pos, len(valid_before) - 1)]


def actor_features(scene: Scene, actor_id: str, t_index: int) -> Float32Array:
    """(F_a,) features of the actor at ``t_index`` (see ``ACTOR_FEATURES``)."""
    track = scene.track(actor_id)
    t = scene.check_t_index(t_index)
    if not track.valid[t]:
        raise SceneError(
            f"scene {scene.scene_id!r}: actor {actor_id!r} not observed at t_index {t}"
        )
    dt = scene.dt_s if scene.dt_s > 0 else 0.1
    window = max(1, round(HISTORY_S / dt))
    lo = max(0, t - window)
    past = np.flatnonzero(track.valid[lo : t + 1]) + lo
    speed = track.speed_mps
    heading = np.unwrap(track.heading_rad[past])
    prev = int(_history_steps(scene, track, t)[1])  # about 1 s ago
    if prev != t:
        elapsed = scene.timestamps_s[t] - scene.timestamps_s[prev]
        accel = (speed[t] - speed[prev]) / elapsed
        yaw_rate = float(wrap_angle(track.heading_rad[t] - track.heading_rad[prev])) / elapsed
    else:
        accel = yaw_rate = 0.0
    kind = np.array([track.kind is k for k in _KINDS], dtype=np.float64)
    if (
        scene.sdv_id is not None
        and scene.sdv_id != actor_id
        and scene.tracks[scene.sdv_id].valid[t]
    ):
        sdv = scene.tracks[scene.sdv_id]
        sdv_dist = float(np.linalg.norm(sdv.xy_m[t] - track.xy_m[t]))
        sdv_rel = float(np.linalg.norm(sdv.velocity_mps[t] - track.velocity_mps[t]))
    else:
        sdv_dist, sdv_rel = _FAR_M, 0.0
    values = [
        speed[t],
        accel,
        yaw_rate,
        float(np.var(heading)) if len(heading) > 1 else 0.0,
        float(speed[past].mean()),
        track.length_m,
        track.width_m,
        *kind,
        min(sdv_dist, _FAR_M),
        sdv_rel,
        float(actor_id == scene.sdv_id),
    ]
    return np.asarray(values, dtype=np.float32)


def _curvature_at(path: LanePath, s_query_m: FloatArray) -> FloatArray:
    """Signed curvature (Q,) of the path centerline at arc lengths (Q,), by a chord window."""
    s = path.stations_s_m
    c = path.centerline_m
    lo = np.clip(s_query_m - _CURVATURE_WINDOW_M, 0.0, s[-1])
    hi = np.clip(s_query_m + _CURVATURE_WINDOW_M, 0.0, s[-1])
    mid = (lo + hi) / 2.0

    def at(q: FloatArray) -> FloatArray:
        return np.stack([np.interp(q, s, c[:, 0]), np.interp(q, s, c[:, 1])], axis=1)

    a, b, m = at(lo), at(hi), at(mid)
    h0 = np.arctan2((m - a)[:, 1], (m - a)[:, 0])
    h1 = np.arctan2((b - m)[:, 1], (b - m)[:, 0])
    span = hi - lo
    kappa = wrap_angle(h1 - h0) / np.maximum(span / 2.0, 1e-6)
    kappa[span < 1.0] = 0.0  # no curvature from a degenerate chord at the path's end
    return kappa


def _path_relative_state(
    paths: list[LanePath], track: Track, steps: npt.NDArray[np.int64]
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Lateral offset, heading error, v_lon, v_lat (each (P, len(steps))) relative to each path.

    All paths at once: shapely's operations broadcast the (P,1) lines against the (S,)
    positions.
    """
    lines = []
    for path in paths:
        c = path.centerline_m
        # Extend the centerline 50 m backwards along its first tangent, for past positions.
        d0 = c[min(1, len(c) - 1)] - c[0]
        norm = np.linalg.norm(d0)
        t0 = d0 / norm if norm > 1e-9 else np.array([1.0, 0.0])
        lines.append(shapely.linestrings(np.vstack([c[0] - 50.0 * t0, c])))
    line = np.asarray(lines, dtype=object)[:, None]  # (P,1)
    xy = track.xy_m[steps]  # (S,2)
    s_proj = shapely.line_locate_point(line, shapely.points(xy)[None, :]) - 50.0  # (P,S)

    def at(s_m: FloatArray) -> FloatArray:
        return shapely.get_coordinates(shapely.line_interpolate_point(line, s_m)).reshape(
            *s_m.shape, 2
        )

    tangent = at(s_proj + 50.0 + 0.5) - at(np.maximum(s_proj + 50.0 - 0.5, 0.0))
    tangent /= np.maximum(np.linalg.norm(tangent, axis=-1, keepdims=True), 1e-9)
    normal = np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)
    rel = xy - at(s_proj + 50.0)
    lateral = np.einsum("psj,psj->ps", rel, normal)
    path_heading = np.arctan2(tangent[..., 1], tangent[..., 0])
    heading_err = wrap_angle(track.heading_rad[steps] - path_heading)
    vel = track.velocity_mps[steps]
    v_lon = np.einsum("sj,psj->ps", vel, tangent)
    v_lat = np.einsum("sj,psj->ps", vel, normal)
    return lateral, heading_err, v_lon, v_lat


def _topology(lane_map: LaneMap, path: LanePath) -> tuple[int, float, int, float]:
    """(intersection lanes, distance to the first, branch points, distance to the first)."""
    # Arc length (from the projection) where each lane of the path starts.
    # A lane starts at the station before its first one: the joint with its predecessor
    # (the joint point itself is stored once, with the predecessor).
    first = np.searchsorted(path.station_lane_index, np.arange(len(path.lane_ids)))
    starts = path.stations_s_m[np.maximum(first - 1, 0)]
    starts[0] = 0.0
    in_path = np.unique(path.station_lane_index)
    lanes = [lane_map.lanes[path.lane_ids[i]] for i in in_path]
    inter = np.array([lane.is_intersection for lane in lanes])
    branch = np.array([len(lane.successors) > 1 for lane in lanes])
    lane_starts = starts[in_path]
    lane_ends = np.append(lane_starts[1:], path.length_m)
    dist_inter = float(lane_starts[inter][0]) if inter.any() else _FAR_M
    dist_branch = float(lane_ends[branch][0]) if branch.any() else _FAR_M
    return int(inter.sum()), dist_inter, int(branch.sum()), dist_branch


def path_features(scene: Scene, actor_id: str, t_index: int, paths: list[LanePath]) -> Float32Array:
    """(P, F_p) features of the actor's candidate paths at ``t_index`` (see ``PATH_FEATURES``)."""
    track = scene.track(actor_id)
    t = scene.check_t_index(t_index)
    if not paths:
        return np.zeros((0, len(PATH_FEATURES)), dtype=np.float32)
    steps = _history_steps(scene, track, t)
    rows = []
    stations = np.asarray(CURVATURE_STATIONS_M)
    relative = np.stack(_path_relative_state(paths, track, steps), axis=-1)  # (P,S,4)
    elapsed = max(scene.timestamps_s[steps[0]] - scene.timestamps_s[steps[1]], 1e-3)
    for path, rel in zip(paths, relative, strict=True):
        kappa = _curvature_at(path, stations)
        kappa_all = _curvature_at(path, np.arange(0.0, path.length_m, 2.0))
        n_inter, d_inter, n_branch, d_branch = _topology(scene.map, path)
        first = scene.map.lanes[path.lane_ids[0]]
        width = float(np.interp(path.start_s_m, first.stations_s_m, first.width_m))
        limit = first.speed_limit_mps
        vlon, vlat = rel[:, 2], rel[:, 3]
        a_lon = (vlon[0] - vlon[1]) / elapsed if steps[1] != steps[0] else 0.0
        a_lat = (vlat[0] - vlat[1]) / elapsed if steps[1] != steps[0] else 0.0
        history = rel.reshape(-1)  # (offset, quantity): lateral, heading error, v_lon, v_lat
        rows.append(
            np.concatenate(
                [
                    kappa,
                    [np.abs(kappa_all).max() if len(kappa_all) else 0.0],
                    [path.length_m, float(path.cell_valid.sum())],
                    [n_inter, d_inter, n_branch, d_branch],
                    [width, limit if limit is not None else 0.0, float(limit is not None)],
                    [len(path.lane_ids)],
                    history,
                    [a_lon, a_lat],
                ]
            )
        )
    return np.asarray(rows, dtype=np.float32)


def compute_features(
    scene: Scene, actor_id: str, t_index: int, paths: list[LanePath]
) -> ActorFrameFeatures:
    """Actor and path features of one actor-frame."""
    return ActorFrameFeatures(
        actor=actor_features(scene, actor_id, t_index),
        paths=path_features(scene, actor_id, t_index, paths),
    )


CONSTANT_REL_STD = 0.01
"""A feature whose training std is below this share of max(1, |mean|) counts as constant."""
Z_CLIP = 6.0
"""Standardized features are clipped to +-Z_CLIP, so that one out-of-range value from an
unfamiliar source (another map format, a sensor glitch) cannot dominate the network."""


@dataclass(frozen=True)
class FeatureNormalizer:
    """Per-feature standardization fitted on a training split, saved with the model.

    Features that were constant in training get std = inf (they standardize to 0);
    standardized values are clipped to +-``Z_CLIP``.

    Attributes:
        actor_mean / actor_std: (F_a,) statistics of the actor features.
        path_mean / path_std: (F_p,) statistics of the path features.
    """

    actor_mean: Float32Array
    actor_std: Float32Array
    path_mean: Float32Array
    path_std: Float32Array

    @staticmethod
    def fit(actor: Float32Array, paths: Float32Array) -> FeatureNormalizer:
        """Fit on training rows: actor (N, F_a), paths (M, F_p)."""
        if len(actor) == 0 or len(paths) == 0:
            raise ConfigError("cannot fit a feature normalizer on an empty training split")

        def stats(x: Float32Array) -> tuple[Float32Array, Float32Array]:
            x64 = x.astype(np.float64)
            mean, std = x64.mean(axis=0), x64.std(axis=0)
            # Constant in training (SUMO's fixed lane width): the model cannot have learnt
            # from it, so it standardizes to 0 everywhere (std = inf) instead of amplifying
            # whatever another source has there.
            constant = std <= CONSTANT_REL_STD * np.maximum(1.0, np.abs(mean))
            return mean.astype(np.float32), np.where(constant, np.inf, std).astype(np.float32)

        am, asd = stats(actor)
        pm, psd = stats(paths)
        return FeatureNormalizer(am, asd, pm, psd)

    def actor(self, x: Float32Array) -> Float32Array:
        """Standardize actor features (..., F_a), clipped to +-Z_CLIP."""
        return np.clip((x - self.actor_mean) / self.actor_std, -Z_CLIP, Z_CLIP).astype(np.float32)

    def path(self, x: Float32Array) -> Float32Array:
        """Standardize path features (..., F_p), clipped to +-Z_CLIP."""
        return np.clip((x - self.path_mean) / self.path_std, -Z_CLIP, Z_CLIP).astype(np.float32)

    def to_arrays(self) -> dict[str, Float32Array]:
        """Arrays for a checkpoint."""
        return {
            "actor_mean": self.actor_mean,
            "actor_std": self.actor_std,
            "path_mean": self.path_mean,
            "path_std": self.path_std,
        }

    @staticmethod
    def from_arrays(arrays: dict[str, np.ndarray]) -> FeatureNormalizer:
        """Inverse of :meth:`to_arrays`; checks the feature counts."""
        norm = FeatureNormalizer(
            np.asarray(arrays["actor_mean"], np.float32),
            np.asarray(arrays["actor_std"], np.float32),
            np.asarray(arrays["path_mean"], np.float32),
            np.asarray(arrays["path_std"], np.float32),
        )
        if norm.actor_mean.shape != (len(ACTOR_FEATURES),) or norm.path_mean.shape != (
            len(PATH_FEATURES),
        ):
            raise ConfigError(
                f"normalizer has {norm.actor_mean.shape} actor and {norm.path_mean.shape} path "
                f"features; this version computes {len(ACTOR_FEATURES)} and {len(PATH_FEATURES)}"
            )
        return norm
