"""SUMO routes (edge sequences) as chains of lanes of a :class:`LaneMap` read from the net.

A SUMO lane id is its edge id, ``_`` and its index (internal junction lanes too:
``:J3_0_0`` belongs to the internal edge ``:J3_0``), so the map's lanes group by edge
without the network file. A route's lane chain follows the map's successors only (normal
lane -> internal lanes -> next route edge), so it is a path of the lane graph:

- Backwards over the route's edges, each lane gets its reach: the furthest route edge
  that successors lead to from it. Where the route needs a lane change on a later edge, the
  chain ends on the lanes that lead furthest (the next call, further along, goes on), so a
  junction that they still pass (a turn) is in the chain.
- The chain starts on the vehicle's lane where that lane reaches as far as any lane of its
  edge, else on the nearest (by lane index) lane that does: the planner then changes lanes
  at once. Inside a junction the chain follows the vehicle's internal lane, also on a
  multi-lane internal edge where a sibling lane leads further: a lane change there, inside
  the node, was measured to cost progress (closed loop, every predictor); it comes on the
  next edge instead.
- Between two edges, a connection whose target lane keeps that reach is taken; among
  several, the one with the smallest change of lane index.
- Only lanes of the vehicle's class are used (``kinds``; cars: vehicle lanes): SUMO's
  networks have bike lanes beside the car lanes, and a bike lane may be the one that
  leads to the next edge by successors.
- SUMO's lane of a vehicle is its front bumper's, so the chain also reaches back
  ``back_m`` (15 m) over the predecessors on the route: the box center may still be on the
  lane before.

Shapes: S stations along the chain.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from lonplan.geometry import FloatArray, arc_length, tangent_heading, wrap_angle
from lonplan.map.lane_map import LaneKind, LaneMap

_MAX_INTERNAL_HOPS = 6  # internal lanes in a row inside one junction (SUMO splits them)
# A node that joins two edges with a sharper turn than this is a junction (a turnaround).
_MAX_PASS_THROUGH_TURN_RAD = np.pi / 4
CAR_LANES = frozenset({LaneKind.VEHICLE})
"""The lanes a car (and a truck, van or motorcycle) drives on."""


def edge_of(lane_id: str) -> str:
    """The SUMO edge id of a lane id (``"E3_1"`` -> ``"E3"``, ``":J0_2_0"`` -> ``":J0_2"``)."""
    return lane_id.rsplit("_", 1)[0]


def node_of(internal_lane_id: str) -> str:
    """The SUMO node of an internal lane (``":J0_2_0"`` -> ``":J0"``, its internal edge's node)."""
    return edge_of(edge_of(internal_lane_id))


def pass_through_lanes(lane_map: LaneMap) -> frozenset[str]:
    """The internal lanes of the nodes that join just two edges: one enters, one leaves.

    SUMO splits an edge where its lane count changes (``C6B6`` -> ``:C6B6.36.90_0_0`` ->
    ``C6B6.36.90``). Such a node has internal lanes, but no traffic crosses or merges there:
    for driving it is open road, not a junction.
    """
    lanes = lane_map.lanes
    entering: dict[str, set[str]] = {}
    leaving: dict[str, set[str]] = {}
    sharp: set[str] = set()  # a dead end's turnaround also joins two edges: not open road
    for lid, lane in lanes.items():
        if not lane.is_intersection:
            continue
        node = node_of(lid)
        heading = tangent_heading(lane.centerline_m)
        if abs(float(wrap_angle(heading[-1] - heading[0]))) > _MAX_PASS_THROUGH_TURN_RAD:
            sharp.add(node)
        ins = entering.setdefault(node, set())
        outs = leaving.setdefault(node, set())
        for p in lane.predecessors:
            if p in lanes and not lanes[p].is_intersection:
                ins.add(edge_of(p))
            elif p in lanes and node_of(p) != node:
                ins.add(p)  # an internal lane of another node: never a pass-through
        for q in lane.successors:
            if q in lanes and not lanes[q].is_intersection:
                outs.add(edge_of(q))
            elif q in lanes and node_of(q) != node:
                outs.add(q)
    nodes = {
        n for n in entering if len(entering[n]) == 1 and len(leaving[n]) == 1 and n not in sharp
    }
    return frozenset(
        lid for lid, ln in lanes.items() if ln.is_intersection and node_of(lid) in nodes
    )


def lane_index_of(lane_id: str) -> int:
    """The SUMO lane index of a lane id (``"E3_1"`` -> 1); -1 where it has none."""
    tail = lane_id.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else -1


@dataclass(frozen=True, eq=False)
class LaneChain:
    """A lane sequence of the map that follows a route, and its centerline.

    Attributes:
        lane_ids: the lanes, each a successor of the one before.
        centerline_m: (S,2) the lanes' station centerlines concatenated (joints once).
        stations_s_m: (S,) arc length along ``centerline_m`` from the first lane's start.
        station_lane_index: (S,) index into ``lane_ids`` of each station's lane.
    """

    lane_ids: tuple[str, ...]
    centerline_m: FloatArray = field(repr=False)
    stations_s_m: FloatArray = field(repr=False)
    station_lane_index: npt.NDArray[np.int64] = field(repr=False)

    def station_speed_limit_mps(self, lane_map: LaneMap) -> FloatArray:
        """(S,) the speed limit of each station's lane, NaN where the map has none."""
        limits = np.array(
            [
                np.nan
                if lane_map.lanes[lid].speed_limit_mps is None
                else lane_map.lanes[lid].speed_limit_mps
                for lid in self.lane_ids
            ],
            dtype=np.float64,
        )
        return limits[self.station_lane_index] if len(limits) else np.zeros(0)

    @property
    def length_m(self) -> float:
        """Arc length of the chain."""
        return float(self.stations_s_m[-1]) if len(self.stations_s_m) else 0.0


class RouteLanes:
    """Lane chains of SUMO routes on one map (caches the per-edge lane groups).

    Args:
        lane_map: the map read from the SUMO network (:func:`lonplan.io.sumo_net.read_sumo_net`).
        kinds: the lane kinds the chains may use (the vehicle class's).
    """

    def __init__(self, lane_map: LaneMap, kinds: frozenset[LaneKind] = CAR_LANES) -> None:
        self.lane_map = lane_map
        self.kinds = frozenset(kinds)
        self._allowed = {lid for lid, ln in lane_map.lanes.items() if ln.kind in self.kinds}
        groups: dict[str, list[str]] = {}
        for lid in lane_map.lane_ids:
            if lid in self._allowed:
                groups.setdefault(edge_of(lid), []).append(lid)
        self._edge_lanes = {e: tuple(sorted(v, key=lane_index_of)) for e, v in groups.items()}
        self._links: dict[tuple[str, str], tuple[tuple[str, ...], ...]] = {}
        self._pass_through: frozenset[str] | None = None  # built at the first need

    def open_road_m(
        self,
        route_edges: Sequence[str],
        route_index: int,
        lane_id: str,
        position_m: float,
        max_m: float,
    ) -> tuple[float, float]:
        """Open road (outside junctions) behind and ahead of a point on a vehicle's lane.

        Open road is a normal lane or a pass-through node's internal lane
        (:func:`pass_through_lanes`). Ahead, it runs along the route's lane chain from the
        current lane on (no lane change); behind, over the predecessors, the shortest.

        Args:
            route_edges: the vehicle's route.
            route_index: the index of its current edge there (SUMO's ``getRouteIndex``).
            lane_id: the vehicle's lane.
            position_m: the point's arc length along that lane.
            max_m: the most either length needs to be (the walk stops there).

        Returns:
            (behind_m, ahead_m), both 0 where the lane is inside a junction or not in the map.
        """
        lane = self.lane_map.lanes.get(lane_id)
        if lane is None or not self._is_open(lane_id):
            return 0.0, 0.0
        # Lane ids only (no chain geometry): this runs at every step of the handover wait.
        forward = self._forward(route_edges, route_index, lane_id, max_m + position_m, True)
        # The chain starts on another lane where this one leaves the route: then only its rest.
        lane_ids = forward if forward[:1] == (lane_id,) else (lane_id,)
        ahead = -position_m
        for lid in lane_ids:
            if not self._is_open(lid) or ahead >= max_m:
                break
            ahead += self.lane_map.lanes[lid].length_m
        behind = min(max_m, self._open_behind(lane_id, position_m, max_m))
        return behind, float(np.clip(ahead, 0.0, max_m))

    def _is_open(self, lane_id: str) -> bool:
        if self._pass_through is None:
            self._pass_through = pass_through_lanes(self.lane_map)
        lane = self.lane_map.lanes[lane_id]
        return not lane.is_intersection or lane_id in self._pass_through

    def _open_behind(self, lane_id: str, position_m: float, max_m: float, hops: int = 4) -> float:
        preds = [p for p in self.lane_map.lanes[lane_id].predecessors if p in self.lane_map.lanes]
        if position_m >= max_m or hops == 0 or not preds:
            return position_m
        if not all(self._is_open(p) for p in preds):
            return position_m
        return position_m + min(
            self._open_behind(p, self.lane_map.lanes[p].length_m, max_m - position_m, hops - 1)
            for p in preds
        )

    def edge_lanes(self, edge_id: str) -> tuple[str, ...]:
        """Lanes of an edge in the map (by index); empty for an edge the map lacks."""
        return self._edge_lanes.get(edge_id, ())

    def links(self, lane_id: str, next_edge: str) -> tuple[tuple[str, ...], ...]:
        """Ways from a lane to a lane of ``next_edge``: internal lanes then the target lane."""
        key = (lane_id, next_edge)
        if key not in self._links:
            found: list[tuple[str, ...]] = []
            allowed = self._allowed
            stack: list[tuple[str, ...]] = [
                (s,) for s in self.lane_map.lane(lane_id).successors if s in allowed
            ]
            while stack:
                way = stack.pop()
                last = way[-1]
                if edge_of(last) == next_edge:
                    found.append(way)
                elif self.lane_map.lanes[last].is_intersection and len(way) <= _MAX_INTERNAL_HOPS:
                    succ = self.lane_map.lanes[last].successors
                    stack.extend((*way, s) for s in succ if s in allowed)
            self._links[key] = tuple(sorted(found, key=lambda w: (len(w), w)))
        return self._links[key]

    def chain(
        self,
        route_edges: Sequence[str],
        route_index: int,
        lane_id: str,
        max_length_m: float = float("inf"),
        back_m: float = 15.0,
        keep_lane: bool = False,
    ) -> LaneChain:
        """The lane chain of a vehicle on its route, from its current lane on.

        Args:
            route_edges: the route's edge ids.
            route_index: index of the vehicle's current edge in the route (SUMO's
                ``getRouteIndex``; on a junction's internal lane, the edge before it).
            lane_id: the vehicle's current lane (a normal or an internal lane).
            max_length_m: stop adding edges once the chain is this long.
            back_m: the chain starts this far behind the current lane's start (or less,
                where the route has no lane there).
            keep_lane: start on the current lane even where another lane of its edge
                reaches further (no lane change now): the chain then ends where the current
                lane leaves the route.

        Returns:
            The chain; at least the current lane where it is in the map, else empty.
        """
        forward = self._forward(route_edges, route_index, lane_id, max_length_m, keep_lane)
        if not forward:
            return _make_chain(self.lane_map, ())
        behind = self._behind(forward[0], route_edges, route_index, back_m)
        lanes = (*behind, *forward)
        for a, b in itertools.pairwise(lanes):
            assert b in self.lane_map.lanes[a].successors, f"route chain {a} -> {b}"
        return _make_chain(self.lane_map, lanes)

    def _behind(
        self, first: str, route_edges: Sequence[str], route_index: int, back_m: float
    ) -> tuple[str, ...]:
        """Predecessor lanes on the route, nearest last, up to ``back_m`` long."""
        wanted = {
            route_edges[i] for i in (route_index - 1, route_index) if 0 <= i < len(route_edges)
        }
        out: list[str] = []
        total, current = 0.0, first
        while total < back_m:
            preds = [p for p in self.lane_map.lanes[current].predecessors if p in self._allowed]
            if not preds:
                break
            on_route = [p for p in preds if edge_of(p) in wanted]
            internal = [p for p in preds if self.lane_map.lanes[p].is_intersection]
            feeding = [p for p in internal if self._fed_from(p, wanted)]
            pick = (on_route or feeding or internal or list(preds))[0]
            if pick in out or pick == first:
                break
            out.append(pick)
            total += self.lane_map.lanes[pick].length_m
            current = pick
        return tuple(reversed(out))

    def _fed_from(self, internal_lane: str, edges: set[str], depth: int = 4) -> bool:
        """Whether a junction's internal lane is reached from a lane of ``edges``.

        Back through the junction's other internal lanes: a turn that SUMO splits at an
        internal junction is two internal lanes in a row.
        """
        for q in self.lane_map.lanes[internal_lane].predecessors:
            if edge_of(q) in edges:
                return True
            lane = self.lane_map.lanes.get(q)
            if depth > 1 and lane is not None and lane.is_intersection:
                if self._fed_from(q, edges, depth - 1):
                    return True
        return False

    def _forward(
        self,
        route_edges: Sequence[str],
        route_index: int,
        lane_id: str,
        max_length_m: float,
        keep_lane: bool,
    ) -> tuple[str, ...]:
        edges = list(route_edges[max(route_index, 0) :])
        if lane_id not in self.lane_map.lanes:
            return ()
        prefix: tuple[str, ...] = ()
        on_internal = self.lane_map.lanes[lane_id].is_intersection or edge_of(lane_id) != (
            edges[0] if edges else None
        )
        if on_internal:
            # Inside a junction (SUMO's route index is the edge before it): reach the next
            # route edge through the internal lanes; no lane change is possible here.
            if len(edges) < 2:
                return (lane_id,)
            ways = self._ways_from_internal(lane_id, edges[1])
            if not ways:
                return (lane_id,)
            edges = self._within_length(edges[1:], max_length_m)
            reach = self._reach(edges)
            way = max(ways, key=lambda w: reach[0].get(w[-1], -1))  # stable: the first
            prefix = () if way == (lane_id,) else (lane_id, *way[:-1])
            start = way[-1]
            if start not in reach[0]:
                return (*prefix, start)
        else:
            edges = self._within_length(edges, max_length_m)
            reach = self._reach(edges)
            if not reach[0]:
                return (lane_id,)
            keep = keep_lane and lane_id in reach[0]
            start = lane_id if keep else _nearest_furthest(lane_id, reach[0])
        lanes = [*prefix, start]
        current, target = start, reach[0][start]
        for k in range(1, target + 1):
            ways = [w for w in self.links(current, edges[k]) if reach[k].get(w[-1]) == target]
            idx = lane_index_of(current)
            way = min(ways, key=lambda w: (abs(lane_index_of(w[-1]) - idx), len(w), w))
            lanes.extend(way)
            current = way[-1]
        return tuple(lanes)

    def _ways_from_internal(self, lane_id: str, next_edge: str) -> list[tuple[str, ...]]:
        if edge_of(lane_id) == next_edge:
            return [(lane_id,)]
        return list(self.links(lane_id, next_edge))

    def _within_length(self, edges: list[str], max_length_m: float) -> list[str]:
        total = 0.0
        for k, edge in enumerate(edges):
            lanes = self.edge_lanes(edge)
            if not lanes:
                return edges[:k] if k else edges[:1]
            total += self.lane_map.lanes[lanes[0]].length_m
            if total >= max_length_m:
                return edges[: k + 1]
        return edges

    def _reach(self, edges: list[str]) -> list[dict[str, int]]:
        """Per edge, each of its lanes' reach into ``edges``.

        The reach is the index of the furthest edge that successors lead to from the lane
        (its own edge's where none leads on).
        """
        n = len(edges)
        reach: list[dict[str, int]] = [{} for _ in range(n)]
        if not n:
            return reach
        reach[n - 1] = {lid: n - 1 for lid in self.edge_lanes(edges[n - 1])}
        for k in range(n - 2, -1, -1):
            after = reach[k + 1]
            reach[k] = {
                lid: max(
                    (after[w[-1]] for w in self.links(lid, edges[k + 1]) if w[-1] in after),
                    default=k,
                )
                for lid in self.edge_lanes(edges[k])
            }
        return reach


def chain_route_indices(
    chain: LaneChain, route_edges: Sequence[str], route_index: int
) -> npt.NDArray[np.int64]:
    """(lanes,) each chain lane's index in the route, as SUMO's ``getRouteIndex`` counts.

    ``route_index`` is that of the vehicle's edge when the chain was made (a normal lane's,
    as at the closed loop's handover). From the chain's first lane on that edge, a normal
    lane has its edge's index, found forward from the lane before's (so a route that passes
    an edge twice is counted in order), and an internal lane the index of the edge before
    it. The lanes before, the chain's reach behind the vehicle, have ``route_index - 1``:
    where no junction lane behind comes from the route's edge before, the chain reaches
    back through another approach, whose edge the route may pass later.
    """
    edge_now = route_edges[route_index] if 0 <= route_index < len(route_edges) else None
    first = next((j for j, lid in enumerate(chain.lane_ids) if edge_of(lid) == edge_now), 0)
    out = np.full(len(chain.lane_ids), max(route_index - 1, 0), dtype=np.int64)
    index = max(route_index, 0)
    for j in range(first, len(chain.lane_ids)):
        lane_id = chain.lane_ids[j]
        if not lane_id.startswith(":"):
            edge = edge_of(lane_id)
            index = next(
                (i for i in range(index, len(route_edges)) if route_edges[i] == edge), index
            )
        out[j] = index
    return out


class RoutePositionCheck:
    """SUMO's route position of a vehicle that lonplan moves, checked against its progress.

    ``vehicle.moveToXY`` with ``keepRoute=1`` maps the vehicle onto the closest lane
    anywhere ahead on its route (SUMO's ``moveToXYMap_matchingRoutePosition`` compares
    distances only). Where the route comes back through a junction that the vehicle is
    crossing, a lane of the later pass can be the closer one: SUMO's route index then jumps
    past the loop, and route lanes built from it turn the vehicle round onto the later pass.
    Here SUMO's (lane, route index) is taken where the index is within one edge of the
    index of the route chain's lane at the vehicle's progress, else the last (lane, index)
    so taken stands (SUMO maps the vehicle back once it has left the ambiguous spot).

    Args:
        chain: the whole route's lane chain (the one the progress is measured along), made
            from the vehicle's normal lane ``lane_id``.
        route_edges: the route's edges.
        lane_id: the vehicle's lane at the start.
        route_index: its route index there.
    """

    def __init__(
        self, chain: LaneChain, route_edges: Sequence[str], lane_id: str, route_index: int
    ) -> None:
        self.chain = chain
        self.indices = chain_route_indices(chain, route_edges, route_index)
        self.last = (lane_id, route_index)
        self.overrides = 0

    def check(self, lane_id: str, route_index: int, progress_s_m: float) -> tuple[str, int]:
        """The (lane, route index) to build the vehicle's route lanes from.

        Args:
            lane_id: SUMO's lane of the vehicle now.
            route_index: SUMO's route index now.
            progress_s_m: the vehicle's arc length along ``chain`` (searched near its last).
        """
        st = self.chain.stations_s_m
        if len(st) >= 2:
            station = min(int(np.searchsorted(st, progress_s_m)), len(st) - 1)
            expected = int(self.indices[self.chain.station_lane_index[station]])
            if abs(route_index - expected) > 1:
                self.overrides += 1
                return self.last
        self.last = (lane_id, route_index)
        return self.last


def _nearest_furthest(lane_id: str, reach: dict[str, int]) -> str:
    """The lane to start on among those of ``reach`` (lane id -> reach).

    ``lane_id`` where it reaches as far as any, else the nearest lane (by lane index, then
    id) that does: a lane change at once.
    """
    furthest = max(reach.values())
    if reach.get(lane_id) == furthest:
        return lane_id
    idx = lane_index_of(lane_id)
    best = [lid for lid, r in reach.items() if r == furthest]
    return min(best, key=lambda lid: (abs(lane_index_of(lid) - idx), lid))


def _make_chain(lane_map: LaneMap, lane_ids: tuple[str, ...]) -> LaneChain:
    pieces = [lane_map.lanes[lid].stations_xy_m for lid in lane_ids]
    if not pieces:
        return LaneChain((), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64))
    xy = np.vstack([pieces[0], *(p[1:] for p in pieces[1:])])
    lane = np.concatenate(
        [np.zeros(len(pieces[0]), dtype=np.int64)]
        + [np.full(len(p) - 1, i, dtype=np.int64) for i, p in enumerate(pieces) if i > 0]
    )
    keep = np.concatenate([[True], np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-6])
    xy = xy[keep]
    return LaneChain(lane_ids, xy, arc_length(xy), lane[keep])


def project_on_polyline(
    polyline_m: FloatArray, stations_s_m: FloatArray, point_m: FloatArray
) -> tuple[float, float]:
    """Arc length and signed lateral offset (left > 0) of a point's nearest polyline point."""
    if len(polyline_m) < 2:
        return 0.0, 0.0
    a, b = polyline_m[:-1], polyline_m[1:]
    seg = b - a
    seg_len2 = np.maximum(np.sum(seg * seg, axis=1), 1e-12)
    u = np.clip(np.sum((point_m - a) * seg, axis=1) / seg_len2, 0.0, 1.0)
    foot = a + seg * u[:, None]
    dist = np.linalg.norm(point_m - foot, axis=1)
    i = int(np.argmin(dist))
    s = float(stations_s_m[i] + u[i] * np.sqrt(seg_len2[i]))
    rel = point_m - foot[i]
    cross = seg[i, 0] * rel[1] - seg[i, 1] * rel[0]
    return s, float(np.sign(cross) * dist[i])
