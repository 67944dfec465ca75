import numpy as np
import pytest

from lonplan import ConfigError, candidate_paths
from lonplan.features import (
    ACTOR_FEATURES,
    CURVATURE_STATIONS_M,
    PATH_FEATURES,
    FeatureNormalizer,
    actor_features,
    path_features,
)
from tests.synthetic import fork_map, scene_with, track_along, two_lane_road

A = {name: i for i, name in enumerate(ACTOR_FEATURES)}
P = {name: i for i, name in enumerate(PATH_FEATURES)}


def _accelerating(lateral_m: float = 0.0):
    """5 s along R: speed 10 m/s + 2 m/s^2 * t, offset ``lateral_m`` to the left."""
    t = np.arange(51) * 0.1
    x = 10.0 + 10.0 * t + t**2
    return scene_with(
        two_lane_road(), [track_along("a", np.stack([x, np.full_like(t, lateral_m)], 1))]
    )


def test_actor_features_of_an_accelerating_car():
    scene = _accelerating()
    f = actor_features(scene, "a", 40)
    assert f.shape == (len(ACTOR_FEATURES),) and f.dtype == np.float32
    assert f[A["speed_mps"]] == pytest.approx(10.0 + 2.0 * 4.0, abs=0.05)
    assert f[A["accel_mps2"]] == pytest.approx(2.0, abs=0.05)
    assert f[A["yaw_rate_radps"]] == pytest.approx(0.0, abs=1e-6)
    assert f[A["heading_var_3s"]] == pytest.approx(0.0, abs=1e-9)
    assert f[A["kind_vehicle"]] == 1.0 and f[A["kind_bus"]] == 0.0
    assert (f[A["length_m"]], f[A["width_m"]]) == (4.5, pytest.approx(1.9))
    # No history before the first step: the oldest state repeats, values stay finite.
    assert np.isfinite(actor_features(scene, "a", 0)).all()


def test_yaw_rate_on_a_circle():
    t = np.arange(60) * 0.1
    omega = 0.2  # rad/s on a 50 m circle
    xy = np.stack([50 * np.sin(omega * t), 50 - 50 * np.cos(omega * t)], 1)
    scene = scene_with(two_lane_road(), [track_along("a", xy)])
    f = actor_features(scene, "a", 40)
    assert f[A["yaw_rate_radps"]] == pytest.approx(omega, rel=0.02)
    assert f[A["heading_var_3s"]] > 0


def test_path_relative_state_and_topology():
    scene = _accelerating(lateral_m=0.5)
    paths = candidate_paths(scene, "a", 40)
    r = [p.lane_ids for p in paths].index(("R",))
    f = path_features(scene, "a", 40, paths)
    assert f.shape == (len(paths), len(PATH_FEATURES))
    row = f[r]
    assert row[P["lat_offset_m_0s"]] == pytest.approx(0.5, abs=1e-3)
    assert row[P["heading_err_rad_0s"]] == pytest.approx(0.0, abs=1e-3)
    assert row[P["v_lon_mps_0s"]] == pytest.approx(18.0, abs=0.05)
    assert row[P["v_lon_mps_1s"]] == pytest.approx(16.0, abs=0.05)
    assert row[P["a_lon_mps2"]] == pytest.approx(2.0, abs=0.05)
    assert row[P["start_lane_width_m"]] == pytest.approx(3.6)
    assert row[P["num_intersection_lanes"]] == 0 and row[P["dist_to_branch_m"]] == 200.0
    # The neighbour lane L (3.6 m to the left) sees the actor 3.1 m to its right.
    assert f[1 - r][P["lat_offset_m_0s"]] == pytest.approx(-3.1, abs=1e-3)


def test_curvature_profile_and_branches_on_the_fork():
    t = np.arange(30) * 0.1
    xy = np.stack([10.0 + 10.0 * t, np.zeros_like(t)], 1)
    scene = scene_with(fork_map(), [track_along("a", xy)])
    paths = candidate_paths(scene, "a", 0)
    f = path_features(scene, "a", 0, paths)
    turn = [p.lane_ids for p in paths].index(("A", "C"))
    kappa = f[turn, : len(CURVATURE_STATIONS_M)]
    # A 30 m-radius left turn starts 40 m ahead: curvature 1/30 at 45 and 60 m, 0 before.
    assert kappa[CURVATURE_STATIONS_M.index(45.0)] == pytest.approx(1 / 30, rel=0.05)
    assert kappa[CURVATURE_STATIONS_M.index(10.0)] == pytest.approx(0.0, abs=1e-6)
    assert f[1 - turn, P["max_abs_curvature"]] == pytest.approx(0.0, abs=1e-6)
    assert f[turn, P["dist_to_branch_m"]] == pytest.approx(40.0, abs=0.5)
    assert f[turn, P["num_intersection_lanes"]] == 1
    assert f[turn, P["dist_to_intersection_m"]] == pytest.approx(40.0, abs=0.5)


def test_normalizer_standardizes_and_checks_feature_counts():
    rng = np.random.default_rng(0)
    a = rng.normal(3.0, 2.0, size=(500, len(ACTOR_FEATURES))).astype(np.float32)
    p = rng.normal(-1.0, 0.5, size=(700, len(PATH_FEATURES))).astype(np.float32)
    a[:, 0] = 7.0  # a constant feature standardizes to 0 (std = inf), no division by zero
    norm = FeatureNormalizer.fit(a, p)
    z = norm.path(p)
    assert np.abs(z.mean(0)).max() < 1e-4 and np.abs(z.std(0) - 1).max() < 1e-3
    assert (norm.actor(a)[:, 0] == 0).all() and np.isinf(norm.actor_std[0])
    assert (norm.actor(a + 1.0)[:, 0] == 0).all()  # another source's value does not matter
    far = a.copy()
    far[:, 1] = 1e6
    assert norm.actor(far)[:, 1].max() == 6.0  # clipped
    round_trip = FeatureNormalizer.from_arrays(norm.to_arrays())
    np.testing.assert_array_equal(round_trip.path_std, norm.path_std)
    bad = {**norm.to_arrays(), "path_mean": norm.path_mean[:-1]}
    with pytest.raises(ConfigError, match="path features"):
        FeatureNormalizer.from_arrays(bad)
    with pytest.raises(ConfigError, match="empty training split"):
        FeatureNormalizer.fit(a[:0], p)
