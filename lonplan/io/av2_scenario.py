"""Argoverse 2 motion-forecasting scenarios (``scenario_*.parquet`` + map JSON): read and write.

Lonplan datasets simulated with SUMO use the same layout plus two size columns
(``length_m``, ``width_m``); where those are absent (real AV2 data) every actor gets its
kind's default size. The track ``"AV"`` is the SDV. Times are relative to the first step.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lonplan.errors import DataFormatError, LonplanError
from lonplan.io.atomic import atomic_path
from lonplan.io.av2_map import read_av2_map
from lonplan.map.lane_map import LaneMap
from lonplan.scene import ActorKind, Scene, Track

SDV_TRACK_ID = "AV"
REQUIRED_COLUMNS = (
    "track_id",
    "object_type",
    "timestep",
    "position_x",
    "position_y",
    "heading",
    "velocity_x",
    "velocity_y",
)
_KIND = {
    "vehicle": ActorKind.VEHICLE,
    "bus": ActorKind.BUS,
    "motorcyclist": ActorKind.MOTORCYCLIST,
    "cyclist": ActorKind.CYCLIST,
    "pedestrian": ActorKind.PEDESTRIAN,
    "riderless_bicycle": ActorKind.STATIC,
    "static": ActorKind.STATIC,
    "background": ActorKind.UNKNOWN,
    "construction": ActorKind.STATIC,
    "unknown": ActorKind.UNKNOWN,
}
_TYPE_NAME = {
    ActorKind.VEHICLE: "vehicle",
    ActorKind.BUS: "bus",
    ActorKind.MOTORCYCLIST: "motorcyclist",
    ActorKind.CYCLIST: "cyclist",
    ActorKind.PEDESTRIAN: "pedestrian",
    ActorKind.STATIC: "static",
    ActorKind.UNKNOWN: "unknown",
}
AV2_STEP_S = 0.1


def scenario_files(folder: Path) -> tuple[Path, Path] | None:
    """(parquet, map JSON) of a scenario folder, or None if the folder is not one."""
    parquets = sorted(folder.glob("scenario_*.parquet"))
    maps = sorted(folder.glob("log_map_archive_*.json"))
    if len(parquets) == 1 and len(maps) == 1:
        return parquets[0], maps[0]
    return None


def read_av2_scenario(folder: str | os.PathLike[str], lane_map: LaneMap | None = None) -> Scene:
    """Read one scenario folder; ``lane_map`` skips re-reading a map shared by many scenes."""
    folder = Path(folder)
    files = scenario_files(folder)
    if files is None:
        raise DataFormatError(
            f"{folder}: expected one scenario_*.parquet and one log_map_archive_*.json"
        )
    parquet, map_json = files
    if lane_map is None:
        lane_map = read_av2_map(map_json)
    try:
        table = pq.read_table(parquet)
    except (OSError, pa.ArrowException) as exc:
        raise DataFormatError(f"{parquet}: unreadable parquet ({exc})") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise DataFormatError(f"{parquet}: missing columns {missing}")
    scene_id = parquet.stem.removeprefix("scenario_")
    try:
        return _scene_from_table(table, scene_id, lane_map, str(parquet))
    except LonplanError as exc:
        raise type(exc)(f"{parquet}: {exc}") from None


def _scene_from_table(table: pa.Table, scene_id: str, lane_map: LaneMap, source: str) -> Scene:
    col = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    track_ids, track_index = np.unique(col["track_id"].astype(str), return_inverse=True)
    step = col["timestep"].astype(np.int64)
    if (step < 0).any():
        raise DataFormatError("negative timestep")
    num_steps = int(col["num_timestamps"][0]) if "num_timestamps" in col else int(step.max()) + 1
    num_steps = max(num_steps, int(step.max()) + 1)
    step_s = AV2_STEP_S
    if {"start_timestamp", "end_timestamp"} <= col.keys() and num_steps > 1:
        span_ns = float(col["end_timestamp"][0]) - float(col["start_timestamp"][0])
        step_s = span_ns / (num_steps - 1) / 1e9 if span_ns > 0 else AV2_STEP_S
    shape = (len(track_ids), num_steps)
    valid = np.zeros(shape, dtype=bool)
    valid[track_index, step] = True
    xy = np.zeros((*shape, 2))
    xy[track_index, step, 0] = col["position_x"]
    xy[track_index, step, 1] = col["position_y"]
    vel = np.zeros((*shape, 2))
    vel[track_index, step, 0] = col["velocity_x"]
    vel[track_index, step, 1] = col["velocity_y"]
    heading = np.zeros(shape)
    heading[track_index, step] = col["heading"]
    # One row per track is enough for per-track constants (type and size).
    first_row = np.zeros(len(track_ids), dtype=np.int64)
    first_row[track_index[::-1]] = np.arange(len(track_index))[::-1]
    types = col["object_type"].astype(str)[first_row]
    has_size = "length_m" in col and "width_m" in col
    tracks: dict[str, Track] = {}
    for a, tid in enumerate(track_ids):
        kind = _KIND.get(types[a].lower(), ActorKind.UNKNOWN)
        if has_size:
            size = (float(col["length_m"][first_row[a]]), float(col["width_m"][first_row[a]]))
        else:
            size = kind.default_size_m
        tracks[str(tid)] = Track(
            track_id=str(tid),
            kind=kind,
            xy_m=xy[a],
            heading_rad=heading[a],
            velocity_mps=vel[a],
            valid=valid[a],
            length_m=size[0],
            width_m=size[1],
        )
    return Scene(
        scene_id=scene_id,
        map=lane_map,
        timestamps_s=np.arange(num_steps, dtype=np.float64) * step_s,
        tracks=tracks,
        sdv_id=SDV_TRACK_ID if SDV_TRACK_ID in tracks else None,
        source=source,
    )


def write_av2_scenario(scene: Scene, folder: str | os.PathLike[str], city: str = "sumo") -> Path:
    """Write a scene's tracks as ``folder/scenario_<id>.parquet`` (atomically), sizes included.

    The map is written separately (:func:`lonplan.io.av2_map.write_av2_map`). The SDV's
    track is renamed ``"AV"`` as in AV2. Returns the parquet path.
    """
    folder = Path(folder)
    rows: dict[str, list[np.ndarray]] = {k: [] for k in _COLUMNS}
    n = scene.num_steps
    for track in scene.tracks.values():
        idx = track.valid_indices()
        tid = SDV_TRACK_ID if track.track_id == scene.sdv_id else track.track_id
        rows["track_id"].append(np.full(len(idx), tid, dtype=object))
        rows["object_type"].append(np.full(len(idx), _TYPE_NAME[track.kind], dtype=object))
        rows["timestep"].append(idx)
        rows["position_x"].append(track.xy_m[idx, 0])
        rows["position_y"].append(track.xy_m[idx, 1])
        rows["heading"].append(track.heading_rad[idx])
        rows["velocity_x"].append(track.velocity_mps[idx, 0])
        rows["velocity_y"].append(track.velocity_mps[idx, 1])
        rows["length_m"].append(np.full(len(idx), track.length_m))
        rows["width_m"].append(np.full(len(idx), track.width_m))
    arrays = {k: np.concatenate(v) if v else np.array([]) for k, v in rows.items()}
    total = len(arrays["timestep"])
    start_ns = float(scene.timestamps_s[0] * 1e9)
    arrays["observed"] = np.ones(total, dtype=bool)
    arrays["scenario_id"] = np.full(total, scene.scene_id, dtype=object)
    arrays["start_timestamp"] = np.full(total, start_ns)
    arrays["end_timestamp"] = np.full(total, float(scene.timestamps_s[-1] * 1e9))
    arrays["num_timestamps"] = np.full(total, n, dtype=np.int64)
    arrays["city"] = np.full(total, city, dtype=object)
    table = pa.table({k: pa.array(v) for k, v in arrays.items()})
    path = folder / f"scenario_{scene.scene_id}.parquet"
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


_COLUMNS = (*REQUIRED_COLUMNS, "length_m", "width_m")
