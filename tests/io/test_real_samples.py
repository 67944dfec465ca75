"""Every reader on the real samples under tests/data, through `lonplan.io.load_scenes`.

Statistics, chosen so that real annotation noise passes and a broken transform does not:

- on the map: every valid position lies within the map's lane bounds plus 100 m (AV2
  annotations reach past the cropped map);
- on the lanes: of the moving-vehicle positions (speed > 2 m/s) that lie inside the convex
  hull of the map's lanes (where the map has lanes to be on), >= 90 % are within 2 m of a
  lane polygon; a wrong frame or a swapped axis puts most of them tens of metres off;
- heading: for moving vehicles, the heading agrees with the direction of motion (the
  displacement between consecutive valid steps, and the velocity) within 20 degrees at
  >= 90 % of the steps faster than 2 m/s.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pyarrow.feather as feather
import pytest
import shapely
from scipy.spatial.transform import Rotation

from lonplan.io import Layout, find_sources
from lonplan.io.av2_sensor import AV_REAR_AXLE_TO_CENTER_M, SDV_TRACK_ID
from lonplan.scene import ActorKind, Scene

HAS_COMMONROAD = importlib.util.find_spec("commonroad") is not None
needs_commonroad = pytest.mark.skipif(not HAS_COMMONROAD, reason="needs lonplan[commonroad]")

MF = "av2/motion_forecasting/0a1e6f0a-1817-4a98-b02e-db8c9327d151"
LOG_7FAB = "av2/sensor_logs/7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
LOG_ADCF = "av2/sensor_logs/adcf7d18-0510-35b0-a2fa-b4cea13a6d76"
US101 = "commonroad/USA_US101-23_1_T-1.xml"
LANKER = "commonroad/USA_Lanker-2_9_T-1.xml"

SAMPLES = [
    pytest.param(MF, Layout.AV2_MOTION, id="av2-forecasting"),
    pytest.param(LOG_7FAB, Layout.AV2_SENSOR, id="av2-sensor-7fab"),
    pytest.param(LOG_ADCF, Layout.AV2_SENSOR, id="av2-sensor-adcf"),
    pytest.param(US101, Layout.COMMONROAD, id="cr-us101", marks=needs_commonroad),
    pytest.param(LANKER, Layout.COMMONROAD, id="cr-lanker", marks=needs_commonroad),
]
SENSOR_LOGS = [
    pytest.param(LOG_7FAB, id="av2-sensor-7fab"),
    pytest.param(LOG_ADCF, id="av2-sensor-adcf"),
]
VEHICLE_KINDS = (ActorKind.VEHICLE, ActorKind.BUS)
MOVING_MPS = 2.0


def _one_scene(real_scene, sample: str) -> Scene:
    scenes, _ = real_scene(sample)
    assert len(scenes) == 1
    return scenes[0]


def _vehicles(scene: Scene):
    return [t for t in scene.tracks.values() if t.kind in VEHICLE_KINDS]


def _moving_vehicle_xy(scene: Scene) -> np.ndarray:
    """(N,2) positions of vehicle-kind tracks at valid steps faster than 2 m/s."""
    rows = [t.xy_m[t.valid & (t.speed_mps > MOVING_MPS)] for t in _vehicles(scene)]
    return np.vstack([np.zeros((0, 2)), *rows])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs((a - b + np.pi) % (2 * np.pi) - np.pi))


def _heading_errors_deg(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Heading vs. displacement and heading vs. velocity (degrees), moving-vehicle steps."""
    vs_motion, vs_velocity = [], []
    for t in _vehicles(scene):
        idx = t.valid_indices()
        pair = np.flatnonzero(np.diff(idx) == 1)
        i0, i1 = idx[pair], idx[pair + 1]
        step = t.xy_m[i1] - t.xy_m[i0]
        fast = np.linalg.norm(step, axis=1) / np.diff(scene.timestamps_s)[i0] > MOVING_MPS
        h0, h1 = t.heading_rad[i0], t.heading_rad[i1]
        mean_heading = np.arctan2(np.sin(h0) + np.sin(h1), np.cos(h0) + np.cos(h1))
        motion = np.arctan2(step[:, 1], step[:, 0])
        vs_motion.append(_angle_deg(motion, mean_heading)[fast])
        moving = t.valid & (t.speed_mps > MOVING_MPS)
        velocity_dir = np.arctan2(t.velocity_mps[moving, 1], t.velocity_mps[moving, 0])
        vs_velocity.append(_angle_deg(velocity_dir, t.heading_rad[moving]))
    return np.concatenate(vs_motion), np.concatenate(vs_velocity)


@pytest.mark.parametrize(("sample", "layout"), SAMPLES)
def test_layout_is_detected(data_dir, sample, layout):
    [source] = find_sources(data_dir / sample)
    assert source.layout is layout
    assert source.path == data_dir / sample


@pytest.mark.parametrize(("sample", "layout"), SAMPLES)
def test_time_base_is_10_hz(real_scene, sample, layout):
    scene = _one_scene(real_scene, sample)
    assert scene.timestamps_s[0] == 0.0
    step_s = np.diff(scene.timestamps_s)
    assert np.median(step_s) == pytest.approx(0.1, abs=1e-3)
    np.testing.assert_allclose(step_s, 0.1, atol=5e-3)  # AV2 lidar sweeps jitter by a few ms
    assert scene.duration_s > 9.0


@pytest.mark.parametrize(("sample", "layout"), SAMPLES)
def test_tracks_land_on_their_map(real_scene, sample, layout):
    scene = _one_scene(real_scene, sample)
    x0, y0, x1, y1 = scene.map.bounds_m()
    margin_m = 100.0
    for track in scene.tracks.values():
        xy = track.xy_m[track.valid]
        inside = (
            (xy[:, 0] >= x0 - margin_m)
            & (xy[:, 0] <= x1 + margin_m)
            & (xy[:, 1] >= y0 - margin_m)
            & (xy[:, 1] <= y1 + margin_m)
        )
        assert inside.all(), f"track {track.track_id} leaves the map at {xy[~inside][0]}"


@pytest.mark.parametrize(("sample", "layout"), SAMPLES)
def test_moving_vehicles_lie_on_lanes(real_scene, sample, layout):
    scene = _one_scene(real_scene, sample)
    xy = _moving_vehicle_xy(scene)
    assert len(xy) > 100
    coverage = shapely.convex_hull(shapely.union_all(scene.map.lane_polygons))
    covered = shapely.contains_xy(coverage, xy[:, 0], xy[:, 1])
    assert covered.mean() > 0.5
    distance_m = scene.map.distance_to_lanes(xy[covered])
    assert np.mean(distance_m <= 2.0) >= 0.9


@pytest.mark.parametrize(("sample", "layout"), SAMPLES)
def test_headings_agree_with_motion(real_scene, sample, layout):
    scene = _one_scene(real_scene, sample)
    vs_motion, vs_velocity = _heading_errors_deg(scene)
    assert len(vs_motion) > 100 and len(vs_velocity) > 100
    assert np.mean(vs_motion < 20.0) >= 0.9
    assert np.mean(vs_velocity < 20.0) >= 0.9


@pytest.mark.parametrize(("sample", "layout"), SAMPLES)
def test_vehicle_sizes_are_plausible(real_scene, sample, layout):
    scene = _one_scene(real_scene, sample)
    length_m = np.array([t.length_m for t in _vehicles(scene)])
    width_m = np.array([t.width_m for t in _vehicles(scene)])
    assert len(length_m) >= 10
    assert ((length_m >= 2.5) & (length_m <= 20.0)).all()
    # AV2 cuboids of a truck cab (3.26 m) and a bus (3.91 m) are wider than any road vehicle
    # body: mirrors or a loose box. All within 4 m, nearly all within 3.2 m.
    assert ((width_m >= 1.2) & (width_m <= 4.0)).all()
    assert np.mean(width_m <= 3.2) >= 0.95


@pytest.mark.parametrize(("sample", "layout"), SAMPLES)
def test_sdv(real_scene, sample, layout):
    scene = _one_scene(real_scene, sample)
    if layout is Layout.COMMONROAD:
        assert scene.sdv_id is None  # a planning problem's ego has no recorded trajectory
    else:
        assert scene.sdv_id == "AV"
        assert scene.track("AV").valid.sum() > 0.9 * scene.num_steps


# --- AV2 sensor logs -----------------------------------------------------------------------


def _poses_at_annotations(data_dir, sample: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses matched by exact timestamp (the samples have them): (T,), (T,3) xyz, (T,) yaw."""
    ann_ns = np.unique(
        feather.read_table(data_dir / sample / "annotations.feather")["timestamp_ns"].to_numpy()
    )
    poses = feather.read_table(data_dir / sample / "city_SE3_egovehicle.feather").to_pydict()
    pose_ns = np.asarray(poses["timestamp_ns"])
    row = np.array([int(np.flatnonzero(pose_ns == t)[0]) for t in ann_ns])
    quat_xyzw = np.stack([np.asarray(poses[k])[row] for k in ("qx", "qy", "qz", "qw")], axis=1)
    xyz = np.stack([np.asarray(poses[k])[row] for k in ("tx_m", "ty_m", "tz_m")], axis=1)
    yaw = Rotation.from_quat(quat_xyzw).as_euler("zyx")[:, 0]
    return ann_ns, xyz, yaw


@pytest.mark.parametrize("sample", SENSOR_LOGS)
def test_sensor_ego_follows_its_poses(real_scene, data_dir, sample):
    scene = _one_scene(real_scene, sample)
    ann_ns, xyz, yaw = _poses_at_annotations(data_dir, sample)
    ego = scene.track(SDV_TRACK_ID)
    assert ego.kind is ActorKind.VEHICLE and ego.valid.all()
    np.testing.assert_allclose(scene.timestamps_s, (ann_ns - ann_ns[0]) * 1e-9)
    forward = np.stack([np.cos(ego.heading_rad), np.sin(ego.heading_rad)], axis=1)
    rear_axle = ego.xy_m - AV_REAR_AXLE_TO_CENTER_M * forward
    np.testing.assert_allclose(rear_axle, xyz[:, :2], atol=1e-6)
    np.testing.assert_allclose(_angle_deg(ego.heading_rad, yaw), 0.0, atol=1.0)
    # The speed integrates to the distance driven.
    path_m = np.linalg.norm(np.diff(ego.xy_m, axis=0), axis=1).sum()
    speed = ego.speed_mps
    integral_m = np.sum(0.5 * (speed[1:] + speed[:-1]) * np.diff(scene.timestamps_s))
    assert path_m > 10.0
    assert integral_m == pytest.approx(path_m, rel=0.05)
    # The ego drives on its lanes.
    assert np.mean(scene.map.distance_to_lanes(ego.xy_m) <= 1.0) >= 0.95


@pytest.mark.parametrize("sample", SENSOR_LOGS)
def test_sensor_cuboids_go_to_the_city_frame(real_scene, data_dir, sample):
    """Independent check of the 3D transform on 200 cuboids, with scipy's rotations."""
    scene = _one_scene(real_scene, sample)
    ann_ns, _, _ = _poses_at_annotations(data_dir, sample)
    poses = feather.read_table(data_dir / sample / "city_SE3_egovehicle.feather").to_pydict()
    pose_ns = np.asarray(poses["timestamp_ns"])
    ann = feather.read_table(data_dir / sample / "annotations.feather").to_pydict()
    rows = np.random.default_rng(0).choice(len(ann["timestamp_ns"]), 200, replace=False)
    for i in rows:
        p = int(np.flatnonzero(pose_ns == ann["timestamp_ns"][i])[0])
        city_from_ego = Rotation.from_quat([poses[k][p] for k in ("qx", "qy", "qz", "qw")])
        ego_from_box = Rotation.from_quat([ann[k][i] for k in ("qx", "qy", "qz", "qw")])
        center = city_from_ego.apply([ann[k][i] for k in ("tx_m", "ty_m", "tz_m")])
        center = center + [poses[k][p] for k in ("tx_m", "ty_m", "tz_m")]
        forward = (city_from_ego * ego_from_box).apply([1.0, 0.0, 0.0])
        t = int(np.searchsorted(ann_ns, ann["timestamp_ns"][i]))
        track = scene.track(ann["track_uuid"][i])
        assert track.valid[t]
        np.testing.assert_allclose(track.xy_m[t], center[:2], atol=1e-6)
        assert _angle_deg(track.heading_rad[t], np.arctan2(forward[1], forward[0])) < 1e-6


def test_sensor_log_kinds(real_scene):
    kinds = {t.kind for t in _one_scene(real_scene, LOG_ADCF).tracks.values()}
    assert {ActorKind.VEHICLE, ActorKind.BUS, ActorKind.PEDESTRIAN, ActorKind.STATIC} <= kinds
    kinds = {t.kind for t in _one_scene(real_scene, LOG_7FAB).tracks.values()}
    assert {ActorKind.CYCLIST, ActorKind.MOTORCYCLIST} <= kinds
