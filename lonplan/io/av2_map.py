"""Argoverse 2 map JSON (``log_map_archive_*.json``): read into a :class:`LaneMap`, and write.

The same layout serves the real AV2 maps and the lonplan datasets simulated with SUMO, which
add an optional ``speed_limit_mps`` per lane segment. Heights (z) are read and dropped.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from lonplan.errors import DataFormatError, MapError
from lonplan.geometry import arc_length, drop_repeated_points, interpolate
from lonplan.io.atomic import write_text_atomic
from lonplan.map.lane_map import Lane, LaneKind, LaneMap

_LANE_KIND = {"VEHICLE": LaneKind.VEHICLE, "BUS": LaneKind.BUS, "BIKE": LaneKind.BIKE}


def _points(value: Any, where: str) -> np.ndarray:
    if not isinstance(value, list) or not all(isinstance(p, dict) for p in value):
        raise MapError(f"{where}: expected a list of {{x, y, z}} points")
    try:
        return np.array([[float(p["x"]), float(p["y"])] for p in value], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise MapError(f"{where}: bad point ({exc!r})") from None


def read_av2_map(path: str | os.PathLike[str], strict: bool = False) -> LaneMap:
    """Read an AV2 map JSON file; :class:`MapError` or :class:`DataFormatError` names the fault."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DataFormatError(f"{path}: map file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"{path}: malformed map JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("lane_segments"), dict):
        raise DataFormatError(f"{path}: no 'lane_segments' object, not an AV2 map")
    lanes = []
    for key, seg in data["lane_segments"].items():
        where = f"{path}: lane_segments[{key}]"
        if not isinstance(seg, dict):
            raise MapError(f"{where}: expected an object")
        try:
            lane_type = str(seg.get("lane_type", "VEHICLE")).upper()
            left = _points(seg.get("left_lane_boundary"), f"{where}.left_lane_boundary")
            right = _points(seg.get("right_lane_boundary"), f"{where}.right_lane_boundary")
            # Sensor-dataset maps have no centerline: it is the boundaries' midline (as av2-api).
            centerline = (
                _points(seg["centerline"], f"{where}.centerline")
                if "centerline" in seg
                else _midline(left, right, where)
            )
            lanes.append(
                Lane(
                    lane_id=str(seg.get("id", key)),
                    centerline_m=centerline,
                    left_boundary_m=left,
                    right_boundary_m=right,
                    successors=tuple(str(x) for x in seg.get("successors") or ()),
                    predecessors=tuple(str(x) for x in seg.get("predecessors") or ()),
                    left_neighbor=_opt_id(seg.get("left_neighbor_id")),
                    right_neighbor=_opt_id(seg.get("right_neighbor_id")),
                    is_intersection=bool(seg.get("is_intersection", False)),
                    kind=_LANE_KIND.get(lane_type, LaneKind.VEHICLE),
                    speed_limit_mps=seg.get("speed_limit_mps"),
                )
            )
        except MapError as exc:
            message = str(exc)
            raise MapError(
                message if message.startswith(str(path)) else f"{where}: {message}"
            ) from None
    drivable = [
        _polygon(area.get("area_boundary"), f"{path}: drivable_areas[{key}]")
        for key, area in (data.get("drivable_areas") or {}).items()
    ]
    crosswalks = [
        _crosswalk(cw, f"{path}: pedestrian_crossings[{key}]")
        for key, cw in (data.get("pedestrian_crossings") or {}).items()
    ]
    try:
        return LaneMap(
            lanes,
            map_id=path.stem.removeprefix("log_map_archive_"),
            drivable_areas=[p for p in drivable if p is not None],
            crosswalks=[p for p in crosswalks if p is not None],
            strict=strict,
        )
    except MapError as exc:
        raise MapError(f"{path}: {exc}") from None


def _midline(left_m: np.ndarray, right_m: np.ndarray, where: str) -> np.ndarray:
    """Midline (N,2) of two boundaries (Ll,2), (Lr,2), resampled at equal arc-length fractions.

    N = max(Ll, Lr, 1 point per metre of the longer boundary); used where a lane segment has
    no ``centerline`` (the AV2 sensor-dataset maps).
    """
    left_m, right_m = drop_repeated_points(left_m), drop_repeated_points(right_m)
    if len(left_m) < 2 or len(right_m) < 2:
        raise MapError(f"{where}: a lane boundary has fewer than two distinct points")
    s_left, s_right = arc_length(left_m), arc_length(right_m)
    num = max(len(left_m), len(right_m), int(np.ceil(max(s_left[-1], s_right[-1]))) + 1)
    frac = np.linspace(0.0, 1.0, num)
    return 0.5 * (
        interpolate(s_left, left_m, frac * s_left[-1])
        + interpolate(s_right, right_m, frac * s_right[-1])
    )


def _opt_id(value: Any) -> str | None:
    return None if value is None else str(value)


def _polygon(value: Any, where: str) -> shapely.Polygon | None:
    pts = _points(value, where)
    if len(pts) < 3:
        return None
    poly = shapely.Polygon(pts)
    return poly if poly.is_valid else shapely.make_valid(poly).buffer(0)


def _crosswalk(value: Any, where: str) -> shapely.Polygon | None:
    if not isinstance(value, dict):
        raise MapError(f"{where}: expected an object with edge1 and edge2")
    e1 = _points(value.get("edge1"), f"{where}.edge1")
    e2 = _points(value.get("edge2"), f"{where}.edge2")
    poly = shapely.Polygon(np.vstack([e1, e2[::-1]]))
    return poly if poly.is_valid and poly.area > 0 else shapely.convex_hull(poly)


def _json_points(arr: np.ndarray) -> list[dict[str, float]]:
    return [{"x": round(float(x), 3), "y": round(float(y), 3), "z": 0.0} for x, y in arr]


def write_av2_map(lane_map: LaneMap, path: str | os.PathLike[str]) -> None:
    """Write a lane map in the AV2 map JSON layout (atomically: temp file, then rename)."""
    kind_name = {v: k for k, v in _LANE_KIND.items()}
    segments: dict[str, Any] = {}
    for lane in lane_map.lanes.values():
        seg: dict[str, Any] = {
            "id": lane.lane_id,
            "centerline": _json_points(lane.centerline_m),
            "left_lane_boundary": _json_points(lane.left_boundary_m),
            "right_lane_boundary": _json_points(lane.right_boundary_m),
            "successors": list(lane.successors),
            "predecessors": list(lane.predecessors),
            "left_neighbor_id": lane.left_neighbor,
            "right_neighbor_id": lane.right_neighbor,
            "is_intersection": lane.is_intersection,
            "lane_type": kind_name[lane.kind],
        }
        if lane.speed_limit_mps is not None:
            seg["speed_limit_mps"] = round(float(lane.speed_limit_mps), 3)
        segments[lane.lane_id] = seg
    data = {
        "lane_segments": segments,
        "drivable_areas": {
            str(i): {"id": i, "area_boundary": _json_points(np.asarray(p.exterior.coords)[:-1])}
            for i, p in enumerate(lane_map.drivable_areas)
            if isinstance(p, shapely.Polygon)
        },
        "pedestrian_crossings": {},
    }
    write_text_atomic(Path(path), json.dumps(data, separators=(",", ":")))
