"""CommonRoad XML scenarios (2018b and 2020a) as a :class:`Scene`, through commonroad-io.

commonroad-io is an optional dependency (``pip install 'lonplan[commonroad]'``), imported
inside :func:`read_commonroad`. Conversion:

- Map (CommonRoad frame = world frame): every lanelet becomes a :class:`Lane` with its left,
  right and center vertices; successors and predecessors; the adjacent left / right lanelet
  as neighbour only when it runs in the same direction (an opposite-direction neighbour is
  not one). Kind: ``busLane`` / ``busStop`` -> bus, ``bicycleLane`` -> bike (or a lanelet
  whose only users are buses / bicycles), else vehicle. Pedestrian-only lanelets
  (``sidewalk``, ``crosswalk``, or pedestrians as the only users) are not lanes: crosswalk
  lanelets become the map's crosswalks, and references to any pedestrian lanelet are
  dropped. The drivable area is the union of the lane polygons.
- Speed limits: the smallest ``MAX_SPEED`` traffic sign (m/s) that a lanelet references;
  commonroad-io turns a 2018b ``<speedLimit>`` into such a sign. A non-finite value means no
  limit.
- Intersections: a lanelet is in one when an intersection (2020a) lists it as a turning or
  straight successor of an incoming (commonroad-io's ``outgoing_right/straight/left``), or
  when its type is ``intersection``. Files without either (2018b) get them inferred: a
  lanelet that overlaps, by at least :data:`INTERSECTION_OVERLAP_M2`, another lanelet it has
  no relation to (not a successor, predecessor, neighbour, or sibling sharing a predecessor
  or successor) crosses traffic, so it lies in a junction.
- Dynamic obstacles become tracks: kind from the obstacle type (:data:`OBSTACLE_KIND`),
  length and width from the shape (rectangle; circle diameter; polygon extent), states from
  the initial state plus the trajectory's state list at ``time_step * scenario.dt``. The
  speed along the heading becomes a world-frame velocity vector (point-mass states with
  ``velocity_y`` already are one); states without velocities get finite differences. The
  position is moved to the footprint's center where the shape's origin is shifted.
- Static obstacles become ``STATIC`` tracks valid at every step (road boundaries, buildings
  and median strips are map features, not actors, and are skipped).
- Time base: steps 0 .. the last step of any obstacle, in seconds.
- Planning problems describe an ego vehicle that has no recorded trajectory, so it is not a
  track: ``sdv_id`` is None for every CommonRoad scene.

Malformed files raise :class:`DataFormatError` naming the file and, where it can be found,
the element at fault; commonroad-io's own exceptions never reach the caller.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import types
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

import numpy as np
import shapely

from lonplan.errors import DataFormatError, LonplanError, MapError
from lonplan.geometry import FloatArray
from lonplan.io.motion import velocity_from_positions
from lonplan.map.lane_map import Lane, LaneKind, LaneMap
from lonplan.scene import ActorKind, Scene, Track

SUPPORTED_VERSIONS = ("2018b", "2020a")
INTERSECTION_OVERLAP_M2 = 0.5
"""Overlap with an unrelated lanelet above which a lanelet is taken to lie in a junction."""

_V = ActorKind.VEHICLE
OBSTACLE_KIND: dict[str, ActorKind] = {
    "car": _V,
    "truck": _V,
    "taxi": _V,
    "priorityVehicle": _V,
    "parkedVehicle": _V,
    "bus": ActorKind.BUS,
    "motorcycle": ActorKind.MOTORCYCLIST,
    "bicycle": ActorKind.CYCLIST,
    "pedestrian": ActorKind.PEDESTRIAN,
    "constructionZone": ActorKind.STATIC,
    "pillar": ActorKind.STATIC,
    "train": ActorKind.UNKNOWN,
    "unknown": ActorKind.UNKNOWN,
}
"""CommonRoad obstacle type -> actor kind of a dynamic obstacle (others: ``UNKNOWN``)."""

_MAP_FEATURE_TYPES = frozenset({"roadBoundary", "building", "median_strip"})
_PEDESTRIAN_TYPES = frozenset({"sidewalk", "crosswalk"})
_BUS_TYPES = frozenset({"busLane", "busStop"})
_INTERSECTION_SETS = (
    "outgoing_right",
    "outgoing_straight",
    "outgoing_left",
    "successors_right",
    "successors_straight",
    "successors_left",
)
_READER_ERRORS = (
    ElementTree.ParseError,
    AssertionError,  # commonroad-io validates its inputs with assert
    AttributeError,  # a missing element: None.text / None.find
    IndexError,
    KeyError,
    TypeError,  # a missing attribute: float(None), int(None)
    ValueError,  # a bad number or enum value
)


def read_commonroad(path: str | os.PathLike[str]) -> Scene:
    """Read a CommonRoad XML file (2018b or 2020a) into a scene (see the module docstring).

    Args:
        path: the ``.xml`` file; its benchmark id is the scene id.

    Returns:
        A :class:`Scene` on the scenario's time base (T = last time step + 1), with
        ``sdv_id`` None.

    Raises:
        DataFormatError: commonroad-io is not installed, or the file is missing, not
            CommonRoad XML, of another version, or malformed.
        MapError: a lanelet's geometry or a speed-limit sign is malformed.
    """
    path = Path(path)
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError as exc:
        raise DataFormatError(
            f"{path}: reading CommonRoad XML needs commonroad-io; install it with "
            f"pip install 'lonplan[commonroad]' ({exc})"
        ) from None
    _check_header(path)
    try:
        with _quiet_commonroad_logs():
            scenario, _planning_problems = CommonRoadFileReader(str(path)).open()
    except _READER_ERRORS as exc:
        raise _malformed(path, exc) from None
    except Exception as exc:
        # commonroad-io raises a bare Exception() for a value with neither <exact> nor an
        # interval; anything more specific is not ours to translate.
        if type(exc) is not Exception:
            raise
        raise _malformed(path, exc) from None
    try:
        lane_map = _lane_map(scenario.lanelet_network, path.stem)
        tracks, num_steps = _tracks(scenario)
        scene_id = str(scenario.scenario_id) or path.stem
        return Scene(
            scene_id=scene_id,
            map=lane_map,
            timestamps_s=np.arange(num_steps, dtype=np.float64) * float(scenario.dt),
            tracks=tracks,
            sdv_id=None,
            source=str(path),
        )
    except LonplanError as exc:
        raise type(exc)(f"{path}: {exc}") from None


def _check_header(path: Path) -> None:
    """The root element is ``commonRoad`` of a supported version; reads only the first tag."""
    try:
        for _event, root in ElementTree.iterparse(path, events=("start",)):  # noqa: B007
            break
        else:
            raise DataFormatError(f"{path}: empty XML file")
    except FileNotFoundError:
        raise DataFormatError(f"{path}: no such file") from None
    except OSError as exc:
        raise DataFormatError(f"{path}: unreadable ({exc})") from None
    except ElementTree.ParseError as exc:
        raise DataFormatError(f"{path}: malformed XML ({exc})") from None
    if root.tag != "commonRoad":
        raise DataFormatError(f"{path}: root element is <{root.tag}>, not <commonRoad>")
    version = root.get("commonRoadVersion")
    if version not in SUPPORTED_VERSIONS:
        raise DataFormatError(
            f"{path}: commonRoadVersion {version!r} is not supported (expected one of "
            f"{', '.join(SUPPORTED_VERSIONS)})"
        )


@contextlib.contextmanager
def _quiet_commonroad_logs() -> Iterator[None]:
    """Silence commonroad-io's reader warnings (its own 2020a -> 2024 remapping notes)."""
    logger = logging.getLogger("commonroad")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        logger.setLevel(level)


def _malformed(path: Path, exc: BaseException) -> DataFormatError:
    detail = str(exc) or "a value has neither <exact> nor <intervalStart>/<intervalEnd>"
    return DataFormatError(
        f"{path}: malformed CommonRoad XML{_element_context(exc.__traceback__)} "
        f"({type(exc).__name__}: {detail})"
    )


def _element_context(tb: types.TracebackType | None) -> str:
    """Where in the XML the reader failed: the innermost elements with an id, from its frames.

    commonroad-io's factories hold the element they parse in a local ``xml_node``; the
    message names the innermost one with an ``id`` and the innermost one overall.
    """
    nodes: list[ElementTree.Element] = []
    while tb is not None:
        node = tb.tb_frame.f_locals.get("xml_node")
        if isinstance(node, ElementTree.Element) and (not nodes or nodes[-1] is not node):
            nodes.append(node)
        tb = tb.tb_next
    if not nodes:
        return ""
    with_id = [n for n in nodes if n.get("id") is not None]
    parts = [f"<{with_id[-1].tag} id={with_id[-1].get('id')!r}>"] if with_id else []
    if not with_id or nodes[-1] is not with_id[-1]:
        parts.append(f"<{nodes[-1].tag}>")
    return " in " + " / ".join(parts)


# --- lanelets -> lanes -----------------------------------------------------------------------


def _values(items: Iterable[Any] | None) -> set[str]:
    """Enum members (or strings) as their string values."""
    return {str(getattr(x, "value", x)) for x in items or ()}


def _lane_kind(lanelet: Any) -> LaneKind:
    types_ = _values(lanelet.lanelet_type)
    users = _values(getattr(lanelet, "user_one_way", None)) | _values(
        getattr(lanelet, "user_bidirectional", None)
    )
    if types_ & _BUS_TYPES or (users and users <= {"bus"}):
        return LaneKind.BUS
    if "bicycleLane" in types_ or (users and users <= {"bicycle"}):
        return LaneKind.BIKE
    return LaneKind.VEHICLE


def _is_pedestrian(lanelet: Any) -> bool:
    types_ = _values(lanelet.lanelet_type)
    users = _values(getattr(lanelet, "user_one_way", None)) | _values(
        getattr(lanelet, "user_bidirectional", None)
    )
    return bool(types_ & _PEDESTRIAN_TYPES) or (bool(users) and users <= {"pedestrian"})


def _speed_limit_mps(network: Any, lanelet: Any) -> float | None:
    """Smallest MAX_SPEED sign value (m/s) the lanelet references, None if none."""
    limits: list[float] = []
    for sign_id in sorted(lanelet.traffic_signs or ()):
        sign = network.find_traffic_sign_by_id(sign_id)
        if sign is None:
            continue
        for element in sign.traffic_sign_elements or ():
            if getattr(element.traffic_sign_element_id, "name", "") != "MAX_SPEED":
                continue
            raw = (element.additional_values or [None])[0]
            try:
                value = float(raw)
            except (TypeError, ValueError):
                raise MapError(
                    f"lanelet {lanelet.lanelet_id}: traffic sign {sign_id} MAX_SPEED value "
                    f"{raw!r} is not a number"
                ) from None
            if math.isfinite(value):
                if value <= 0:
                    raise MapError(
                        f"lanelet {lanelet.lanelet_id}: traffic sign {sign_id} MAX_SPEED "
                        f"{value} m/s must be > 0"
                    )
                limits.append(value)
    return min(limits) if limits else None


def _intersection_ids(network: Any) -> set[int]:
    """Lanelets that an intersection lists as turning or straight successors of an incoming."""
    ids: set[int] = set()
    for intersection in getattr(network, "intersections", None) or ():
        for incoming in intersection.incomings or ():
            for name in _INTERSECTION_SETS:
                ids |= set(getattr(incoming, name, None) or ())
            ids -= set(getattr(incoming, "incoming_lanelets", None) or ())
    return ids


def _crossing_ids(network: Any) -> set[int]:
    ids: set[int] = set()
    for intersection in getattr(network, "intersections", None) or ():
        for group in getattr(intersection, "crossings", None) or ():
            ids |= set(getattr(group, "crossing_lanelets", None) or ())
        crossing = getattr(intersection, "crossing", None)  # commonroad-io < 2023
        if isinstance(crossing, Iterable):
            ids |= set(crossing)
    return ids


def _lanelet_polygon(lanelet: Any) -> shapely.Polygon:
    ring = np.vstack([np.asarray(lanelet.left_vertices), np.asarray(lanelet.right_vertices)[::-1]])
    poly = shapely.Polygon(ring[:, :2])
    return poly if poly.is_valid else shapely.make_valid(poly).buffer(0)


def _inferred_intersections(lanelets: list[Any]) -> set[int]:
    """Lanelets that overlap an unrelated lanelet (see the module docstring), vectorized."""
    if len(lanelets) < 2:
        return set()
    polys = np.array([_lanelet_polygon(lane) for lane in lanelets])
    ids = [lane.lanelet_id for lane in lanelets]
    left, right = shapely.STRtree(polys).query(polys, predicate="intersects")
    pair = left < right
    left, right = left[pair], right[pair]
    area = shapely.area(shapely.intersection(polys[left], polys[right]))
    big = area >= INTERSECTION_OVERLAP_M2
    by_id = dict(zip(ids, lanelets, strict=True))

    def related(a: int, b: int) -> bool:
        la, lb = by_id[a], by_id[b]
        return bool(
            b in la.successor
            or b in la.predecessor
            or a in lb.successor
            or a in lb.predecessor
            or b in (la.adj_left, la.adj_right)
            or a in (lb.adj_left, lb.adj_right)
            or set(la.predecessor) & set(lb.predecessor)
            or set(la.successor) & set(lb.successor)
        )

    found: set[int] = set()
    for i, j in zip(left[big], right[big], strict=True):
        a, b = ids[i], ids[j]
        if not related(a, b):
            found |= {a, b}
    return found


def _lane_map(network: Any, map_id: str) -> LaneMap:
    lanelets = list(network.lanelets)
    pedestrian = {lane.lanelet_id for lane in lanelets if _is_pedestrian(lane)}
    crosswalk_ids = _crossing_ids(network) | {
        lane.lanelet_id for lane in lanelets if "crosswalk" in _values(lane.lanelet_type)
    }
    roads = [lane for lane in lanelets if lane.lanelet_id not in pedestrian]
    in_intersection = _intersection_ids(network)
    typed = {lane.lanelet_id for lane in roads if "intersection" in _values(lane.lanelet_type)}
    if not in_intersection and not typed:
        in_intersection = _inferred_intersections(roads)
    in_intersection |= typed

    def refs(ids: Iterable[int]) -> tuple[str, ...]:
        return tuple(str(i) for i in ids or () if i not in pedestrian)

    def neighbor(adj: int | None, same_direction: bool | None) -> str | None:
        return str(adj) if adj is not None and same_direction and adj not in pedestrian else None

    lanes = []
    for lanelet in roads:
        lid = lanelet.lanelet_id
        try:
            lanes.append(
                Lane(
                    lane_id=str(lid),
                    centerline_m=np.asarray(lanelet.center_vertices)[:, :2],
                    left_boundary_m=np.asarray(lanelet.left_vertices)[:, :2],
                    right_boundary_m=np.asarray(lanelet.right_vertices)[:, :2],
                    successors=refs(lanelet.successor),
                    predecessors=refs(lanelet.predecessor),
                    left_neighbor=neighbor(lanelet.adj_left, lanelet.adj_left_same_direction),
                    right_neighbor=neighbor(lanelet.adj_right, lanelet.adj_right_same_direction),
                    is_intersection=lid in in_intersection,
                    kind=_lane_kind(lanelet),
                    speed_limit_mps=_speed_limit_mps(network, lanelet),
                )
            )
        except MapError as exc:
            message = str(exc)
            raise MapError(
                message if "lanelet" in message else f"lanelet {lid}: {message}"
            ) from None
    crosswalks = [_lanelet_polygon(lane) for lane in lanelets if lane.lanelet_id in crosswalk_ids]
    road_area = shapely.union_all([lane.polygon() for lane in lanes])
    drivable = [p for p in shapely.get_parts(road_area) if isinstance(p, shapely.Polygon)]
    return LaneMap(lanes, map_id=map_id, drivable_areas=drivable, crosswalks=crosswalks)


# --- obstacles -> tracks ---------------------------------------------------------------------


def _scalar(value: Any, name: str, where: str) -> float:
    """A float from an exact value or an interval's midpoint; NaN where the state has none.

    Raises:
        DataFormatError: the value is present but NaN or infinite.
    """
    if value is None:
        return math.nan
    if hasattr(value, "start") and hasattr(value, "end"):
        out = 0.5 * (float(value.start) + float(value.end))
    else:
        out = float(value)
    if not math.isfinite(out):
        raise DataFormatError(f"{where}: {name} is {out}")
    return out


def _position(value: Any, where: str) -> tuple[float, float]:
    center = getattr(value, "center", value)  # uncertain positions: a shape with a center
    arr = np.asarray(center, dtype=np.float64).reshape(-1)
    if arr.shape != (2,):
        raise DataFormatError(f"{where}: position is not a point ({type(value).__name__})")
    if not np.isfinite(arr).all():
        raise DataFormatError(f"{where}: position is NaN or infinite")
    return float(arr[0]), float(arr[1])


def _time_step(value: Any, where: str) -> int:
    if isinstance(value, (int, np.integer)):
        return int(value)
    raise DataFormatError(f"{where}: time step {value!r} is not an exact integer")


def _shape_size(shape: Any, kind: ActorKind) -> tuple[float, float, FloatArray]:
    """(length, width, center offset (2,) in the obstacle frame) of an obstacle shape."""
    zero = np.zeros(2)
    if hasattr(shape, "length") and hasattr(shape, "width"):
        offset = np.asarray(getattr(shape, "center", zero), dtype=np.float64).reshape(-1)[:2]
        if hasattr(shape, "origin_x_shift"):  # commonroad-io >= 2025: origin ahead of center
            offset = np.array([-float(shape.origin_x_shift or 0.0), 0.0])
        return float(shape.length), float(shape.width), offset
    if hasattr(shape, "radius"):
        return 2.0 * float(shape.radius), 2.0 * float(shape.radius), zero
    if hasattr(shape, "vertices"):
        vertices = np.asarray(shape.vertices, dtype=np.float64)[:, :2]
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        return float(hi[0] - lo[0]), float(hi[1] - lo[1]), 0.5 * (lo + hi)
    dims = getattr(shape, "truck_dims", None)
    if dims is not None and hasattr(dims, "length") and hasattr(dims, "width"):
        return float(dims.length), float(dims.width), zero
    length, width = kind.default_size_m
    return length, width, zero


def _fields(state: Any) -> frozenset[str]:
    """Names of a state's stored attributes (dataclass fields, or a custom state's list)."""
    if dataclasses.is_dataclass(state):
        return frozenset(f.name for f in dataclasses.fields(state))
    return frozenset(getattr(state, "attributes", None) or ())


def _states(obstacle: Any) -> list[Any]:
    states = [obstacle.initial_state]
    trajectory = getattr(obstacle.prediction, "trajectory", None)
    if trajectory is not None:
        states.extend(trajectory.state_list)
    return states


def _dynamic_arrays(obstacle: Any, where: str) -> dict[str, np.ndarray]:
    """Per-state arrays (S,) / (S,2) of one dynamic obstacle, ordered by time step."""
    states = _states(obstacle)
    steps = np.array([_time_step(s.time_step, where) for s in states], dtype=np.int64)
    order = np.argsort(steps, kind="stable")
    steps = steps[order]
    if (np.diff(steps) == 0).any():
        dup = int(steps[np.flatnonzero(np.diff(steps) == 0)[0]])
        raise DataFormatError(f"{where}: two states at time step {dup}")
    if steps[0] < 0:
        raise DataFormatError(f"{where}: negative time step {int(steps[0])}")
    states = [states[i] for i in order]
    xy = np.array(
        [_position(st.position, f"{where} step {k}") for st, k in zip(states, steps, strict=True)]
    )
    values = {
        name: np.array(
            [
                _scalar(getattr(st, name, None), name, f"{where} step {k}")
                for st, k in zip(states, steps, strict=True)
            ]
        )
        for name in ("orientation", "velocity")
    }
    # Point-mass states carry a world-frame (velocity, velocity_y); others (ExtendedPMState)
    # derive a velocity_y property from the heading, which must not be read as one.
    values["velocity_y"] = np.array(
        [
            _scalar(getattr(st, "velocity_y", None), "velocity_y", f"{where} step {k}")
            if "velocity_y" in _fields(st)
            else math.nan
            for st, k in zip(states, steps, strict=True)
        ]
    )
    heading, speed, speed_y = values["orientation"], values["velocity"], values["velocity_y"]
    return {"steps": steps, "xy": xy, "heading": heading, "speed": speed, "speed_y": speed_y}


def _tracks(scenario: Any) -> tuple[dict[str, Track], int]:
    """Tracks of the dynamic obstacles, then the static ones, and T."""
    dynamic = []
    for obstacle in scenario.dynamic_obstacles:
        where = f"dynamic obstacle {obstacle.obstacle_id}"
        dynamic.append((obstacle, where, _dynamic_arrays(obstacle, where)))
    last = max((int(arr["steps"][-1]) for _, _, arr in dynamic), default=0)
    num_steps = last + 1
    timestamps_s = np.arange(num_steps, dtype=np.float64) * float(scenario.dt)
    tracks: dict[str, Track] = {}
    for obstacle, _where, arr in dynamic:
        kind = OBSTACLE_KIND.get(str(obstacle.obstacle_type.value), ActorKind.UNKNOWN)
        length_m, width_m, offset = _shape_size(obstacle.obstacle_shape, kind)
        steps = arr["steps"]
        valid = np.zeros(num_steps, dtype=bool)
        valid[steps] = True
        xy = np.zeros((num_steps, 2))
        xy[steps] = arr["xy"]
        # World velocity: (vx, vy) for point-mass states, else the speed along the heading.
        heading = np.full(num_steps, np.nan)
        heading[steps] = arr["heading"]
        vel = np.full((num_steps, 2), np.nan)
        has_vy = np.isfinite(arr["speed_y"])
        vel[steps] = np.where(
            has_vy[:, None],
            np.stack([arr["speed"], arr["speed_y"]], axis=1),
            arr["speed"][:, None]
            * np.stack([np.cos(arr["heading"]), np.sin(arr["heading"])], axis=1),
        )
        missing_vel = valid & ~np.isfinite(vel).all(axis=1)
        if missing_vel.any():
            diff = velocity_from_positions(xy[None], valid[None], timestamps_s)[0]
            vel[missing_vel] = diff[missing_vel]
        missing_heading = valid & ~np.isfinite(heading)
        if missing_heading.any():
            heading[missing_heading] = np.arctan2(vel[missing_heading, 1], vel[missing_heading, 0])
        heading = np.where(valid, heading, 0.0)
        xy = xy + _rotate(offset, heading)
        tid = str(obstacle.obstacle_id)
        tracks[tid] = Track(
            track_id=tid,
            kind=kind,
            xy_m=xy,
            heading_rad=heading,
            velocity_mps=np.where(valid[:, None], vel, 0.0),
            valid=valid,
            length_m=length_m,
            width_m=width_m,
        )
    for obstacle in scenario.static_obstacles:
        if str(obstacle.obstacle_type.value) in _MAP_FEATURE_TYPES:
            continue
        where = f"static obstacle {obstacle.obstacle_id}"
        state = obstacle.initial_state
        x, y = _position(state.position, where)
        yaw = _scalar(getattr(state, "orientation", None), "orientation", where)
        yaw = 0.0 if math.isnan(yaw) else yaw
        length_m, width_m, offset = _shape_size(obstacle.obstacle_shape, ActorKind.STATIC)
        center = np.array([x, y]) + _rotate(offset, np.array([yaw]))[0]
        tid = str(obstacle.obstacle_id)
        tracks[tid] = Track(
            track_id=tid,
            kind=ActorKind.STATIC,
            xy_m=np.tile(center, (num_steps, 1)),
            heading_rad=np.full(num_steps, yaw),
            velocity_mps=np.zeros((num_steps, 2)),
            valid=np.ones(num_steps, dtype=bool),
            length_m=length_m,
            width_m=width_m,
        )
    return tracks, num_steps


def _rotate(offset: FloatArray, heading_rad: FloatArray) -> FloatArray:
    """An obstacle-frame offset (2,) in the world frame at each heading (T,) -> (T,2)."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    return np.stack([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]], axis=1)
