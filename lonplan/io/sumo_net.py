"""SUMO road networks (``*.net.xml``) read into a :class:`LaneMap` with sumolib.

Shapes: L lane-shape vertices. Coordinates in metres in the SUMO network frame.

Mapping:

- Every normal lane and every internal (junction) lane becomes a :class:`Lane` whose id is
  the SUMO lane id; internal lanes have ``is_intersection=True``. Crossings and walking areas
  are skipped, and so are lanes that no road vehicle may use (sidewalks).
- Successors follow the connections: a lane's successor is the via (internal) lane of each
  outgoing connection, or the connection's target lane where it has no via; an internal
  lane's own connection leads to the next internal lane or to the target lane. Predecessors
  are the inverse. A skipped lane (a sidewalk, or an internal lane too short to have two
  distinct points) is spliced out: its predecessors lead to its successors.
- Right of way: the via lane of each connection into a junction gets ``yields_to``, the via
  lanes of the links that its link must give way to, from the junction's ``<request>``
  responses (SUMO's own junction logic: priority, right before left, and which links yield
  while green at a signal; the signal's states are the simulation's).
- Neighbours within an edge: SUMO's lane index 0 is the rightmost, so index ``i + 1`` is
  the left neighbour and ``i - 1`` the right one.
- Boundaries: the lane shape offset by +-width/2 along mitred vertex normals (the miter is
  capped at twice the half width, so sharp corners stay bounded).
- Kind: a lane that forbids passenger cars but allows buses is a bus lane, one that forbids
  both but allows bicycles is a bike lane, anything else is a vehicle lane.
- Drivable area: the union of the lane polygons and the junction shapes, cut into hole-free
  polygons (the AV2 map layout stores outer rings only, and a grid's blocks are holes).
"""

from __future__ import annotations

import os
import xml.sax
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.ops

from lonplan.errors import DataFormatError, MapError
from lonplan.geometry import FloatArray, drop_repeated_points
from lonplan.map.lane_map import Lane, LaneKind, LaneMap

ROAD_VEHICLE_CLASSES = frozenset(
    {
        "passenger",
        "private",
        "taxi",
        "bus",
        "coach",
        "delivery",
        "truck",
        "trailer",
        "motorcycle",
        "moped",
        "bicycle",
        "scooter",
        "emergency",
        "authority",
        "army",
        "vip",
        "evehicle",
        "custom1",
        "custom2",
    }
)
"""SUMO vehicle classes that drive on roads; a lane that allows none of them is skipped."""

DRIVABLE_SIMPLIFY_M = 0.05
"""Tolerance of the simplification of the drivable-area outline (drops collinear vertices)."""

_MAX_MITER = 2.0
_SKIPPED_FUNCTIONS = frozenset({"crossing", "walkingarea"})


def lane_boundaries(shape_m: FloatArray, width_m: float) -> tuple[FloatArray, FloatArray]:
    """Left and right boundaries (L,2) of a lane shape (L,2) of the given width.

    Each vertex moves by width/2 along the bisector of its segments' left normals, scaled by
    the miter factor 1 / cos(half the turn), capped at 2; at a full reversal the next
    segment's normal is used.
    """
    seg = np.diff(shape_m, axis=0)
    tangent = seg / np.linalg.norm(seg, axis=1, keepdims=True)
    seg_normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
    before = np.vstack([seg_normal[:1], seg_normal])  # normal of the segment ending here
    after = np.vstack([seg_normal, seg_normal[-1:]])  # normal of the segment starting here
    bisector = before + after
    norm = np.linalg.norm(bisector, axis=1, keepdims=True)
    reversed_ = norm[:, 0] < 1e-6
    normal = np.where(reversed_[:, None], after, bisector / np.where(norm > 0, norm, 1.0))
    cos_half = np.sum(normal * after, axis=1)
    scale = 1.0 / np.clip(cos_half, 1.0 / _MAX_MITER, 1.0)
    offset = normal * (0.5 * width_m * scale)[:, None]
    return shape_m + offset, shape_m - offset


def hole_free_polygons(
    geometry: shapely.Geometry, min_hole_area_m2: float = 1.0
) -> list[shapely.Polygon]:
    """Split a (multi)polygon into polygons without holes.

    Holes smaller than ``min_hole_area_m2`` (slivers between lane and junction polygons) are
    filled; every other hole is cut open by a vertical line through a point inside it, so
    each piece's boundary is one ring. Pieces come in a deterministic order (by bounds).
    """
    out: list[shapely.Polygon] = []
    parts = shapely.get_parts(geometry)
    while any(shapely.get_num_geometries(parts) > 1) or any(
        isinstance(p, shapely.GeometryCollection | shapely.MultiPolygon) for p in parts
    ):
        parts = shapely.get_parts(parts)  # flatten nested collections one level at a time
    for poly in parts:
        if not isinstance(poly, shapely.Polygon) or poly.is_empty or poly.area <= 0:
            continue
        holes = [ring for ring in poly.interiors if shapely.Polygon(ring).area >= min_hole_area_m2]
        if not holes:
            out.append(shapely.Polygon(poly.exterior))
            continue
        poly = shapely.Polygon(poly.exterior, holes)
        y0, y1 = poly.bounds[1] - 1.0, poly.bounds[3] + 1.0
        xs = sorted({shapely.Polygon(ring).representative_point().x for ring in holes})
        cuts = shapely.MultiLineString([[(x, y0), (x, y1)] for x in xs])
        for piece in shapely.get_parts(shapely.ops.split(poly, cuts)):
            if isinstance(piece, shapely.Polygon) and piece.area > 0:
                # A hole that a cut missed (numerically) is filled rather than lost as a ring.
                out.append(shapely.Polygon(piece.exterior))
    return sorted(out, key=lambda p: p.bounds)


def _lane_kind(allowed: Iterable[str]) -> LaneKind:
    allowed = set(allowed)
    if "passenger" in allowed:
        return LaneKind.VEHICLE
    if "bus" in allowed:
        return LaneKind.BUS
    if "bicycle" in allowed:
        return LaneKind.BIKE
    return LaneKind.VEHICLE


def read_sumo_net(net_xml_path: str | os.PathLike[str], map_id: str | None = None) -> LaneMap:
    """Read a SUMO network into a :class:`LaneMap` (see the module docstring for the mapping).

    Args:
        net_xml_path: a ``*.net.xml`` file (internal links included, i.e. built without
            ``--no-internal-links``; without them junctions have no lanes).
        map_id: name of the map; the file name without ``.net.xml`` by default.

    Raises:
        DataFormatError: the file is missing or not a SUMO network.
        MapError: no usable lane in the network.
    """
    import sumolib  # heavy import, only needed here

    path = Path(net_xml_path)
    if not path.is_file():
        raise DataFormatError(f"{path}: SUMO network file not found")
    try:
        net = sumolib.net.readNet(str(path), withInternal=True)
    except (
        SyntaxError,  # lxml's XMLSyntaxError, where sumolib parses with lxml
        xml.sax.SAXException,
        OSError,
        KeyError,
        ValueError,
        IndexError,
        AttributeError,
    ) as exc:
        raise DataFormatError(f"{path}: not a readable SUMO network ({exc})") from None
    if map_id is None:
        map_id = path.name.removesuffix(".xml").removesuffix(".net")

    lanes_by_id: dict[str, Any] = {}
    kept: dict[str, tuple[FloatArray, Any]] = {}
    for edge in net.getEdges(withInternal=True):
        if edge.getFunction() in _SKIPPED_FUNCTIONS:
            continue
        for lane in edge.getLanes():
            lid = lane.getID()
            lanes_by_id[lid] = lane
            if not ROAD_VEHICLE_CLASSES & set(lane.getPermissions()):
                continue
            shape = drop_repeated_points(np.asarray(lane.getShape(), dtype=np.float64)[:, :2])
            if len(shape) >= 2 and np.isfinite(shape).all():
                kept[lid] = (shape, lane)

    # Successor relation over every lane read, then splice out the lanes that were skipped.
    raw_succ: dict[str, list[str]] = {}
    for lid, lane in lanes_by_id.items():
        succ: list[str] = []
        for conn in lane.getOutgoing():
            nxt = conn.getViaLaneID() or conn.getToLane().getID()
            if nxt not in succ:
                succ.append(nxt)
        raw_succ[lid] = succ
    successors = {lid: _spliced(lid, raw_succ, kept) for lid in kept}
    predecessors: dict[str, list[str]] = {lid: [] for lid in kept}
    for lid, succ in successors.items():
        for nxt in succ:
            predecessors[nxt].append(lid)

    yields_to = _yields_to(net)
    lanes: list[Lane] = []
    polygons: list[shapely.Geometry] = []
    for lid, (shape, lane) in kept.items():
        edge = lane.getEdge()
        siblings = {ln.getIndex(): ln.getID() for ln in edge.getLanes()}
        index = lane.getIndex()
        left_id = siblings.get(index + 1)
        right_id = siblings.get(index - 1)
        width = float(lane.getWidth())
        left, right = lane_boundaries(shape, width)
        speed = float(lane.getSpeed())
        try:
            new = Lane(
                lane_id=lid,
                centerline_m=shape,
                left_boundary_m=left,
                right_boundary_m=right,
                successors=tuple(successors[lid]),
                predecessors=tuple(predecessors[lid]),
                left_neighbor=left_id if left_id in kept else None,
                right_neighbor=right_id if right_id in kept else None,
                is_intersection=edge.getFunction() == "internal",
                kind=_lane_kind(lane.getPermissions()),
                speed_limit_mps=speed if speed > 0 else None,
                yields_to=tuple(x for x in yields_to.get(lid, ()) if x in kept),
            )
        except MapError as exc:
            raise MapError(f"{path}: {exc}") from None
        lanes.append(new)
        # The sparse SUMO shape (not the 1 m stations) keeps the union small and fast.
        poly = shapely.Polygon(np.vstack([left, right[::-1]]))
        polygons.append(poly if poly.is_valid else shapely.make_valid(poly))
    if not lanes:
        raise MapError(f"{path}: no lane that a road vehicle may use")
    for node in net.getNodes():
        ring = node.getShape()
        if len(ring) >= 3:
            poly = shapely.Polygon(ring)
            polygons.append(poly if poly.is_valid else shapely.make_valid(poly))
    union = shapely.union_all(polygons)
    drivable = hole_free_polygons(shapely.simplify(union, DRIVABLE_SIMPLIFY_M))
    return LaneMap(lanes, map_id=map_id, drivable_areas=drivable)


def _yields_to(net: Any) -> dict[str, tuple[str, ...]]:
    """Junction-entry (via) lane -> the via lanes of the links its link gives way to.

    A link's ``<request>`` response holds a bit per link of the junction (link index
    ``j`` at position ``-(j + 1)``) for the links it must let pass first.
    """
    out: dict[str, tuple[str, ...]] = {}
    for node in net.getNodes():
        # sumolib reads the responses into Node._prohibits (index -> bits) and offers them
        # only through forbids(), which recomputes both link indices on every call.
        responses: dict[int, str] = getattr(node, "_prohibits", {})
        if not responses:
            continue
        via: dict[int, str] = {}
        for edge in node.getIncoming():
            for lane in edge.getLanes():
                for conn in lane.getOutgoing():
                    if conn.getViaLaneID() and conn.getJunction() is node:
                        index = node.getLinkIndex(conn)
                        if index >= 0:
                            via[index] = conn.getViaLaneID()
        for index, lane_id in via.items():
            bits = responses.get(index, "")
            out[lane_id] = tuple(
                via[j] for j in sorted(via) if j < len(bits) and bits[-(j + 1)] == "1"
            )
    return out


def _spliced(
    lane_id: str, raw_succ: dict[str, list[str]], kept: dict[str, tuple[FloatArray, Any]]
) -> list[str]:
    """Successors of ``lane_id`` among the kept lanes, looking through skipped ones."""
    out: list[str] = []
    stack = list(reversed(raw_succ.get(lane_id, [])))
    seen = {lane_id}
    while stack:
        nxt = stack.pop()
        if nxt in seen:
            continue
        seen.add(nxt)
        if nxt in kept:
            out.append(nxt)
        else:
            stack.extend(reversed(raw_succ.get(nxt, [])))
    return out
