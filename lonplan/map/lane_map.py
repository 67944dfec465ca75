"""HD lane maps: lanes with boundaries and topology, a networkx graph and an STRtree.

Shapes: L centerline vertices, S stations (the centerline densified to <= 1 m spacing).
Coordinates in metres in the world (map) frame.
"""

from __future__ import annotations

import dataclasses
import enum
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import numpy.typing as npt
import shapely

from lonplan.errors import MapError, MapWarning
from lonplan.geometry import FloatArray, arc_length, densify, drop_repeated_points

STATION_SPACING_M = 1.0
"""Centerlines are densified to this spacing so that boundaries and cells follow curves."""


class LaneKind(str, enum.Enum):
    """What a lane is for."""

    VEHICLE = "vehicle"
    BUS = "bus"
    BIKE = "bike"


def _as_polyline(value: object, lane_id: str, name: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MapError(f"lane {lane_id!r}: {name} is not a numeric array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise MapError(f"lane {lane_id!r}: {name} must have shape (L, 2), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise MapError(f"lane {lane_id!r}: {name} has NaN or infinite coordinates")
    arr = drop_repeated_points(arr)
    if len(arr) < 2:
        raise MapError(f"lane {lane_id!r}: {name} has fewer than two distinct points")
    return arr


def _match_boundary(boundary_m: FloatArray, stations_xy_m: FloatArray) -> FloatArray:
    """Nearest point (S,2) on a boundary polyline to each centerline station (S,2)."""
    line = shapely.linestrings(boundary_m)
    points = shapely.points(stations_xy_m)
    s = shapely.line_locate_point(line, points)
    return shapely.get_coordinates(shapely.line_interpolate_point(line, s))


@dataclass(frozen=True, eq=False)
class Lane:
    """One lane segment of an HD map.

    Attributes:
        lane_id: unique id within the map (strings for every source).
        centerline_m: (L,2) centerline in the driving direction.
        left_boundary_m: (Ll,2) left boundary, same direction.
        right_boundary_m: (Lr,2) right boundary, same direction.
        successors / predecessors: ids of the lanes that follow / precede this one.
        left_neighbor / right_neighbor: id of the adjacent lane in the same direction, if any.
        is_intersection: the lane lies inside a junction.
        kind: what the lane is for.
        speed_limit_mps: legal speed, where the source has one.
        yields_to: where this lane enters a junction, the junction-entry lanes of the links
            that its link must give way to (SUMO's junction logic, whatever controls the
            junction; a signal's red stops it besides); empty where it yields to none, does
            not enter a junction, or the source has no right of way.
        stations_s_m: (S,) arc length of the densified centerline (derived).
        stations_xy_m: (S,2) densified centerline (derived).
        stations_left_m / stations_right_m: (S,2) boundary points matched to the stations.
    """

    lane_id: str
    centerline_m: FloatArray
    left_boundary_m: FloatArray
    right_boundary_m: FloatArray
    successors: tuple[str, ...] = ()
    predecessors: tuple[str, ...] = ()
    left_neighbor: str | None = None
    right_neighbor: str | None = None
    is_intersection: bool = False
    kind: LaneKind = LaneKind.VEHICLE
    speed_limit_mps: float | None = None
    yields_to: tuple[str, ...] = ()
    stations_s_m: FloatArray = field(init=False, repr=False)
    stations_xy_m: FloatArray = field(init=False, repr=False)
    stations_left_m: FloatArray = field(init=False, repr=False)
    stations_right_m: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lid = self.lane_id
        if not isinstance(lid, str) or not lid:
            raise MapError(f"lane id must be a non-empty string, got {lid!r}")
        center = _as_polyline(self.centerline_m, lid, "centerline_m")
        left = _as_polyline(self.left_boundary_m, lid, "left_boundary_m")
        right = _as_polyline(self.right_boundary_m, lid, "right_boundary_m")
        if self.speed_limit_mps is not None and not (
            np.isfinite(self.speed_limit_mps) and self.speed_limit_mps > 0
        ):
            raise MapError(f"lane {lid!r}: speed_limit_mps must be > 0, got {self.speed_limit_mps}")
        stations = densify(center, STATION_SPACING_M)
        set_ = object.__setattr__  # frozen: derived fields are set once, here
        set_(self, "centerline_m", center)
        set_(self, "left_boundary_m", left)
        set_(self, "right_boundary_m", right)
        set_(self, "successors", tuple(str(x) for x in self.successors))
        set_(self, "predecessors", tuple(str(x) for x in self.predecessors))
        set_(self, "yields_to", tuple(str(x) for x in self.yields_to))
        set_(self, "kind", LaneKind(self.kind))
        set_(self, "stations_xy_m", stations)
        set_(self, "stations_s_m", arc_length(stations))
        set_(self, "stations_left_m", _match_boundary(left, stations))
        set_(self, "stations_right_m", _match_boundary(right, stations))

    @property
    def length_m(self) -> float:
        """Arc length of the centerline."""
        return float(self.stations_s_m[-1])

    @property
    def width_m(self) -> FloatArray:
        """(S,) lane width at each station."""
        return np.linalg.norm(self.stations_left_m - self.stations_right_m, axis=1)

    def polygon(self) -> shapely.Polygon:
        """Lane area: left boundary forward, right boundary back (made valid if it twists)."""
        ring = np.vstack([self.stations_left_m, self.stations_right_m[::-1]])
        poly = shapely.Polygon(ring)
        if not poly.is_valid:
            poly = shapely.make_valid(poly).buffer(0)
        return poly


class LaneMap:
    """An HD map: lanes by id, a successor graph and a spatial index.

    Construction validates (unique ids, geometry via :class:`Lane`) and drops references to
    lanes that do not exist, with a warning that names them; ``strict=True`` raises instead.
    Lanes are immutable; the map is not modified after construction.

    Attributes:
        map_id: name of the map (file stem, network name).
        lanes: lane id -> :class:`Lane`.
        graph: networkx ``DiGraph`` with an edge for each successor relation.
        drivable_areas: polygons of the drivable area, where the source has them.
        crosswalks: pedestrian-crossing polygons, where the source has them.
    """

    def __init__(
        self,
        lanes: Iterable[Lane],
        map_id: str = "map",
        drivable_areas: Iterable[shapely.Polygon] = (),
        crosswalks: Iterable[shapely.Polygon] = (),
        strict: bool = False,
    ) -> None:
        by_id: dict[str, Lane] = {}
        for lane in lanes:
            if lane.lane_id in by_id:
                raise MapError(f"map {map_id!r}: duplicate lane id {lane.lane_id!r}")
            by_id[lane.lane_id] = lane
        if not by_id:
            raise MapError(f"map {map_id!r}: has no lanes")
        self.map_id = map_id
        self.lanes: Mapping[str, Lane] = _drop_dangling(by_id, map_id, strict)
        self.drivable_areas: tuple[shapely.Polygon, ...] = tuple(drivable_areas)
        self.crosswalks: tuple[shapely.Polygon, ...] = tuple(crosswalks)
        self.lane_ids: tuple[str, ...] = tuple(self.lanes)
        self.graph = nx.DiGraph()
        self.graph.add_nodes_from(self.lane_ids)
        self.graph.add_edges_from(
            (lane.lane_id, succ) for lane in self.lanes.values() for succ in lane.successors
        )
        self.lane_polygons = np.array([lane.polygon() for lane in self.lanes.values()])
        self.center_lines = np.array(
            [shapely.linestrings(lane.stations_xy_m) for lane in self.lanes.values()]
        )
        self._index = {lid: i for i, lid in enumerate(self.lane_ids)}
        self.tree = shapely.STRtree(self.lane_polygons)

    def __len__(self) -> int:
        return len(self.lanes)

    def __repr__(self) -> str:
        return f"LaneMap({self.map_id!r}, {len(self)} lanes)"

    def lane(self, lane_id: str) -> Lane:
        """The lane with this id; :class:`MapError` if there is none."""
        try:
            return self.lanes[lane_id]
        except KeyError:
            raise MapError(f"map {self.map_id!r}: no lane {lane_id!r}") from None

    def index_of(self, lane_id: str) -> int:
        """Position of a lane in ``lane_ids`` (and in ``lane_polygons``, ``center_lines``)."""
        try:
            return self._index[lane_id]
        except KeyError:
            raise MapError(f"map {self.map_id!r}: no lane {lane_id!r}") from None

    def lanes_near(self, xy_m: FloatArray, radius_m: float) -> npt.NDArray[np.int64]:
        """Indices (sorted) of the lanes whose polygon lies within ``radius_m`` of a point (2,)."""
        point = shapely.Point(float(xy_m[0]), float(xy_m[1]))
        hits = self.tree.query(point, predicate="dwithin", distance=radius_m)
        return np.sort(np.asarray(hits, dtype=np.int64))

    def distance_to_lanes(self, xy_m: FloatArray) -> FloatArray:
        """Distance (N,) from each point (N,2) to the nearest lane polygon (0 inside one)."""
        points = shapely.points(np.asarray(xy_m, dtype=np.float64))
        _, dist = self.tree.query_nearest(points, return_distance=True, all_matches=False)
        return np.asarray(dist, dtype=np.float64)

    def bounds_m(self) -> tuple[float, float, float, float]:
        """(min_x, min_y, max_x, max_y) over all lanes."""
        b = shapely.total_bounds(self.lane_polygons)
        return float(b[0]), float(b[1]), float(b[2]), float(b[3])

    def has_branches(self) -> bool:
        """True when some lane has more than one successor (the graph forks)."""
        return any(len(lane.successors) > 1 for lane in self.lanes.values())


def _drop_dangling(by_id: dict[str, Lane], map_id: str, strict: bool) -> dict[str, Lane]:
    """Remove references to missing lanes (warn, or raise when strict)."""
    dangling: list[str] = []
    clean: dict[str, Lane] = {}
    for lid, lane in by_id.items():
        linked = (*lane.successors, *lane.predecessors, *lane.yields_to)
        missing = [x for x in linked if x not in by_id] + [
            x for x in (lane.left_neighbor, lane.right_neighbor) if x is not None and x not in by_id
        ]
        if missing:
            dangling.append(f"{lid} -> {', '.join(missing)}")
            lane = dataclasses.replace(
                lane,
                successors=tuple(x for x in lane.successors if x in by_id),
                predecessors=tuple(x for x in lane.predecessors if x in by_id),
                yields_to=tuple(x for x in lane.yields_to if x in by_id),
                left_neighbor=lane.left_neighbor if lane.left_neighbor in by_id else None,
                right_neighbor=lane.right_neighbor if lane.right_neighbor in by_id else None,
            )
        clean[lid] = lane
    if dangling:
        shown = "; ".join(dangling[:10]) + (" ..." if len(dangling) > 10 else "")
        message = f"map {map_id!r}: {len(dangling)} lanes reference missing lanes ({shown})"
        if strict:
            raise MapError(message)
        warnings.warn(message + "; those references were dropped", MapWarning, stacklevel=3)
    return clean
