"""Candidate lane paths and their cells (paper III-A, DESIGN section 4).

A *path* is a sequence of lanes without branching that starts at the actor's projection on
a lane within ``search_radius_m`` of its center and follows successors for
``num_cells * cell_length_m`` of arc length (192 m with the paper's values). Every branch is
its own path. Each path is cut into K cells of ``cell_length_m`` that span the lane's full
width; cells are polygons built from the lane boundaries, so they follow curves and lane
transitions.

Choices where the paper is silent (also in DESIGN section 4):

- Start lanes must allow the actor's kind and point within 90 degrees of its heading,
  strictly (a crossing lane at right angles is out); if that leaves none, every lane within
  the radius is kept (a vehicle reversing or mis-headed).
- Near a lane joint A -> B both lanes are within the radius. The actor would get [A, B, ...]
  and [B, ...]; we keep A when the actor projects inside A, else B (it has passed the joint).
- A cell is valid when at least half of it lies on the path (a dead end cuts the rest); the
  polygon of a cut cell ends at the dead end. Later cells are invalid.
- Two cells share a ``cell_key`` when their paths share the lane sequence up to the cell's
  end (the same start lane and offset, so the polygons are identical).
- At most ``max_paths`` paths (depth-first order); lane cycles end at the length limit.

Shapes: P paths, K cells per path, S stations along a path, V = 2 * vertices_per_cell_side
polygon vertices per cell. Coordinates in metres in the world frame.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely

from lonplan.config import PATHS_PAPER, PathConfig
from lonplan.errors import SceneError, SceneWarning
from lonplan.geometry import FloatArray, arc_length, interpolate
from lonplan.map.lane_map import LaneMap
from lonplan.scene import Scene

IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

_JOINT_TOL_M = 1e-3
_ALIGNED_EPS = 1e-6  # cos margin: a lane at exactly max_heading_diff_rad is not aligned
_MAX_LANES_PER_PATH = 512  # guards against a cycle of near-zero-length lanes


@dataclass(frozen=True, eq=False)
class LanePath:
    """One candidate path of an actor and its K cells.

    Attributes:
        lane_ids: lane sequence, first lane = the start lane.
        start_s_m: arc length of the actor's projection on the first lane.
        stations_s_m: (S,) arc length along the path, 0 at the projection.
        centerline_m: (S,2) path centerline.
        left_boundary_m / right_boundary_m: (S,2) lane boundaries matched to the stations.
        station_lane_index: (S,) index into ``lane_ids`` of the lane each station lies on.
        cell_vertices_m: (K,V,2) cell polygon rings: left boundary forward, right back.
        cell_polygons: (K,) shapely polygons of the cells (empty for invalid cells).
        cell_valid: (K,) False for cells past a dead end.
        cell_keys: (K,) identity of each cell, shared with the actor's other paths where they
            share the lane sequence up to the cell's end.
        length_m: arc length of the path (<= K * cell_length_m; shorter at a dead end).
        cell_length_m: arc length of one cell.
        station_speed_limit_mps: (S,) speed limit of the lane each station lies on, NaN where
            the map has none (left out: NaN everywhere).
    """

    lane_ids: tuple[str, ...]
    start_s_m: float
    stations_s_m: FloatArray = field(repr=False)
    centerline_m: FloatArray = field(repr=False)
    left_boundary_m: FloatArray = field(repr=False)
    right_boundary_m: FloatArray = field(repr=False)
    station_lane_index: IntArray = field(repr=False)
    cell_vertices_m: FloatArray = field(repr=False)
    cell_polygons: npt.NDArray[np.object_] = field(repr=False)
    cell_valid: BoolArray = field(repr=False)
    cell_keys: IntArray = field(repr=False)
    length_m: float
    cell_length_m: float
    station_speed_limit_mps: FloatArray = field(default_factory=lambda: np.empty(0), repr=False)

    def __post_init__(self) -> None:
        s = len(self.stations_s_m)
        k = len(self.cell_valid)
        if np.size(self.station_speed_limit_mps) == 0 and s > 0:
            # frozen: the default (no limit known) is filled in once, here
            object.__setattr__(self, "station_speed_limit_mps", np.full(s, np.nan))
        checks = {
            "centerline_m": (self.centerline_m.shape, (s, 2)),
            "left_boundary_m": (self.left_boundary_m.shape, (s, 2)),
            "right_boundary_m": (self.right_boundary_m.shape, (s, 2)),
            "station_lane_index": (self.station_lane_index.shape, (s,)),
            "cell_polygons": (self.cell_polygons.shape, (k,)),
            "cell_keys": (self.cell_keys.shape, (k,)),
            "station_speed_limit_mps": (np.shape(self.station_speed_limit_mps), (s,)),
        }
        for name, (got, want) in checks.items():
            if got != want:
                raise ValueError(f"LanePath.{name} must have shape {want}, got {got}")
        if self.cell_vertices_m.ndim != 3 or self.cell_vertices_m.shape[0] != k:
            raise ValueError(
                f"LanePath.cell_vertices_m must be (K,V,2), got {self.cell_vertices_m.shape}"
            )

    @property
    def num_cells(self) -> int:
        """K, the number of cells."""
        return len(self.cell_valid)

    def cell_centers_m(self) -> FloatArray:
        """(K,2) centerline point at the middle of each cell (clamped to the path's end)."""
        s_mid = (np.arange(self.num_cells) + 0.5) * self.cell_length_m
        s_mid = np.minimum(s_mid, self.length_m)
        return np.stack(
            [np.interp(s_mid, self.stations_s_m, self.centerline_m[:, d]) for d in (0, 1)], axis=1
        )


@dataclass(frozen=True)
class _Start:
    lane: int  # index into the map's lanes
    s_m: float
    at_end: bool


def candidate_paths(
    scene: Scene, actor_id: str, t_index: int, config: PathConfig = PATHS_PAPER
) -> list[LanePath]:
    """The actor's candidate lane paths at ``t_index``, each cut into ``config.num_cells`` cells.

    Args:
        scene: the scene.
        actor_id: id of a track in the scene.
        t_index: index into ``scene.timestamps_s``; the actor must be observed there.
        config: path parameters (paper defaults: 2 m radius, 40 cells of 4.8 m).

    Returns:
        The paths (P of them, possibly none). An actor with no usable lane within the radius
        (off the map) gets no paths and a :class:`SceneWarning`; an actor whose kind uses no
        lanes (pedestrian, static) gets no paths silently.

    Raises:
        SceneError: unknown actor, bad ``t_index``, or the actor not observed at ``t_index``.
    """
    track = scene.track(actor_id)
    t = scene.check_t_index(t_index)
    if not track.valid[t]:
        raise SceneError(
            f"scene {scene.scene_id!r}: actor {actor_id!r} is not observed at t_index {t}"
        )
    if not track.kind.lane_kinds:
        return []
    starts = _start_lanes(
        scene.map, track.xy_m[t], float(track.heading_rad[t]), track.kind.lane_kinds, config
    )
    if not starts:
        warnings.warn(
            f"scene {scene.scene_id!r}: actor {actor_id!r} at t_index {t} has no "
            f"{track.kind.value} lane within {config.search_radius_m} m; it gets no paths",
            SceneWarning,
            stacklevel=2,
        )
        return []
    sequences = _roll_out(scene.map, starts, config)
    return _build_paths(scene.map, sequences, config)


def _start_lanes(
    lane_map: LaneMap,
    xy_m: FloatArray,
    heading_rad: float,
    lane_kinds: frozenset,
    config: PathConfig,
) -> list[_Start]:
    """Lanes near the actor, filtered by kind and direction, with joint duplicates removed."""
    near = [
        i
        for i in lane_map.lanes_near(xy_m, config.search_radius_m)
        if lane_map.lanes[lane_map.lane_ids[i]].kind in lane_kinds
    ]
    if not near:
        return []
    idx = np.asarray(near, dtype=np.int64)
    lines = lane_map.center_lines[idx]
    s = shapely.line_locate_point(lines, shapely.Point(float(xy_m[0]), float(xy_m[1])))
    lengths = shapely.length(lines)
    # Lane direction at the projection, from a short chord around it.
    ahead = shapely.get_coordinates(
        shapely.line_interpolate_point(lines, np.minimum(s + 0.5, lengths))
    )
    behind = shapely.get_coordinates(
        shapely.line_interpolate_point(lines, np.maximum(s - 0.5, 0.0))
    )
    d = ahead - behind
    lane_heading = np.arctan2(d[:, 1], d[:, 0])
    # Strictly within: on axis-aligned maps (SUMO grids) a junction's crossing lanes lie at
    # exactly 90 degrees, and one within the radius is no lane the actor follows.
    along = np.cos(lane_heading - heading_rad)
    aligned = along > math.cos(config.max_heading_diff_rad) + _ALIGNED_EPS
    if not aligned.any():
        aligned[:] = True
    starts = {
        int(i): _Start(int(i), float(si), bool(si >= li - _JOINT_TOL_M))
        for i, si, li, ok in zip(idx, s, lengths, aligned, strict=True)
        if ok
    }
    drop: set[int] = set()
    for start in starts.values():
        lane = lane_map.lanes[lane_map.lane_ids[start.lane]]
        for succ in lane.successors:
            j = lane_map.index_of(succ)
            if j in starts:
                drop.add(start.lane if start.at_end else j)
    return [st for i, st in starts.items() if i not in drop]


def _roll_out(
    lane_map: LaneMap, starts: list[_Start], config: PathConfig
) -> list[tuple[_Start, tuple[int, ...]]]:
    """Depth-first rollout along successors until the path is long enough or dead-ends."""
    total = config.path_length_m
    lengths = shapely.length(lane_map.center_lines)
    out: list[tuple[_Start, tuple[int, ...]]] = []
    seen: set[tuple[int, ...]] = set()
    for start in starts:
        stack: list[tuple[tuple[int, ...], float]] = [
            ((start.lane,), lengths[start.lane] - start.s_m)
        ]
        while stack and len(out) < config.max_paths:
            seq, covered = stack.pop()
            succ = lane_map.lanes[lane_map.lane_ids[seq[-1]]].successors
            if covered >= total or not succ or len(seq) >= _MAX_LANES_PER_PATH:
                if seq not in seen:
                    seen.add(seq)
                    out.append((start, seq))
                continue
            # Reversed so that the first successor is explored first (map order).
            for name in reversed(succ):
                j = lane_map.index_of(name)
                stack.append(((*seq, j), covered + lengths[j]))
    return out


def _build_paths(
    lane_map: LaneMap, sequences: list[tuple[_Start, tuple[int, ...]]], config: PathConfig
) -> list[LanePath]:
    if not sequences:
        return []
    cell = np.arange(config.num_cells)
    # Cell edges: n stations per cell side (before clamping to each path's end).
    s_cell_full = (cell[:, None] + np.linspace(0.0, 1.0, config.vertices_per_cell_side)) * (
        config.cell_length_m
    )
    key_of: dict[tuple[int, tuple[int, int], tuple[int, ...]], int] = {}
    pieces, vertices, valid, keys = [], [], [], []
    for start, seq in sequences:
        s, center, left, right, lane_index = _concatenate(
            lane_map, start, seq, config.path_length_m
        )
        length = float(s[-1])
        s_cell = np.minimum(s_cell_full, length)
        lft = np.stack([np.interp(s_cell, s, left[:, d]) for d in (0, 1)], axis=-1)
        rgt = np.stack([np.interp(s_cell, s, right[:, d]) for d in (0, 1)], axis=-1)
        vertices.append(np.concatenate([lft, rgt[:, ::-1]], axis=1))  # (K, V, 2)
        valid.append((cell + 0.5) * config.cell_length_m <= length + 1e-9)
        # Cell identity = start + lane sequence up to the lane holding the cell's end.
        end_station = np.searchsorted(s, np.minimum((cell + 1) * config.cell_length_m, length))
        end_lane = lane_index[np.minimum(end_station, len(s) - 1)].tolist()
        origin = (start.lane, round(start.s_m * 1000))
        prefixes = [seq[: j + 1] for j in range(len(seq))]
        keys.append(
            np.array(
                [
                    key_of.setdefault((k, origin, prefixes[j]), len(key_of))
                    for k, j in enumerate(end_lane)
                ],
                dtype=np.int64,
            )
        )
        pieces.append((s, center, left, right, lane_index, length))
    polygons = _cell_polygons(np.stack(vertices), np.stack(valid))
    return [
        LanePath(
            lane_ids=tuple(lane_map.lane_ids[i] for i in seq),
            start_s_m=start.s_m,
            stations_s_m=s,
            centerline_m=center,
            left_boundary_m=left,
            right_boundary_m=right,
            station_lane_index=lane_index,
            cell_vertices_m=vertices[i],
            cell_polygons=polygons[i],
            cell_valid=valid[i],
            cell_keys=keys[i],
            length_m=length,
            cell_length_m=config.cell_length_m,
            station_speed_limit_mps=_speed_limits(lane_map, seq, lane_index),
        )
        for i, ((start, seq), (s, center, left, right, lane_index, length)) in enumerate(
            zip(sequences, pieces, strict=True)
        )
    ]


def lane_starts(
    station_lane_index: IntArray, stations_s_m: FloatArray, num_lanes: int
) -> FloatArray:
    """(num_lanes,) arc length of the first station on each lane of a lane sequence.

    ``station_lane_index`` (S,): the lane of each station, non-decreasing; a lane without a
    station (past the stations' end) gets the last station's arc length.
    """
    first = np.searchsorted(station_lane_index, np.arange(num_lanes))
    return np.asarray(stations_s_m, dtype=np.float64)[np.minimum(first, len(stations_s_m) - 1)]


def _cell_polygons(vertices: FloatArray, valid: npt.NDArray[np.bool_]) -> npt.NDArray[np.object_]:
    """(P,K) cell polygons of all paths at once from (P,K,V,2) vertices; empty where invalid.

    A cell that self-intersects (a tight curve's inner boundary folding over) is made valid.
    """
    polygons = np.full(valid.shape, shapely.Polygon(), dtype=object)
    made = shapely.polygons(vertices[valid])
    bad = ~shapely.is_valid(made)
    if bad.any():
        made[bad] = shapely.make_valid(made[bad])
    polygons[valid] = made
    return polygons


def _speed_limits(lane_map: LaneMap, seq: tuple[int, ...], lane_index: IntArray) -> FloatArray:
    """(S,) speed limit of the lane under each station, NaN where the map has none."""
    limits = np.array(
        [
            np.nan if (v := lane_map.lanes[lane_map.lane_ids[i]].speed_limit_mps) is None else v
            for i in seq
        ],
        dtype=np.float64,
    )
    return limits[lane_index]


def _concatenate(
    lane_map: LaneMap, start: _Start, seq: tuple[int, ...], max_length_m: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, IntArray]:
    """Stations of the lane sequence from the start projection on, up to ``max_length_m``.

    Returns arc length (S,), centerline, left and right boundary (S,2 each), lane index (S,).
    """
    centers: list[FloatArray] = []
    lefts: list[FloatArray] = []
    rights: list[FloatArray] = []
    owners: list[IntArray] = []
    for pos, lane_i in enumerate(seq):
        lane = lane_map.lanes[lane_map.lane_ids[lane_i]]
        ls, lc, ll, lr = (
            lane.stations_s_m,
            lane.stations_xy_m,
            lane.stations_left_m,
            lane.stations_right_m,
        )
        if pos == 0:
            # Begin exactly at the projection, then the stations after it.
            after = ls > start.s_m + 1e-6
            s0 = np.array([start.s_m])
            lc = np.vstack([interpolate(ls, lc, s0), lc[after]])
            ll = np.vstack([interpolate(ls, ll, s0), ll[after]])
            lr = np.vstack([interpolate(ls, lr, s0), lr[after]])
        elif centers and np.linalg.norm(lc[0] - centers[-1][-1]) < 1e-3:
            lc, ll, lr = lc[1:], ll[1:], lr[1:]  # the joint point is already there
        centers.append(lc)
        lefts.append(ll)
        rights.append(lr)
        owners.append(np.full(len(lc), pos, dtype=np.int64))
    center = np.vstack(centers)
    left, right = np.vstack(lefts), np.vstack(rights)
    lane_index = np.concatenate(owners)
    s = arc_length(center)
    if len(s) < 2:  # the actor projects onto the very end of a dead-end lane
        center = np.vstack([center, center[-1:]])
        left, right = np.vstack([left, left[-1:]]), np.vstack([right, right[-1:]])
        lane_index = np.concatenate([lane_index, lane_index[-1:]])
        s = np.array([0.0, 0.0])
    # Cut at the path length; one station past it keeps the interpolation exact.
    keep = min(len(s), int(np.searchsorted(s, max_length_m)) + 1)
    s = s[:keep]
    if s[-1] > max_length_m:
        stop = np.array([max_length_m])
        center = np.vstack([center[: keep - 1], interpolate(s, center[:keep], stop)])
        left = np.vstack([left[: keep - 1], interpolate(s, left[:keep], stop)])
        right = np.vstack([right[: keep - 1], interpolate(s, right[:keep], stop)])
        s = np.append(s[: keep - 1], max_length_m)
    else:
        center, left, right = center[:keep], left[:keep], right[:keep]
    return s, center, left, right, lane_index[: len(s)]
