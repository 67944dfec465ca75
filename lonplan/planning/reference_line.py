"""The ego's reference line: a Frenet frame along its route lanes, with the drivable corridor.

Route. On recorded logs the route is read from the SDV's own future (:func:`route_from_log`):
the lane under the SDV now (or the nearest within 3 m in its direction, where it is
between lane polygons), then, step by step, the successor lanes its future positions lie
in (found by a short walk along successors, so that skipped short lanes are kept), then the
straightest successors until the route is long enough. A lane change in the log keeps the
route on the original chain; the corridor (below) includes the neighbour lanes, so the path
QP may still use them. In simulation the caller passes the route's lane ids.

Frame. The chained centerlines, without the points where they turn back (degenerate
joints), extended straight at both ends (behind the route by
``back_m``, past it by ``ahead_m``, so that points near the ends project cleanly), are
smoothed by a cubic smoothing spline in x(s) and y(s) (scipy's ``make_smoothing_spline``,
``lam`` = ``_SMOOTHING_LAM_M3``). Map centerlines are polylines: SUMO's junction lanes turn
in steps of up to ~45 degrees and lane joints kink by ~7 degrees (median), so a frame
built on them hands the ego heading steps that it would drive as yaw-rate spikes. The
spline is C2: heading and curvature are continuous, read from its derivatives. It departs
from the centerline by at most ~0.3 m (in the tightest junction turns); the corridor is
measured from the smoothed line, so it stays exact. The smoothed line is then resampled
every 0.5 m of its own arc length: ``s`` is arc length from the first route lane's start
(where the smoothed line passes it), ``l`` the signed lateral offset (left positive).

Corridor. The lateral edges (left > 0 > right at each station) are the union of the
route lanes and their neighbours in the same direction (``left_neighbor`` /
``right_neighbor`` chains), each lane's boundaries projected into the frame over the
stretch of s that lane covers. Past the route's lanes the last edges are held.

Shapes: M stations of the line, N query points.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import shapely
from scipy.interpolate import make_smoothing_spline
from scipy.spatial import cKDTree

from lonplan.errors import MapError, SceneError
from lonplan.geometry import FloatArray, arc_length, drop_repeated_points, wrap_angle
from lonplan.map.lane_map import Lane, LaneKind, LaneMap
from lonplan.scene import Scene

STATION_SPACING_M = 0.5
_VEHICLE_LANES = frozenset({LaneKind.VEHICLE, LaneKind.BUS})
# A future position counts as on a lane when inside its polygon and heading within this.
_ROUTE_HEADING_TOL_RAD = np.deg2rad(60.0)
# Successor walk depth when the next future position is not in the current lane's successors.
_ROUTE_WALK_DEPTH = 4
# Lanes projected farther than this from the reference are not part of its corridor.
_CORRIDOR_MAX_OFFSET_M = 20.0
# Penalty of the centerline's smoothing spline (m^3): a length scale of lam^(1/4) ~ 1.5 m;
# 5 m^3 keeps the line within ~0.3 m of SUMO's tightest junction turns.
_SMOOTHING_LAM_M3 = 5.0
_JOINT_SLACK_M = 0.3
_NEAR_LANE_M = 3.0  # an SDV on no lane polygon starts on a lane within this


@dataclass(frozen=True, eq=False)
class ReferenceLine:
    """A Frenet frame along route lanes and the lateral corridor of drivable lanes.

    Attributes:
        lane_ids: the route's lanes, in driving order.
        s_m: (M,) arc length of the stations; 0 at the first route lane's start (negative on
            the straight extension behind it).
        xy_m: (M,2) station positions.
        heading_rad: (M,) tangent heading.
        kappa_1pm: (M,) signed curvature (left turns positive), smoothed.
        left_m / right_m: (M,) lateral corridor edges (left_m > 0 > right_m normally).
        speed_limit_mps: (M,) the route lane's speed limit (NaN where the map has none).
        route_start_s_m / route_end_s_m: where the route's lanes begin and end on s.
        lane_end_s_m: (L,) where each of the route's lanes ends on s (the last one at
            ``route_end_s_m``); a signal's stop line lies at its lane's end.
    """

    lane_ids: tuple[str, ...]
    s_m: FloatArray = field(repr=False)
    xy_m: FloatArray = field(repr=False)
    heading_rad: FloatArray = field(repr=False)
    kappa_1pm: FloatArray = field(repr=False)
    left_m: FloatArray = field(repr=False)
    right_m: FloatArray = field(repr=False)
    speed_limit_mps: FloatArray = field(repr=False)
    route_start_s_m: float
    route_end_s_m: float
    lane_end_s_m: FloatArray = field(repr=False)
    _tree: cKDTree = field(init=False, repr=False)

    def __post_init__(self) -> None:
        m = len(self.s_m)
        for name in ("xy_m", "heading_rad", "kappa_1pm", "left_m", "right_m", "speed_limit_mps"):
            arr = getattr(self, name)
            want = (m, 2) if name == "xy_m" else (m,)
            if arr.shape != want:
                raise ValueError(f"ReferenceLine.{name} must have shape {want}, got {arr.shape}")
        if np.shape(self.lane_end_s_m) != (len(self.lane_ids),):
            raise ValueError("ReferenceLine.lane_end_s_m must have one end per lane")
        object.__setattr__(self, "_tree", cKDTree(self.xy_m))

    @classmethod
    def from_lanes(
        cls,
        lane_map: LaneMap,
        lane_ids: Sequence[str],
        back_m: float = 30.0,
        ahead_m: float = 200.0,
    ) -> ReferenceLine:
        """The frame along consecutive route lanes (each a successor of the one before).

        Args:
            lane_map: the map.
            lane_ids: the route; :class:`MapError` if empty, unknown or not connected.
            back_m: length of the straight extension before the route's lanes.
            ahead_m: length of the straight extension after them.
        """
        lanes = check_route(lane_map, lane_ids)
        points = drop_repeated_points(np.vstack([ln.stations_xy_m for ln in lanes]), 0.05)
        points = _without_cusps(points)
        if len(points) < 2:
            raise MapError(f"map {lane_map.map_id!r}: route {list(lane_ids)} has no length")
        s_raw = arc_length(points)
        raw_len = float(s_raw[-1])
        u = np.arange(-back_m, raw_len + ahead_m + STATION_SPACING_M / 2, STATION_SPACING_M)
        s, xy, heading, kappa, s_of_u = _smoothed(u, _resample_extended(points, s_raw, u))
        route_len = float(np.interp(raw_len, u, s_of_u))
        # Lane starts on s: cumulative lane lengths along the chain (joints within 5 cm),
        # carried from the centerline's arc length to the smoothed line's.
        starts = np.concatenate([[0.0], np.cumsum([ln.length_m for ln in lanes])])
        starts = np.interp(starts * raw_len / max(starts[-1], 1e-9), u, s_of_u)
        which = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(lanes) - 1)
        limits = np.array(
            [np.nan if ln.speed_limit_mps is None else ln.speed_limit_mps for ln in lanes]
        )
        partial = cls(
            lane_ids=tuple(ln.lane_id for ln in lanes),
            s_m=s,
            xy_m=xy,
            heading_rad=heading,
            kappa_1pm=kappa,
            left_m=np.full(len(s), 1.8),
            right_m=np.full(len(s), -1.8),
            speed_limit_mps=limits[which],
            route_start_s_m=0.0,
            route_end_s_m=route_len,
            lane_end_s_m=starts[1:],
        )
        left, right = _corridor(partial, lane_map, lanes, which)
        return cls(
            lane_ids=partial.lane_ids,
            s_m=s,
            xy_m=xy,
            heading_rad=heading,
            kappa_1pm=kappa,
            left_m=left,
            right_m=right,
            speed_limit_mps=partial.speed_limit_mps,
            route_start_s_m=0.0,
            route_end_s_m=route_len,
            lane_end_s_m=partial.lane_end_s_m,
        )

    @property
    def length_m(self) -> float:
        """Arc length from the first station to the last."""
        return float(self.s_m[-1] - self.s_m[0])

    def project(
        self, points_m: FloatArray, s_window_m: tuple[float, float] | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Frenet coordinates (s (N,), l (N,)) of world points (N,2).

        The nearest station gives the segment; s and l are refined along its tangent.
        Points beyond the ends get s outside the stations' range. ``s_window_m = (lo, hi)``:
        only the stations with s in it count (all where none does), so that the corners of
        a box near two passes of a route that comes back near itself stay on one of them.
        """
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
        if s_window_m is not None:
            lo, hi = s_window_m
            window = np.flatnonzero((self.s_m >= lo) & (self.s_m <= hi))
            if len(window):
                d2 = ((pts[:, None, :] - self.xy_m[window][None, :, :]) ** 2).sum(axis=-1)
                return self._frenet_at(pts, window[np.argmin(d2, axis=1)])  # (N, M) above
        _, idx = self._tree.query(pts)
        return self._frenet_at(pts, np.asarray(idx, dtype=np.int64))

    def _frenet_at(
        self, pts: FloatArray, idx: npt.NDArray[np.int64]
    ) -> tuple[FloatArray, FloatArray]:
        """(s, l) (N,) of points (N,2), refined along the tangent of their stations (N,)."""
        d = pts - self.xy_m[idx]
        h = self.heading_rad[idx]
        c, sn = np.cos(h), np.sin(h)
        along = d[:, 0] * c + d[:, 1] * sn
        lateral = -d[:, 0] * sn + d[:, 1] * c
        return self.s_m[idx] + along, lateral

    def project_near(
        self, point_m: FloatArray, s_hint_m: float, heading_rad: float | None = None
    ) -> tuple[float, float]:
        """Frenet coordinates (s, l) of one world point (2,) on the stretch nearest ``s_hint_m``.

        A route may come back near itself (SUMO routes loop around blocks): the stations
        within 3 m of the nearest distance form one run of consecutive stations per pass;
        the nearest station of the pass closest in s to the hint is taken, so that the ego
        does not jump onto a later pass of its route. With the ego's ``heading_rad``, a pass
        that runs against it (by more than 90 degrees at its nearest station) is skipped
        while another is near: a route that turns back (a U-turn) passes the ego twice, in
        opposite directions, and only one of them is the way it drives.
        """
        pt = np.asarray(point_m, dtype=np.float64).reshape(2)
        d_min, _ = self._tree.query(pt)
        near = np.sort(
            np.asarray(self._tree.query_ball_point(pt, float(d_min) + 3.0), dtype=np.int64)
        )
        passes = np.split(near, np.flatnonzero(np.diff(near) > 1) + 1)
        nearest = np.array(
            [idx[np.argmin(np.linalg.norm(self.xy_m[idx] - pt, axis=1))] for idx in passes]
        )
        candidates = np.arange(len(passes))
        if heading_rad is not None:
            along = np.abs(wrap_angle(self.heading_rad[nearest] - heading_rad)) <= math.pi / 2
            if along.any():
                candidates = candidates[along]
        best = min(candidates, key=lambda i: float(np.min(np.abs(self.s_m[passes[i]] - s_hint_m))))
        s, lateral = self._frenet_at(pt[None], np.array([nearest[best]], dtype=np.int64))
        return float(s[0]), float(lateral[0])

    def to_world(self, s_m: FloatArray, l_m: FloatArray) -> FloatArray:
        """World points (N,2) of Frenet coordinates (N,) each (interpolated, clamped in s)."""
        s = np.asarray(s_m, dtype=np.float64)
        x = np.interp(s, self.s_m, self.xy_m[:, 0])
        y = np.interp(s, self.s_m, self.xy_m[:, 1])
        h = self.heading_at(s)
        lat = np.asarray(l_m, dtype=np.float64)
        return np.stack([x - np.sin(h) * lat, y + np.cos(h) * lat], axis=-1)

    def heading_at(self, s_m: FloatArray) -> FloatArray:
        """Heading (N,) at arc lengths (N,)."""
        return np.interp(s_m, self.s_m, np.unwrap(self.heading_rad))

    def kappa_at(self, s_m: FloatArray) -> FloatArray:
        """Curvature (N,) at arc lengths (N,)."""
        return np.interp(s_m, self.s_m, self.kappa_1pm)

    def corridor_at(self, s_m: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(left (N,), right (N,)) corridor edges at arc lengths (N,)."""
        return np.interp(s_m, self.s_m, self.left_m), np.interp(s_m, self.s_m, self.right_m)

    def speed_limit_at(self, s_m: FloatArray) -> FloatArray:
        """Route lane speed limit (N,) at arc lengths (N,) (NaN where none)."""
        idx = np.clip(np.searchsorted(self.s_m, s_m), 0, len(self.s_m) - 1)
        return self.speed_limit_mps[idx]


def check_route(lane_map: LaneMap, lane_ids: Sequence[str]) -> list[Lane]:
    """The route's lanes; :class:`MapError` if empty, unknown or not chained by successors."""
    if isinstance(lane_ids, str):
        raise MapError(f"route lanes must be a sequence of lane ids, got the string {lane_ids!r}")
    ids = [str(x) for x in lane_ids]
    if not ids:
        raise MapError(f"map {lane_map.map_id!r}: the route is empty (no lane ids)")
    lanes = [lane_map.lane(x) for x in ids]
    for a, b in itertools.pairwise(lanes):
        if b.lane_id not in a.successors:
            raise MapError(
                f"map {lane_map.map_id!r}: route lane {b.lane_id!r} is not a successor of "
                f"{a.lane_id!r} (successors: {list(a.successors)})"
            )
    return lanes


def _resample_extended(points: FloatArray, s_raw: FloatArray, s: FloatArray) -> FloatArray:
    """Points at arc lengths s along a polyline, straight extensions past both ends."""
    x = np.interp(s, s_raw, points[:, 0])
    y = np.interp(s, s_raw, points[:, 1])
    out = np.stack([x, y], axis=1)
    d0 = points[1] - points[0]
    d0 /= np.linalg.norm(d0)
    d1 = points[-1] - points[-2]
    d1 /= np.linalg.norm(d1)
    before = s < 0
    after = s > s_raw[-1]
    out[before] = points[0] + np.outer(s[before], d0)
    out[after] = points[-1] + np.outer(s[after] - s_raw[-1], d1)
    return out


def _without_cusps(points: FloatArray) -> FloatArray:
    """The polyline (K,2) without the points where it turns back (by more than 90 degrees).

    Degenerate joints do that: SUMO builds sub-metre edges at some junctions whose direction
    opposes their neighbours'; no smoothing can turn a reversal into a drivable line.
    """
    while len(points) > 2:
        d = np.diff(points, axis=0)
        cusp = np.einsum("ij,ij->i", d[:-1], d[1:]) < 0.0
        if not cusp.any():
            break
        # Drop the first cusp's point, then look again (a removal changes its neighbours).
        points = np.delete(points, int(np.argmax(cusp)) + 1, axis=0)
    return points


def _heading(xy: FloatArray) -> FloatArray:
    d = np.gradient(xy, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def _smoothed(
    u_m: FloatArray, xy_m: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The smoothing spline through centerline points (K,2) at raw arc lengths u (K,).

    Returns:
        s (M,): stations every ``STATION_SPACING_M`` of the smoothed line's arc length, 0
        where u = 0; their points (M,2), heading (M,) and signed curvature (M,); and the
        smoothed arc length at each u (K,), to carry raw positions over.
    """
    fx = make_smoothing_spline(u_m, xy_m[:, 0], lam=_SMOOTHING_LAM_M3)
    fy = make_smoothing_spline(u_m, xy_m[:, 1], lam=_SMOOTHING_LAM_M3)
    # Arc length of the spline on a grid 5x finer than the stations (cm-accurate).
    fine_u = np.linspace(u_m[0], u_m[-1], 5 * len(u_m) - 4)
    fine_s = arc_length(np.stack([fx(fine_u), fy(fine_u)], axis=1))
    fine_s -= np.interp(0.0, fine_u, fine_s)
    s_of_u = np.interp(u_m, fine_u, fine_s)
    start = math.ceil(fine_s[0] / STATION_SPACING_M) * STATION_SPACING_M
    s = np.arange(start, fine_s[-1] + 1e-9, STATION_SPACING_M)
    u = np.interp(s, fine_s, fine_u)
    dx, dy, ddx, ddy = fx(u, 1), fy(u, 1), fx(u, 2), fy(u, 2)
    xy = np.stack([fx(u), fy(u)], axis=1)
    heading = np.arctan2(dy, dx)
    kappa = (dx * ddy - dy * ddx) / np.maximum(np.hypot(dx, dy), 1e-9) ** 3
    return s, xy, heading, kappa, s_of_u


def _neighbour_chain(lane_map: LaneMap, lane: Lane) -> list[Lane]:
    """The lane's neighbours in the same direction, left and right, transitively."""
    out: list[Lane] = []
    for side in ("left_neighbor", "right_neighbor"):
        seen = {lane.lane_id}
        nxt = getattr(lane, side)
        while nxt is not None and nxt not in seen and nxt in lane_map.lanes:
            seen.add(nxt)
            neighbour = lane_map.lanes[nxt]
            if neighbour.kind in _VEHICLE_LANES:
                out.append(neighbour)
            nxt = getattr(neighbour, side)
    return out


def _corridor(
    ref: ReferenceLine, lane_map: LaneMap, lanes: list[Lane], which: np.ndarray
) -> tuple[FloatArray, FloatArray]:
    """Corridor edges (M,) each: the route lanes' and their neighbours' boundaries."""
    s = ref.s_m
    left = np.full(len(s), -np.inf)
    right = np.full(len(s), np.inf)
    members: dict[str, Lane] = {}
    for lane in lanes:
        members[lane.lane_id] = lane
        for n in _neighbour_chain(lane_map, lane):
            members.setdefault(n.lane_id, n)
    for lane in members.values():
        s_c, l_c = ref.project(lane.stations_xy_m)
        if np.abs(l_c).min() > _CORRIDOR_MAX_OFFSET_M:
            continue
        # Stations the lane covers (a little past its ends: joints leave cm gaps).
        inside = (s >= s_c.min() - _JOINT_SLACK_M) & (s <= s_c.max() + _JOINT_SLACK_M)
        if not inside.any():
            continue
        edges = []
        for boundary in (lane.stations_left_m, lane.stations_right_m):
            s_b, l_b = ref.project(boundary)
            order = np.argsort(s_b)
            edges.append(np.interp(s[inside], s_b[order], l_b[order]))
        lane_left, lane_right = np.maximum(edges[0], edges[1]), np.minimum(edges[0], edges[1])
        left[inside] = np.maximum(left[inside], lane_left)
        right[inside] = np.minimum(right[inside], lane_right)
    # Where no lane covers a station (the extensions), hold the route lane's edges.
    route_cover = np.isfinite(left) & np.isfinite(right) & (left > right)
    if not route_cover.any():
        half = np.mean([np.median(ln.width_m) for ln in lanes]) / 2
        return np.full(len(s), half), np.full(len(s), -half)
    idx = np.flatnonzero(route_cover)
    left = np.interp(s, s[idx], left[idx])
    right = np.interp(s, s[idx], right[idx])
    return np.maximum(left, 0.5), np.minimum(right, -0.5)


def _lanes_at(
    lane_map: LaneMap, xy: FloatArray, heading: float, radius_m: float = 0.0
) -> list[str]:
    """Vehicle lanes within ``radius_m`` of the point whose direction matches the heading."""
    point = shapely.Point(float(xy[0]), float(xy[1]))
    if radius_m > 0:
        hits = lane_map.tree.query(point, predicate="dwithin", distance=radius_m)
    else:
        hits = lane_map.tree.query(point, predicate="intersects")
    out = []
    for i in np.asarray(hits, dtype=np.int64):
        lane = lane_map.lanes[lane_map.lane_ids[i]]
        if lane.kind not in _VEHICLE_LANES:
            continue
        k = int(np.argmin(np.linalg.norm(lane.stations_xy_m - xy, axis=1)))
        k = min(k, len(lane.stations_xy_m) - 2)
        d = lane.stations_xy_m[k + 1] - lane.stations_xy_m[k]
        if abs(wrap_angle(np.arctan2(d[1], d[0]) - heading)) <= _ROUTE_HEADING_TOL_RAD:
            out.append(lane.lane_id)
    return out


def _lateral_distance(lane: Lane, xy: FloatArray) -> float:
    return float(np.min(np.linalg.norm(lane.stations_xy_m - xy, axis=1)))


def _walks_to(lane_map: LaneMap, start: str, targets: set[str]) -> list[list[str]]:
    """All shortest successor walks (excluding ``start``) that end in a lane of ``targets``."""
    frontier: list[list[str]] = [[start]]
    for _ in range(_ROUTE_WALK_DEPTH):
        found: list[list[str]] = []
        nxt: list[list[str]] = []
        for walk in frontier:
            for succ in lane_map.lanes[walk[-1]].successors:
                if succ in walk:
                    continue
                (found if succ in targets else nxt).append([*walk, succ])
        if found:
            return [w[1:] for w in found]
        frontier = nxt
    return []


def _straightest_successor(lane_map: LaneMap, lane: Lane) -> str | None:
    if not lane.successors:
        return None
    end_heading = _heading(lane.stations_xy_m)[-1]

    def turn(succ: str) -> float:
        h = _heading(lane_map.lanes[succ].stations_xy_m)
        return abs(float(wrap_angle(h[min(len(h) - 1, 10)] - end_heading)))

    return min(lane.successors, key=turn)


def route_from_log(
    scene: Scene,
    t_index: int,
    min_length_m: float = 200.0,
    lanes_cache: dict[int, set[str]] | None = None,
) -> tuple[str, ...]:
    """The SDV's route lanes from its recorded future (see the module docstring).

    Args:
        scene: a scene with an SDV.
        t_index: the current step.
        min_length_m: the route is extended along the straightest successors until it
            reaches this far past the SDV (or the map ends).
        lanes_cache: step -> lanes under the SDV at that step, kept by the caller across
            calls on the same scene (the planner replaying a log).

    Raises:
        SceneError: no SDV, the SDV is not observed at ``t_index`` or is on no lane.
    """
    if scene.sdv_id is None:
        raise SceneError(f"scene {scene.scene_id!r} has no SDV: pass route_lanes")
    t = scene.check_t_index(t_index)
    track = scene.track(scene.sdv_id)
    if not track.valid[t]:
        raise SceneError(f"scene {scene.scene_id!r}: the SDV is not observed at t_index {t}")
    lane_map = scene.map
    here = _lanes_at(lane_map, track.xy_m[t], float(track.heading_rad[t]))
    if not here:  # between lane polygons (junctions): the nearest lanes in its direction
        here = _lanes_at(lane_map, track.xy_m[t], float(track.heading_rad[t]), _NEAR_LANE_M)
    if not here:
        raise SceneError(
            f"scene {scene.scene_id!r}: the SDV at {track.xy_m[t].round(2).tolist()} "
            f"(t_index {t}) is on no lane in its direction; pass route_lanes"
        )
    xy0 = track.xy_m[t]
    current = min(here, key=lambda lid: _lateral_distance(lane_map.lanes[lid], xy0))
    cache = {} if lanes_cache is None else lanes_cache
    future = []
    for k in range(t + 1, scene.num_steps):
        if not track.valid[k]:
            continue
        if k not in cache:
            cache[k] = set(_lanes_at(lane_map, track.xy_m[k], float(track.heading_rad[k])))
        future.append(cache[k])
    # Where lanes overlap (a fork's first metres), the lane holding more of the future wins.
    votes = Counter(lane_id for cands in future for lane_id in cands)
    route = [current]
    for cands in future:
        if not cands or current in cands:
            continue
        walks = _walks_to(lane_map, current, cands)
        if not walks:
            continue  # a lane change or leaving the map: stay on the chain
        best: list[str] = max(walks, key=lambda w: votes[w[-1]])
        route += best
        current = route[-1]
    # Extend ahead until long enough past the SDV.
    ahead = -_s_on_lane(lane_map.lanes[route[0]], xy0)
    ahead += sum(lane_map.lanes[lid].length_m for lid in route)
    while ahead < min_length_m:
        succ = _straightest_successor(lane_map, lane_map.lanes[route[-1]])
        if succ is None or succ in route:
            break
        route.append(succ)
        ahead += lane_map.lanes[succ].length_m
    # One predecessor, so that the frame covers what is just behind the SDV.
    first = lane_map.lanes[route[0]]
    preds = [
        p
        for p in first.predecessors
        if p not in route and p in lane_map.lanes and first.lane_id in lane_map.lanes[p].successors
    ]
    if preds and _s_on_lane(first, xy0) < 30.0:
        route.insert(0, preds[0])
    return tuple(route)


def _s_on_lane(lane: Lane, xy: FloatArray) -> float:
    k = int(np.argmin(np.linalg.norm(lane.stations_xy_m - xy, axis=1)))
    return float(lane.stations_s_m[k])
