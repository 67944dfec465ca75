"""Deliberately straightforward reference implementations that lonplan is timed against.

Each function here computes the same result as a lonplan function, written the way a careful
engineer writes a first version: plain Python loops over rows, points, lanes and cells, with
scalar shapely calls. They are honest implementations (no sleeps, no needless copies, the
same libraries for parsing: pyarrow, json, commonroad-io), not strawmen; their outputs are
checked against lonplan's (:func:`assert_scene_agrees`, labels compared for equality), so a
speed-up is only reported for the same answer.

- :func:`ref_load` reads a source like :func:`lonplan.io.load_scenes`: rows via pyarrow's
  ``to_pylist()`` gathered into per-track lists; lanes densified, boundaries matched with one
  shapely projection per point, polygons, a successor graph and an STRtree.
- :func:`ref_paths_and_labels` does what :func:`lonplan.paths.candidate_paths` and
  :func:`lonplan.labels.occupancy_labels` do: a distance test per lane, a per-vertex loop to
  project the actor on each lane, cells built one at a time as shapely polygons from
  per-point interpolation, and labels from ``Polygon.intersects`` of every cell with every
  swept footprint in nested loops.
"""

from __future__ import annotations

import bisect
import itertools
import json
import logging
import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pyarrow.feather as feather
import pyarrow.parquet as pq
import shapely
from shapely.geometry import LineString, MultiPoint, Point, Polygon

from lonplan import paths as paths_module
from lonplan.config import PathConfig
from lonplan.io import av2_scenario
from lonplan.io.sources import Layout, Source
from lonplan.map.lane_map import LaneKind
from lonplan.scene import ActorKind, Scene

Pt = tuple[float, float]

STATION_SPACING_M = 1.0  # as lonplan.map.lane_map
REPEAT_TOL_M = 1e-6  # as lonplan.geometry.drop_repeated_points


# --- plain-Python polyline helpers ----------------------------------------------------------


def drop_repeated(points: list[Pt]) -> list[Pt]:
    """Consecutive points closer than 1e-6 m removed."""
    out = [points[0]] if points else []
    for p in points[1:]:
        q = out[-1]
        if math.hypot(p[0] - q[0], p[1] - q[1]) > REPEAT_TOL_M:
            out.append(p)
    return out


def cumulative_length(points: list[Pt]) -> list[float]:
    """Arc length at each point, 0 at the first."""
    s = [0.0]
    for a, b in itertools.pairwise(points):
        s.append(s[-1] + math.hypot(b[0] - a[0], b[1] - a[1]))
    return s


def densify(points: list[Pt], spacing: float) -> list[Pt]:
    """Points inserted so that no segment is longer than ``spacing`` (vertices kept)."""
    out: list[Pt] = []
    for a, b in itertools.pairwise(points):
        n = max(1, math.ceil(math.hypot(b[0] - a[0], b[1] - a[1]) / spacing))
        for i in range(n):
            f = i / n
            out.append((a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f))
    out.append(points[-1])
    return out


def interp(s: list[float], values: list[float], x: float) -> float:
    """Linear interpolation of ``values`` at ``x`` over increasing ``s``, clamped (np.interp)."""
    if x <= s[0]:
        return values[0]
    if x >= s[-1]:
        return values[-1]
    j = bisect.bisect_right(s, x) - 1
    slope = (values[j + 1] - values[j]) / (s[j + 1] - s[j])
    return slope * (x - s[j]) + values[j]


def interp_point(s: list[float], points: list[Pt], x: float) -> Pt:
    """The point at arc length ``x`` along a polyline with stations ``s``."""
    return (
        interp(s, [p[0] for p in points], x),
        interp(s, [p[1] for p in points], x),
    )


def project(points: list[Pt], px: float, py: float) -> float:
    """Arc length of the point of a polyline nearest to (px, py), one segment at a time."""
    best_d2, best_s, covered = math.inf, 0.0, 0.0
    for (ax, ay), (bx, by) in itertools.pairwise(points):
        dx, dy = bx - ax, by - ay
        seg2 = dx * dx + dy * dy
        seg = math.sqrt(seg2)
        u = 0.0 if seg2 == 0 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / seg2))
        qx, qy = ax + u * dx, ay + u * dy
        d2 = (px - qx) ** 2 + (py - qy) ** 2
        if d2 < best_d2:
            best_d2, best_s = d2, covered + u * seg
        covered += seg
    return best_s


def wrap(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def box(x: float, y: float, heading: float, length: float, width: float) -> list[Pt]:
    """Corners of an oriented box: front-left, rear-left, rear-right, front-right."""
    c, s = math.cos(heading), math.sin(heading)
    fx, fy = c * length / 2.0, s * length / 2.0
    lx, ly = -s * width / 2.0, c * width / 2.0
    return [
        (x + fx + lx, y + fy + ly),
        (x - fx + lx, y - fy + ly),
        (x - fx - lx, y - fy - ly),
        (x + fx - lx, y + fy - ly),
    ]


# --- maps -----------------------------------------------------------------------------------


@dataclass
class RefLane:
    """A lane as the reference builds it (the fields lonplan's ``Lane`` derives)."""

    lane_id: str
    centerline: list[Pt]
    left: list[Pt]
    right: list[Pt]
    successors: tuple[str, ...]
    predecessors: tuple[str, ...]
    left_neighbor: str | None
    right_neighbor: str | None
    is_intersection: bool
    kind: LaneKind
    speed_limit_mps: float | None
    stations_s: list[float]
    stations_xy: list[Pt]
    stations_left: list[Pt]
    stations_right: list[Pt]
    polygon: Any


@dataclass
class RefMap:
    """Lanes, successor graph, spatial index, drivable areas and crosswalks."""

    map_id: str
    lanes: dict[str, RefLane]
    graph: nx.DiGraph
    tree: shapely.STRtree
    drivable_areas: list[Any]
    crosswalks: list[Any]


def _match(boundary: list[Pt], stations: list[Pt]) -> list[Pt]:
    """The nearest boundary point to each station: one shapely projection per point."""
    line = LineString(boundary)
    out = []
    for x, y in stations:
        p = line.interpolate(line.project(Point(x, y)))
        out.append((p.x, p.y))
    return out


def build_lane(
    lane_id: str,
    centerline: list[Pt],
    left: list[Pt],
    right: list[Pt],
    successors: tuple[str, ...],
    predecessors: tuple[str, ...],
    left_neighbor: str | None,
    right_neighbor: str | None,
    is_intersection: bool,
    kind: LaneKind,
    speed_limit_mps: float | None,
) -> RefLane:
    """One lane: repeated points dropped, centerline densified to 1 m, boundaries matched."""
    center, left, right = drop_repeated(centerline), drop_repeated(left), drop_repeated(right)
    stations = densify(center, STATION_SPACING_M)
    s_left, s_right = _match(left, stations), _match(right, stations)
    polygon = Polygon(s_left + s_right[::-1])
    if not polygon.is_valid:
        polygon = shapely.make_valid(polygon).buffer(0)
    return RefLane(
        lane_id, center, left, right, successors, predecessors, left_neighbor, right_neighbor,
        is_intersection, kind, speed_limit_mps, cumulative_length(stations), stations, s_left,
        s_right, polygon,
    )  # fmt: skip


def build_map(
    lanes: list[RefLane], map_id: str, drivable: list[Any], crosswalks: list[Any]
) -> RefMap:
    """Dangling references dropped, then the successor graph and the STRtree."""
    by_id = {lane.lane_id: lane for lane in lanes}
    for lane in lanes:
        lane.successors = tuple(x for x in lane.successors if x in by_id)
        lane.predecessors = tuple(x for x in lane.predecessors if x in by_id)
        if lane.left_neighbor not in by_id:
            lane.left_neighbor = None
        if lane.right_neighbor not in by_id:
            lane.right_neighbor = None
    graph = nx.DiGraph()
    for lane in lanes:
        graph.add_node(lane.lane_id)
        for succ in lane.successors:
            graph.add_edge(lane.lane_id, succ)
    tree = shapely.STRtree([lane.polygon for lane in lanes])
    return RefMap(map_id, by_id, graph, tree, drivable, crosswalks)


def _av2_points(value: list[dict[str, float]]) -> list[Pt]:
    return [(float(p["x"]), float(p["y"])) for p in value]


def _midline(left: list[Pt], right: list[Pt]) -> list[Pt]:
    """Midline of two boundaries at equal arc-length fractions (AV2 sensor maps)."""
    left, right = drop_repeated(left), drop_repeated(right)
    s_left, s_right = cumulative_length(left), cumulative_length(right)
    num = max(len(left), len(right), math.ceil(max(s_left[-1], s_right[-1])) + 1)
    out = []
    for i in range(num):
        f = i / (num - 1)
        lx, ly = interp_point(s_left, left, f * s_left[-1])
        rx, ry = interp_point(s_right, right, f * s_right[-1])
        out.append((0.5 * (lx + rx), 0.5 * (ly + ry)))
    return out


_AV2_LANE_KIND = {"VEHICLE": LaneKind.VEHICLE, "BUS": LaneKind.BUS, "BIKE": LaneKind.BIKE}


def ref_read_av2_map(path: Path) -> RefMap:
    """An AV2 map JSON, one lane segment and one point at a time."""
    data = json.loads(path.read_text())
    lanes = []
    for key, seg in data["lane_segments"].items():
        left = _av2_points(seg["left_lane_boundary"])
        right = _av2_points(seg["right_lane_boundary"])
        center = _av2_points(seg["centerline"]) if "centerline" in seg else _midline(left, right)
        lanes.append(
            build_lane(
                str(seg.get("id", key)),
                center,
                left,
                right,
                tuple(str(x) for x in seg.get("successors") or ()),
                tuple(str(x) for x in seg.get("predecessors") or ()),
                None if seg.get("left_neighbor_id") is None else str(seg["left_neighbor_id"]),
                None if seg.get("right_neighbor_id") is None else str(seg["right_neighbor_id"]),
                bool(seg.get("is_intersection", False)),
                _AV2_LANE_KIND.get(str(seg.get("lane_type", "VEHICLE")).upper(), LaneKind.VEHICLE),
                seg.get("speed_limit_mps"),
            )
        )
    drivable = []
    for area in (data.get("drivable_areas") or {}).values():
        pts = _av2_points(area["area_boundary"])
        if len(pts) >= 3:
            poly = Polygon(pts)
            drivable.append(poly if poly.is_valid else shapely.make_valid(poly).buffer(0))
    crosswalks = []
    for cw in (data.get("pedestrian_crossings") or {}).values():
        poly = Polygon(_av2_points(cw["edge1"]) + _av2_points(cw["edge2"])[::-1])
        crosswalks.append(poly if poly.is_valid and poly.area > 0 else poly.convex_hull)
    map_id = path.stem.removeprefix("log_map_archive_")
    return build_map(lanes, map_id, drivable, crosswalks)


# --- scenes ---------------------------------------------------------------------------------


@dataclass
class RefTrack:
    """One actor's states on the scene's time base (lists of length T)."""

    track_id: str
    kind: ActorKind
    xy: list[Pt]
    heading: list[float]
    velocity: list[Pt]
    valid: list[bool]
    length_m: float
    width_m: float


@dataclass
class RefScene:
    """What the reference loaders produce."""

    scene_id: str
    map: RefMap
    timestamps_s: list[float]
    tracks: dict[str, RefTrack]
    sdv_id: str | None


_AV2_KIND = av2_scenario._KIND  # the type names of the AV2 format, not an algorithm


def _empty_track(track_id: str, kind: ActorKind, num_steps: int) -> RefTrack:
    return RefTrack(
        track_id,
        kind,
        [(0.0, 0.0)] * num_steps,
        [0.0] * num_steps,
        [(0.0, 0.0)] * num_steps,
        [False] * num_steps,
        0.0,
        0.0,
    )


def ref_load_av2_scenario(folder: Path) -> RefScene:
    """An AV2 motion-forecasting scenario: rows from ``to_pylist()``, per-track lists."""
    parquet = next(folder.glob("scenario_*.parquet"))
    lane_map = ref_read_av2_map(next(folder.glob("log_map_archive_*.json")))
    rows = pq.read_table(parquet).to_pylist()
    by_track: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_track.setdefault(str(row["track_id"]), []).append(row)
    first = rows[0]
    num_steps = max(int(r["timestep"]) for r in rows) + 1
    num_steps = max(num_steps, int(first.get("num_timestamps") or 0))
    step_s = 0.1
    if "start_timestamp" in first and "end_timestamp" in first and num_steps > 1:
        span_ns = float(first["end_timestamp"]) - float(first["start_timestamp"])
        step_s = span_ns / (num_steps - 1) / 1e9 if span_ns > 0 else 0.1
    tracks = {}
    for tid in sorted(by_track):
        track_rows = by_track[tid]
        kind = _AV2_KIND.get(str(track_rows[0]["object_type"]).lower(), ActorKind.UNKNOWN)
        track = _empty_track(tid, kind, num_steps)
        if "length_m" in first and "width_m" in first:
            track.length_m = float(track_rows[0]["length_m"])
            track.width_m = float(track_rows[0]["width_m"])
        else:
            track.length_m, track.width_m = kind.default_size_m
        for r in track_rows:
            k = int(r["timestep"])
            track.xy[k] = (float(r["position_x"]), float(r["position_y"]))
            track.heading[k] = float(r["heading"])
            track.velocity[k] = (float(r["velocity_x"]), float(r["velocity_y"]))
            track.valid[k] = True
        tracks[tid] = track
    return RefScene(
        parquet.stem.removeprefix("scenario_"),
        lane_map,
        [k * step_s for k in range(num_steps)],
        tracks,
        "AV" if "AV" in tracks else None,
    )


def _rotation(qw: float, qx: float, qy: float, qz: float) -> list[list[float]]:
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    w, x, y, z = qw / n, qx / n, qy / n, qz / n
    return [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]


def _apply(rot: list[list[float]], v: tuple[float, float, float]) -> tuple[float, float, float]:
    return (
        rot[0][0] * v[0] + rot[0][1] * v[1] + rot[0][2] * v[2],
        rot[1][0] * v[0] + rot[1][1] * v[1] + rot[1][2] * v[2],
        rot[2][0] * v[0] + rot[2][1] * v[1] + rot[2][2] * v[2],
    )


def finite_difference_velocity(track: RefTrack, timestamps_s: list[float]) -> None:
    """Central differences over valid neighbours, then a [1, 2, 1] / 4 smoothing, in place."""
    n = len(timestamps_s)
    raw: list[Pt] = [(0.0, 0.0)] * n
    has_prev = [k > 0 and track.valid[k] and track.valid[k - 1] for k in range(n)]
    has_next = [k < n - 1 and track.valid[k] and track.valid[k + 1] for k in range(n)]
    for k in range(n):
        if not track.valid[k]:
            continue
        lo = k - 1 if has_prev[k] else k
        hi = k + 1 if has_next[k] else k
        span = timestamps_s[hi] - timestamps_s[lo]
        if span > 0:
            raw[k] = (
                (track.xy[hi][0] - track.xy[lo][0]) / span,
                (track.xy[hi][1] - track.xy[lo][1]) / span,
            )
    for k in range(n):
        if not track.valid[k]:
            continue
        wp = 0.25 if has_prev[k] else 0.0
        wn = 0.25 if has_next[k] else 0.0
        prev = raw[k - 1] if k > 0 else (0.0, 0.0)
        nxt = raw[k + 1] if k < n - 1 else (0.0, 0.0)
        total = wp + 0.5 + wn
        track.velocity[k] = (
            (wp * prev[0] + 0.5 * raw[k][0] + wn * nxt[0]) / total,
            (wp * prev[1] + 0.5 * raw[k][1] + wn * nxt[1]) / total,
        )


def ref_load_av2_sensor_log(folder: Path) -> RefScene:
    """An AV2 sensor log: cuboids row by row into the city frame with the nearest ego pose."""
    from lonplan.io.av2_sensor import (
        AV_LENGTH_M,
        AV_REAR_AXLE_TO_CENTER_M,
        AV_WIDTH_M,
        CATEGORY_KIND,
    )

    lane_map = ref_read_av2_map(next((folder / "map").glob("log_map_archive_*.json")))
    ann = feather.read_table(folder / "annotations.feather").to_pylist()
    poses = sorted(
        feather.read_table(folder / "city_SE3_egovehicle.feather").to_pylist(),
        key=lambda r: r["timestamp_ns"],
    )
    pose_ns = [p["timestamp_ns"] for p in poses]
    stamps = sorted({r["timestamp_ns"] for r in ann})
    step_of = {ns: k for k, ns in enumerate(stamps)}
    timestamps_s = [(ns - stamps[0]) * 1e-9 for ns in stamps]
    city = []  # (rotation, translation) of city_from_ego at each step
    for ns in stamps:
        j = bisect.bisect_left(pose_ns, ns)
        j = min(j, len(poses) - 1)
        if j > 0 and abs(pose_ns[j - 1] - ns) < abs(pose_ns[j] - ns):
            j -= 1
        p = poses[j]
        city.append(
            (_rotation(p["qw"], p["qx"], p["qy"], p["qz"]), (p["tx_m"], p["ty_m"], p["tz_m"]))
        )
    n = len(stamps)
    rows_of: dict[str, list[dict[str, Any]]] = {}
    for r in ann:
        rows_of.setdefault(r["track_uuid"], []).append(r)

    ego = _empty_track("AV", ActorKind.VEHICLE, n)
    ego.length_m, ego.width_m = AV_LENGTH_M, AV_WIDTH_M
    for k, (rot, trans) in enumerate(city):
        heading = math.atan2(rot[1][0], rot[0][0])
        ego.xy[k] = (
            trans[0] + AV_REAR_AXLE_TO_CENTER_M * math.cos(heading),
            trans[1] + AV_REAR_AXLE_TO_CENTER_M * math.sin(heading),
        )
        ego.heading[k] = heading
        ego.valid[k] = True
    finite_difference_velocity(ego, timestamps_s)
    tracks = {"AV": ego}
    for tid in sorted(rows_of):
        rows = rows_of[tid]
        kind = CATEGORY_KIND.get(str(rows[0]["category"]).upper(), ActorKind.UNKNOWN)
        track = _empty_track(tid, kind, n)
        lengths, widths = [], []
        for r in rows:
            k = step_of[r["timestamp_ns"]]
            rot, trans = city[k]
            center = _apply(rot, (r["tx_m"], r["ty_m"], r["tz_m"]))
            cuboid = _rotation(r["qw"], r["qx"], r["qy"], r["qz"])
            forward = _apply(rot, (cuboid[0][0], cuboid[1][0], cuboid[2][0]))
            track.xy[k] = (center[0] + trans[0], center[1] + trans[1])
            track.heading[k] = math.atan2(forward[1], forward[0])
            track.valid[k] = True
            lengths.append(r["length_m"])
            widths.append(r["width_m"])
        track.length_m = statistics.median(lengths)
        track.width_m = statistics.median(widths)
        finite_difference_velocity(track, timestamps_s)
        tracks[tid] = track
    return RefScene(folder.name, lane_map, timestamps_s, tracks, "AV")


def _scalar(value: Any) -> float:
    if value is None:
        return math.nan
    if hasattr(value, "start") and hasattr(value, "end"):
        return 0.5 * (float(value.start) + float(value.end))
    return float(value)


def _names(items: Any) -> set[str]:
    return {str(getattr(x, "value", x)) for x in items or ()}


def ref_load_commonroad(path: Path) -> RefScene:
    """A CommonRoad file: the same commonroad-io parse, then lanelets and states one by one."""
    from commonroad.common.file_reader import CommonRoadFileReader

    from lonplan.io.commonroad import INTERSECTION_OVERLAP_M2, OBSTACLE_KIND

    logger = logging.getLogger("commonroad")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        scenario, _ = CommonRoadFileReader(str(path)).open()
    finally:
        logger.setLevel(level)
    network = scenario.lanelet_network

    def users(ll: Any) -> set[str]:
        return _names(getattr(ll, "user_one_way", None)) | _names(
            getattr(ll, "user_bidirectional", None)
        )

    pedestrian = set()
    for ll in network.lanelets:
        if _names(ll.lanelet_type) & {"sidewalk", "crosswalk"} or (
            users(ll) and users(ll) <= {"pedestrian"}
        ):
            pedestrian.add(ll.lanelet_id)
    roads = [ll for ll in network.lanelets if ll.lanelet_id not in pedestrian]
    in_intersection: set[int] = set()
    for inter in getattr(network, "intersections", None) or ():
        for inc in inter.incomings or ():
            for name in (
                "outgoing_right",
                "outgoing_straight",
                "outgoing_left",
                "successors_right",
                "successors_straight",
                "successors_left",
            ):
                in_intersection |= set(getattr(inc, name, None) or ())
            in_intersection -= set(getattr(inc, "incoming_lanelets", None) or ())
    typed = {ll.lanelet_id for ll in roads if "intersection" in _names(ll.lanelet_type)}
    if not in_intersection and not typed:
        polys = []
        for ll in roads:
            ring = [(float(x), float(y)) for x, y in ll.left_vertices[:, :2]]
            ring += [(float(x), float(y)) for x, y in ll.right_vertices[::-1, :2]]
            poly = Polygon(ring)
            polys.append(poly if poly.is_valid else shapely.make_valid(poly).buffer(0))
        for i, a in enumerate(roads):
            for j in range(i + 1, len(roads)):
                b = roads[j]
                if not polys[i].intersects(polys[j]):
                    continue
                if polys[i].intersection(polys[j]).area < INTERSECTION_OVERLAP_M2:
                    continue
                ia, ib = a.lanelet_id, b.lanelet_id
                related = (
                    ib in a.successor or ib in a.predecessor or ia in b.successor
                    or ia in b.predecessor or ib in (a.adj_left, a.adj_right)
                    or ia in (b.adj_left, b.adj_right)
                    or set(a.predecessor) & set(b.predecessor)
                    or set(a.successor) & set(b.successor)
                )  # fmt: skip
                if not related:
                    in_intersection |= {ia, ib}
    in_intersection |= typed

    lanes = []
    for ll in roads:
        types, who = _names(ll.lanelet_type), users(ll)
        if types & {"busLane", "busStop"} or (who and who <= {"bus"}):
            kind = LaneKind.BUS
        elif "bicycleLane" in types or (who and who <= {"bicycle"}):
            kind = LaneKind.BIKE
        else:
            kind = LaneKind.VEHICLE
        limits = []
        for sign_id in sorted(ll.traffic_signs or ()):
            sign = network.find_traffic_sign_by_id(sign_id)
            for el in (sign.traffic_sign_elements if sign is not None else None) or ():
                if getattr(el.traffic_sign_element_id, "name", "") == "MAX_SPEED":
                    value = float((el.additional_values or [math.nan])[0])
                    if math.isfinite(value):
                        limits.append(value)

        def side(adj: int | None, same: bool | None) -> str | None:
            return str(adj) if adj is not None and same and adj not in pedestrian else None

        lanes.append(
            build_lane(
                str(ll.lanelet_id),
                [(float(x), float(y)) for x, y in ll.center_vertices[:, :2]],
                [(float(x), float(y)) for x, y in ll.left_vertices[:, :2]],
                [(float(x), float(y)) for x, y in ll.right_vertices[:, :2]],
                tuple(str(i) for i in ll.successor or () if i not in pedestrian),
                tuple(str(i) for i in ll.predecessor or () if i not in pedestrian),
                side(ll.adj_left, ll.adj_left_same_direction),
                side(ll.adj_right, ll.adj_right_same_direction),
                ll.lanelet_id in in_intersection,
                kind,
                min(limits) if limits else None,
            )
        )
    drivable = list(shapely.get_parts(shapely.union_all([lane.polygon for lane in lanes])))
    lane_map = build_map(lanes, path.stem, drivable, [])

    per_obstacle = []
    last = 0
    for obs in scenario.dynamic_obstacles:
        states = [obs.initial_state]
        trajectory = getattr(obs.prediction, "trajectory", None)
        if trajectory is not None:
            states += list(trajectory.state_list)
        states.sort(key=lambda st: int(st.time_step))
        last = max(last, int(states[-1].time_step))
        per_obstacle.append((obs, states))
    num_steps = last + 1
    dt = float(scenario.dt)
    timestamps_s = [k * dt for k in range(num_steps)]
    tracks = {}
    for obs, states in per_obstacle:
        actor_kind = OBSTACLE_KIND.get(str(obs.obstacle_type.value), ActorKind.UNKNOWN)
        shape = obs.obstacle_shape
        track = _empty_track(str(obs.obstacle_id), actor_kind, num_steps)
        track.length_m, track.width_m = float(shape.length), float(shape.width)
        shift = float(getattr(shape, "origin_x_shift", 0.0) or 0.0)
        for st in states:
            k = int(st.time_step)
            heading = _scalar(getattr(st, "orientation", None))
            speed = _scalar(getattr(st, "velocity", None))
            x, y = (float(v) for v in st.position)
            track.xy[k] = (x - shift * math.cos(heading), y - shift * math.sin(heading))
            track.heading[k] = heading
            track.velocity[k] = (speed * math.cos(heading), speed * math.sin(heading))
            track.valid[k] = True
        tracks[track.track_id] = track
    scene_id = str(scenario.scenario_id) or path.stem
    return RefScene(scene_id, lane_map, timestamps_s, tracks, None)


def ref_load(source: Source) -> RefScene:
    """The reference loader for a source's layout."""
    if source.layout in (Layout.AV2_MOTION, Layout.LONPLAN_DATASET):
        return ref_load_av2_scenario(source.path)
    if source.layout is Layout.AV2_SENSOR:
        return ref_load_av2_sensor_log(source.path)
    return ref_load_commonroad(source.path)


def assert_scene_agrees(ref: RefScene, scene: Scene, atol: float = 1e-6) -> None:
    """Raise AssertionError where the reference's scene differs from lonplan's."""
    where = f"scene {scene.scene_id!r}"
    assert ref.scene_id == scene.scene_id, f"{where}: id {ref.scene_id!r}"
    assert ref.sdv_id == scene.sdv_id, f"{where}: sdv {ref.sdv_id!r} vs {scene.sdv_id!r}"
    np.testing.assert_allclose(ref.timestamps_s, scene.timestamps_s, atol=1e-9, err_msg=where)
    assert set(ref.map.lanes) == set(scene.map.lanes), f"{where}: lane ids differ"
    for lid, lane in scene.map.lanes.items():
        r = ref.map.lanes[lid]
        msg = f"{where}: lane {lid!r}"
        for name, got, want in (
            ("stations_xy", r.stations_xy, lane.stations_xy_m),
            ("stations_s", r.stations_s, lane.stations_s_m),
            ("stations_left", r.stations_left, lane.stations_left_m),
            ("stations_right", r.stations_right, lane.stations_right_m),
        ):
            np.testing.assert_allclose(np.asarray(got), want, atol=atol, err_msg=f"{msg} {name}")
        assert r.successors == lane.successors, f"{msg}: successors"
        assert r.predecessors == lane.predecessors, f"{msg}: predecessors"
        assert (r.left_neighbor, r.right_neighbor) == (lane.left_neighbor, lane.right_neighbor), msg
        assert r.is_intersection == lane.is_intersection, f"{msg}: is_intersection"
        assert r.kind == lane.kind, f"{msg}: kind"
        assert r.speed_limit_mps == lane.speed_limit_mps, f"{msg}: speed limit"
        assert abs(r.polygon.area - lane.polygon().area) <= 1e-6 * max(1.0, r.polygon.area), msg
    assert set(ref.map.graph.edges) == set(scene.map.graph.edges), f"{where}: graph"
    assert len(ref.map.drivable_areas) == len(scene.map.drivable_areas), f"{where}: drivable"
    assert len(ref.map.crosswalks) == len(scene.map.crosswalks), f"{where}: crosswalks"
    assert set(ref.tracks) == set(scene.tracks), f"{where}: track ids differ"
    for tid, track in scene.tracks.items():
        rt = ref.tracks[tid]
        msg = f"{where}: track {tid!r}"
        assert rt.kind == track.kind, f"{msg}: kind {rt.kind} vs {track.kind}"
        np.testing.assert_array_equal(np.asarray(rt.valid), track.valid, err_msg=f"{msg} valid")
        np.testing.assert_allclose(np.asarray(rt.xy), track.xy_m, atol=atol, err_msg=f"{msg} xy")
        heading_diff = np.asarray([wrap(h) for h in np.asarray(rt.heading) - track.heading_rad])
        assert np.abs(heading_diff).max() <= atol, f"{msg}: heading"
        np.testing.assert_allclose(
            np.asarray(rt.velocity), track.velocity_mps, atol=atol, err_msg=f"{msg} v"
        )
        assert abs(rt.length_m - track.length_m) <= atol, f"{msg}: length"
        assert abs(rt.width_m - track.width_m) <= atol, f"{msg}: width"


# --- candidate paths, cells and labels ------------------------------------------------------


@dataclass
class RefPath:
    """A candidate path as the reference builds it."""

    lane_ids: tuple[str, ...]
    cells: list[Any]  # K shapely polygons (None for invalid cells)
    cell_valid: list[bool]


@dataclass
class _Start:
    lane: int
    s_m: float
    at_end: bool


def _start_lanes(scene: Scene, actor_id: str, t: int, config: PathConfig) -> list[_Start]:
    lane_map = scene.map
    track = scene.tracks[actor_id]
    px, py = float(track.xy_m[t, 0]), float(track.xy_m[t, 1])
    heading = float(track.heading_rad[t])
    point = Point(px, py)
    near = []
    for i, lid in enumerate(lane_map.lane_ids):
        lane = lane_map.lanes[lid]
        if lane.kind in track.kind.lane_kinds:
            if lane_map.lane_polygons[i].distance(point) <= config.search_radius_m:
                near.append(i)
    if not near:
        return []
    found = []
    for i in near:
        lane = lane_map.lanes[lane_map.lane_ids[i]]
        stations = [(float(x), float(y)) for x, y in lane.stations_xy_m]
        s_list = cumulative_length(stations)
        s = project(stations, px, py)
        ax, ay = interp_point(s_list, stations, min(s + 0.5, s_list[-1]))
        bx, by = interp_point(s_list, stations, max(s - 0.5, 0.0))
        aligned = abs(wrap(math.atan2(ay - by, ax - bx) - heading)) <= config.max_heading_diff_rad
        found.append((i, s, s_list[-1], aligned))
    if not any(f[3] for f in found):
        found = [(i, s, length, True) for i, s, length, _ in found]
    starts = {i: _Start(i, s, s >= length - 1e-3) for i, s, length, ok in found if ok}
    drop = set()
    for start in starts.values():
        for succ in lane_map.lanes[lane_map.lane_ids[start.lane]].successors:
            j = lane_map.index_of(succ)
            if j in starts:
                drop.add(start.lane if start.at_end else j)
    return [st for i, st in starts.items() if i not in drop]


def _roll_out(
    scene: Scene, starts: list[_Start], config: PathConfig
) -> list[tuple[_Start, tuple[int, ...]]]:
    """The depth-first walk of the lane graph, shared with lonplan on purpose: it works on
    lane ids, not on points, and is not what this reference is for."""
    return paths_module._roll_out(scene.map, starts, config)  # type: ignore[arg-type]


def _path_stations(
    scene: Scene, start: _Start, seq: tuple[int, ...], max_length: float
) -> tuple[list[float], list[Pt], list[Pt]]:
    """Arc length, left and right boundary points of a lane sequence from the projection on."""
    lane_map = scene.map
    center: list[Pt] = []
    left: list[Pt] = []
    right: list[Pt] = []
    for pos, lane_i in enumerate(seq):
        lane = lane_map.lanes[lane_map.lane_ids[lane_i]]
        ls = [float(v) for v in lane.stations_s_m]
        lc = [(float(x), float(y)) for x, y in lane.stations_xy_m]
        ll = [(float(x), float(y)) for x, y in lane.stations_left_m]
        lr = [(float(x), float(y)) for x, y in lane.stations_right_m]
        if pos == 0:
            keep = [k for k in range(len(ls)) if ls[k] > start.s_m + 1e-6]
            lc = [interp_point(ls, lc, start.s_m)] + [lc[k] for k in keep]
            ll = [interp_point(ls, ll, start.s_m)] + [ll[k] for k in keep]
            lr = [interp_point(ls, lr, start.s_m)] + [lr[k] for k in keep]
        elif center and math.hypot(lc[0][0] - center[-1][0], lc[0][1] - center[-1][1]) < 1e-3:
            lc, ll, lr = lc[1:], ll[1:], lr[1:]
        center += lc
        left += ll
        right += lr
    s = cumulative_length(center)
    if len(s) < 2:
        center, left, right, s = center * 2, left * 2, right * 2, [0.0, 0.0]
    keep_n = min(len(s), bisect.bisect_left(s, max_length) + 1)
    if s[keep_n - 1] > max_length:
        s_k = s[:keep_n]
        left = [*left[: keep_n - 1], interp_point(s_k, left[:keep_n], max_length)]
        right = [*right[: keep_n - 1], interp_point(s_k, right[:keep_n], max_length)]
        s = [*s[: keep_n - 1], max_length]
    else:
        s, left, right = s[:keep_n], left[:keep_n], right[:keep_n]
    return s, left, right


def ref_candidate_paths(
    scene: Scene, actor_id: str, t_index: int, config: PathConfig
) -> list[RefPath]:
    """Candidate paths with cells built one by one (see :func:`lonplan.paths.candidate_paths`)."""
    if not scene.tracks[actor_id].kind.lane_kinds:
        return []
    starts = _start_lanes(scene, actor_id, t_index, config)
    if not starts:
        return []
    n = config.vertices_per_cell_side
    paths = []
    for start, seq in _roll_out(scene, starts, config):
        s, left, right = _path_stations(scene, start, seq, config.path_length_m)
        length = s[-1]
        cells: list[Any] = []
        valid: list[bool] = []
        for k in range(config.num_cells):
            ok = (k + 0.5) * config.cell_length_m <= length + 1e-9
            valid.append(ok)
            if not ok:
                cells.append(None)
                continue
            lpts, rpts = [], []
            for v in range(n):
                sv = min((k + v / (n - 1)) * config.cell_length_m, length)
                lpts.append(interp_point(s, left, sv))
                rpts.append(interp_point(s, right, sv))
            cell = Polygon(lpts + rpts[::-1])
            if not cell.is_valid:
                cell = shapely.make_valid(cell)
            cells.append(cell)
        paths.append(RefPath(tuple(scene.map.lane_ids[i] for i in seq), cells, valid))
    return paths


def ref_occupancy_labels(
    scene: Scene, actor_id: str, t_index: int, paths: list[RefPath], horizon_s: float
) -> np.ndarray:
    """Labels (P,K): every cell tested against every swept footprint, in nested loops."""
    if not paths:
        return np.zeros((0, 0), dtype=np.int8)
    track = scene.tracks[actor_id]
    t_end_wanted = t_index + scene.horizon_steps(horizon_s)
    observed = t_end_wanted < scene.num_steps and bool(track.valid[t_end_wanted])
    t_end = min(t_end_wanted, scene.num_steps - 1)
    boxes = [
        box(
            float(track.xy_m[k, 0]), float(track.xy_m[k, 1]), float(track.heading_rad[k]),
            track.length_m, track.width_m,
        )
        for k in range(t_index, t_end + 1)
        if track.valid[k]
    ]  # fmt: skip
    if len(boxes) == 1:
        hulls = [Polygon(boxes[0])]
    else:
        hulls = [MultiPoint(a + b).convex_hull for a, b in itertools.pairwise(boxes)]
    miss = 0 if observed else -1
    labels = []
    for path in paths:
        row = []
        for cell, ok in zip(path.cells, path.cell_valid, strict=True):
            if not ok:
                row.append(-1)
                continue
            hit = False
            for hull in hulls:
                if cell.intersects(hull):
                    hit = True
                    break
            row.append(1 if hit else miss)
        labels.append(row)
    return np.asarray(labels, dtype=np.int8)


def ref_paths_and_labels(
    scene: Scene, actor_id: str, t_index: int, config: PathConfig, horizon_s: float
) -> tuple[list[RefPath], np.ndarray]:
    """Reference candidate paths and their labels (P,K) for one actor-frame."""
    paths = ref_candidate_paths(scene, actor_id, t_index, config)
    return paths, ref_occupancy_labels(scene, actor_id, t_index, paths, horizon_s)
