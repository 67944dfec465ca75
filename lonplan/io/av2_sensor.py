"""Argoverse 2 sensor-dataset logs: 3D cuboid annotations + ego poses + map, as a :class:`Scene`.

A log folder holds

- ``annotations.feather``: one row per cuboid (``timestamp_ns, track_uuid, category,
  length_m, width_m, tx_m, ty_m, tz_m, qw, qx, qy, qz``, ...), **in the ego-vehicle frame at
  that timestamp**;
- ``city_SE3_egovehicle.feather``: ego poses ``city_from_egovehicle`` (``timestamp_ns, qw, qx,
  qy, qz, tx_m, ty_m, tz_m``) at a higher rate than the annotations;
- ``map/log_map_archive_*.json``: the log's map in the city frame (read by
  :func:`lonplan.io.av2_map.read_av2_map`).

Conversion (every step vectorized over rows; the only Python loop is over tracks):

- Time base: the sorted unique annotation timestamps (10 Hz), in seconds after the first.
- Each annotation timestamp takes the ego pose with the same timestamp, or the nearest one;
  a nearest pose more than :data:`MAX_POSE_GAP_NS` (50 ms) away raises
  :class:`DataFormatError`.
- Cuboid centers go to the city frame in 3D (``city_from_ego @ center``) and drop z; the
  heading is the yaw of the cuboid's +x axis in the city frame.
- Velocities: finite differences of the city-frame centers over consecutive valid steps,
  central where possible, lightly smoothed (:func:`lonplan.io.motion.velocity_from_positions`).
  AV2 cuboids carry no velocities.
- Sizes: the median over the track's cuboids. Kind: from the track's first cuboid category
  (see :data:`CATEGORY_KIND`; unknown categories map to ``UNKNOWN``).
- The ego vehicle becomes track ``"AV"``, the SDV: its poses sampled at the annotation
  timestamps, with a 2nd-generation Ford Fusion Hybrid's footprint (4.87 m x 1.85 m). The
  AV2 ego-vehicle frame has its origin at the center of the rear axle, so the footprint
  center is placed :data:`AV_REAR_AXLE_TO_CENTER_M` ahead of the pose.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.feather as feather

from lonplan.errors import DataFormatError, LonplanError
from lonplan.geometry import FloatArray
from lonplan.io.av2_map import read_av2_map
from lonplan.io.motion import velocity_from_positions
from lonplan.map.lane_map import LaneMap
from lonplan.scene import ActorKind, Scene, Track

ANNOTATIONS_FILE = "annotations.feather"
POSES_FILE = "city_SE3_egovehicle.feather"
SDV_TRACK_ID = "AV"

MAX_POSE_GAP_NS = 50_000_000
"""Largest allowed gap (ns) between an annotation timestamp and the nearest ego pose."""

AV_LENGTH_M = 4.87
AV_WIDTH_M = 1.85
"""Footprint of Argo's Ford Fusion Hybrid (2nd generation: 4.87 m long, 1.85 m wide body)."""
AV_REAR_AXLE_TO_CENTER_M = 1.35
"""Distance from the rear axle (the AV2 ego frame's origin) forward to the footprint center."""

ANNOTATION_COLUMNS = (
    "timestamp_ns",
    "track_uuid",
    "category",
    "length_m",
    "width_m",
    "tx_m",
    "ty_m",
    "tz_m",
    "qw",
    "qx",
    "qy",
    "qz",
)
POSE_COLUMNS = ("timestamp_ns", "qw", "qx", "qy", "qz", "tx_m", "ty_m", "tz_m")

_V, _B = ActorKind.VEHICLE, ActorKind.BUS
CATEGORY_KIND: dict[str, ActorKind] = {
    # Vehicles that drive in lanes.
    "REGULAR_VEHICLE": _V,
    "LARGE_VEHICLE": _V,
    "BOX_TRUCK": _V,
    "TRUCK": _V,
    "TRUCK_CAB": _V,
    "VEHICULAR_TRAILER": _V,
    "BUS": _B,
    "SCHOOL_BUS": _B,
    "ARTICULATED_BUS": _B,
    # Two-wheelers (with or without a rider, as AV2 annotates them).
    "MOTORCYCLE": ActorKind.MOTORCYCLIST,
    "MOTORCYCLIST": ActorKind.MOTORCYCLIST,
    "BICYCLE": ActorKind.CYCLIST,
    "BICYCLIST": ActorKind.CYCLIST,
    # People, and what people push or ride at walking pace.
    "PEDESTRIAN": ActorKind.PEDESTRIAN,
    "OFFICIAL_SIGNALER": ActorKind.PEDESTRIAN,
    "STROLLER": ActorKind.PEDESTRIAN,
    "WHEELCHAIR": ActorKind.PEDESTRIAN,
    "WHEELED_RIDER": ActorKind.PEDESTRIAN,
    # Objects that do not move on their own.
    "BOLLARD": ActorKind.STATIC,
    "CONSTRUCTION_CONE": ActorKind.STATIC,
    "CONSTRUCTION_BARREL": ActorKind.STATIC,
    "SIGN": ActorKind.STATIC,
    "STOP_SIGN": ActorKind.STATIC,
    "MOBILE_PEDESTRIAN_CROSSING_SIGN": ActorKind.STATIC,
    "MESSAGE_BOARD_TRAILER": ActorKind.STATIC,
    "TRAFFIC_LIGHT_TRAILER": ActorKind.STATIC,
    "MOBILE_PEDESTRIAN_SIGN": ActorKind.STATIC,
    "WHEELED_DEVICE": ActorKind.STATIC,
    # Animals, and rail vehicles (which follow rails, not lanes).
    "DOG": ActorKind.UNKNOWN,
    "ANIMAL": ActorKind.UNKNOWN,
    "RAILED_VEHICLE": ActorKind.UNKNOWN,
}
"""AV2 sensor-dataset cuboid category -> actor kind; categories not listed are ``UNKNOWN``."""


def sensor_log_files(folder: Path) -> tuple[Path, Path, Path]:
    """(annotations, poses, map JSON) of a sensor-log folder; :class:`DataFormatError` if absent."""
    annotations = folder / ANNOTATIONS_FILE
    poses = folder / POSES_FILE
    maps = sorted((folder / "map").glob("log_map_archive_*.json"))
    missing = [str(p.relative_to(folder)) for p in (annotations, poses) if not p.is_file()]
    if not maps:
        missing.append("map/log_map_archive_*.json")
    if missing:
        raise DataFormatError(f"{folder}: not an AV2 sensor log, missing {', '.join(missing)}")
    if len(maps) > 1:
        raise DataFormatError(
            f"{folder / 'map'}: expected one log_map_archive_*.json, found {len(maps)}"
        )
    return annotations, poses, maps[0]


def read_av2_sensor_log(folder: str | os.PathLike[str], lane_map: LaneMap | None = None) -> Scene:
    """Read one AV2 sensor log folder into a scene in the city frame (see the module docstring).

    Args:
        folder: the log folder (its name is the scene id).
        lane_map: the log's map, when already read (skips reading ``map/*.json``).

    Returns:
        A :class:`Scene` with T = the number of annotation timestamps, every annotated
        track, and the ego vehicle as track ``"AV"`` (``sdv_id``).

    Raises:
        DataFormatError: a file is missing or unreadable, a column is missing or holds NaN,
            a (track, timestamp) pair is repeated, or no ego pose lies within 50 ms of an
            annotation timestamp.
        MapError: the map JSON is malformed.
    """
    folder = Path(folder)
    annotations_path, poses_path, map_path = sensor_log_files(folder)
    if lane_map is None:
        lane_map = read_av2_map(map_path)
    ann = _read_columns(annotations_path, ANNOTATION_COLUMNS, ("track_uuid", "category"))
    poses = _read_columns(poses_path, POSE_COLUMNS, ())
    try:
        return _scene(folder, ann, poses, annotations_path, poses_path, lane_map)
    except LonplanError as exc:
        message = str(exc)
        raise type(exc)(
            message if message.startswith(str(folder)) else f"{folder}: {message}"
        ) from None


def _read_columns(
    path: Path, columns: tuple[str, ...], string_columns: tuple[str, ...]
) -> dict[str, np.ndarray]:
    """The named columns of a feather file as numpy arrays; numeric ones checked finite."""
    try:
        table = feather.read_table(path, columns=None, memory_map=False)
    except (OSError, pa.ArrowException) as exc:
        raise DataFormatError(f"{path}: unreadable feather file ({exc})") from None
    missing = [c for c in columns if c not in table.column_names]
    if missing:
        raise DataFormatError(f"{path}: missing columns {missing}")
    if table.num_rows == 0:
        raise DataFormatError(f"{path}: has no rows")
    out: dict[str, np.ndarray] = {}
    for name in columns:
        column = table.column(name)
        if column.null_count:
            raise DataFormatError(f"{path}: column {name!r} has {column.null_count} null values")
        if name in string_columns:
            out[name] = column.to_numpy(zero_copy_only=False).astype(str)
            continue
        try:
            values = column.to_numpy(zero_copy_only=False)
            arr = values.astype(np.int64 if name == "timestamp_ns" else np.float64)
        except (TypeError, ValueError) as exc:
            raise DataFormatError(f"{path}: column {name!r} is not numeric ({exc})") from None
        if arr.dtype == np.float64:
            bad = ~np.isfinite(arr)
            if bad.any():
                raise DataFormatError(
                    f"{path}: column {name!r} has NaN or infinite values in "
                    f"{int(bad.sum())} rows (first row {int(np.flatnonzero(bad)[0])})"
                )
        out[name] = arr
    return out


def _rotations(
    qw: FloatArray, qx: FloatArray, qy: FloatArray, qz: FloatArray, where: str
) -> FloatArray:
    """Rotation matrices (N,3,3) from unit quaternions (N,) each; normalized first."""
    q = np.stack([qw, qx, qy, qz], axis=1)
    norm = np.linalg.norm(q, axis=1)
    if (norm < 1e-9).any():
        raise DataFormatError(f"{where}: zero quaternion in row {int(np.argmax(norm < 1e-9))}")
    w, x, y, z = (q / norm[:, None]).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1),
        ],
        axis=1,
    )


def match_poses(
    query_ns: npt.NDArray[np.int64], pose_ns: npt.NDArray[np.int64], where: str
) -> npt.NDArray[np.int64]:
    """Index (Q,) of the pose nearest in time to each query timestamp (Q,) (exact when present).

    Args:
        query_ns: (Q,) timestamps to match, in nanoseconds.
        pose_ns: (N,) pose timestamps, in nanoseconds, in any order.
        where: the pose file, for messages.

    Raises:
        DataFormatError: the nearest pose of some query is more than 50 ms away.
    """
    order = np.argsort(pose_ns, kind="stable")
    sorted_ns = pose_ns[order]
    right = np.clip(np.searchsorted(sorted_ns, query_ns), 0, len(sorted_ns) - 1)
    left = np.clip(right - 1, 0, len(sorted_ns) - 1)
    gap_right = np.abs(sorted_ns[right] - query_ns)
    gap_left = np.abs(sorted_ns[left] - query_ns)
    nearest = np.where(gap_left < gap_right, left, right)
    gap = np.minimum(gap_left, gap_right)
    too_far = gap > MAX_POSE_GAP_NS
    if too_far.any():
        i = int(np.argmax(gap))
        raise DataFormatError(
            f"{where}: no ego pose within {MAX_POSE_GAP_NS / 1e6:.0f} ms of "
            f"{int(too_far.sum())} annotation timestamps (worst: {int(query_ns[i])} ns, nearest "
            f"pose {gap[i] / 1e6:.1f} ms away)"
        )
    return order[nearest]


def _scene(
    folder: Path,
    ann: dict[str, np.ndarray],
    poses: dict[str, np.ndarray],
    annotations_path: Path,
    poses_path: Path,
    lane_map: LaneMap,
) -> Scene:
    ts_ns, t_index = np.unique(ann["timestamp_ns"], return_inverse=True)
    track_ids, a_index = np.unique(ann["track_uuid"], return_inverse=True)
    if SDV_TRACK_ID in track_ids:
        raise DataFormatError(f"{annotations_path}: a track_uuid is {SDV_TRACK_ID!r}, the SDV's id")
    num_t, num_a = len(ts_ns), len(track_ids)
    flat = a_index * num_t + t_index
    uniq, counts = np.unique(flat, return_counts=True)
    if (counts > 1).any():
        dup = int(uniq[np.argmax(counts > 1)])
        raise DataFormatError(
            f"{annotations_path}: track {str(track_ids[dup // num_t])!r} has several cuboids at "
            f"timestamp {int(ts_ns[dup % num_t])} ns"
        )

    # city_from_ego at each annotation timestamp (T,3,3) and (T,3).
    pose_index = match_poses(ts_ns, poses["timestamp_ns"], str(poses_path))
    rot_all = _rotations(poses["qw"], poses["qx"], poses["qy"], poses["qz"], str(poses_path))
    city_rot = rot_all[pose_index]
    city_t = np.stack([poses["tx_m"], poses["ty_m"], poses["tz_m"]], axis=1)[pose_index]

    # Cuboids to the city frame, one row each.
    center_ego = np.stack([ann["tx_m"], ann["ty_m"], ann["tz_m"]], axis=1)
    row_rot = city_rot[t_index]
    center_city = np.einsum("nij,nj->ni", row_rot, center_ego) + city_t[t_index]
    cuboid_rot = _rotations(ann["qw"], ann["qx"], ann["qy"], ann["qz"], str(annotations_path))
    forward_city = np.einsum("nij,nj->ni", row_rot, cuboid_rot[:, :, 0])
    heading_row = np.arctan2(forward_city[:, 1], forward_city[:, 0])

    timestamps_s = (ts_ns - ts_ns[0]).astype(np.float64) * 1e-9
    valid = np.zeros((num_a, num_t), dtype=bool)
    valid[a_index, t_index] = True
    xy = np.zeros((num_a, num_t, 2))
    xy[a_index, t_index] = center_city[:, :2]
    heading = np.zeros((num_a, num_t))
    heading[a_index, t_index] = heading_row
    velocity = velocity_from_positions(xy, valid, timestamps_s)
    # Per-track medians of the sizes (NaN marks the steps without a cuboid, only here).
    sizes = np.full((2, num_a, num_t), np.nan)
    sizes[0, a_index, t_index] = ann["length_m"]
    sizes[1, a_index, t_index] = ann["width_m"]
    length_m, width_m = np.nanmedian(sizes, axis=2)
    first_row = np.zeros(num_a, dtype=np.int64)
    first_row[a_index[::-1]] = np.arange(len(a_index))[::-1]
    categories = ann["category"][first_row]

    tracks: dict[str, Track] = {SDV_TRACK_ID: _ego_track(city_rot, city_t, timestamps_s)}
    for a, tid in enumerate(track_ids):
        tracks[str(tid)] = Track(
            track_id=str(tid),
            kind=CATEGORY_KIND.get(str(categories[a]).upper(), ActorKind.UNKNOWN),
            xy_m=xy[a],
            heading_rad=heading[a],
            velocity_mps=velocity[a],
            valid=valid[a],
            length_m=float(length_m[a]),
            width_m=float(width_m[a]),
        )
    return Scene(
        scene_id=folder.name,
        map=lane_map,
        timestamps_s=timestamps_s,
        tracks=tracks,
        sdv_id=SDV_TRACK_ID,
        source=str(folder),
    )


def _ego_track(city_rot: FloatArray, city_t: FloatArray, timestamps_s: FloatArray) -> Track:
    """The SDV's track from its poses (T,3,3), (T,3): footprint center ahead of the rear axle."""
    forward = city_rot[:, :, 0]
    heading = np.arctan2(forward[:, 1], forward[:, 0])
    xy = city_t[:, :2] + AV_REAR_AXLE_TO_CENTER_M * np.stack(
        [np.cos(heading), np.sin(heading)], axis=1
    )
    valid = np.ones(len(timestamps_s), dtype=bool)
    velocity = velocity_from_positions(xy[None], valid[None], timestamps_s)[0]
    return Track(
        track_id=SDV_TRACK_ID,
        kind=ActorKind.VEHICLE,
        xy_m=xy,
        heading_rad=heading,
        velocity_mps=velocity,
        valid=valid,
        length_m=AV_LENGTH_M,
        width_m=AV_WIDTH_M,
    )
