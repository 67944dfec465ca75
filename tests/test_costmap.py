"""The cost map: layers, their combination over actors, off-road cells, sampling, errors."""

from __future__ import annotations

import dataclasses
import itertools
import warnings

import matplotlib
import numpy as np
import pytest
import shapely

from lonplan.config import TIMING_DEFAULT, UKF_DEFAULT, ReachLevels
from lonplan.costmap import (
    CostMap,
    actor_layers,
    costmap,
    mode_trajectories,
    offroad_mask,
)
from lonplan.errors import ConfigError, SceneError
from lonplan.grid import GridSpec, swept_footprint_share, swept_footprint_share_by_span
from lonplan.map import LaneMap
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.predictors.registry import ConstantVelocityPredictor, LONPredictor, UKFPredictor
from lonplan.scene import ActorKind, Scene
from tests.synthetic import lane_from_centerline, scene_with, straight, track_along, two_lane_road

matplotlib.use("Agg")

STEPS = 50  # 5 s of history at 10 Hz; the cost map is built at the last step
T_NOW = STEPS - 1


def _straight_track(track_id, x0, y, speed, kind=ActorKind.VEHICLE, vy=0.0, size=(4.5, 1.9)):
    t = np.arange(STEPS) * 0.1
    xy = np.stack([x0 + speed * (t - t[-1]), y + vy * (t - t[-1])], axis=1)
    return track_along(track_id, xy, kind=kind, size=size)


@pytest.fixture(scope="module")
def road_scene() -> Scene:
    """Two-lane road: the SDV at x = 50 (lane R), a car ahead on R, a car on L, a pedestrian."""
    tracks = [
        _straight_track("sdv", 50.0, 0.0, 10.0),
        _straight_track("ahead", 80.0, 0.0, 10.0),
        _straight_track("left", 65.0, 3.6, 12.0),
        _straight_track("walker", 70.0, 12.0, 0.0, ActorKind.PEDESTRIAN, vy=-1.2, size=(0.6, 0.6)),
    ]
    return dataclasses.replace(scene_with(two_lane_road(), tracks), sdv_id="sdv")


SPEC = GridSpec.world_aligned([50.0, 0.0], (120.0, 40.0), 0.5)


@pytest.fixture(scope="module")
def lon_map(road_scene) -> CostMap:
    return costmap(road_scene, spec=SPEC)


@pytest.fixture(scope="module")
def predictions(road_scene) -> dict:
    ids = ["ahead", "left", "walker"]
    out = dict(LONPredictor().predict_all(road_scene, T_NOW, ids, 9.0))
    # The cost map fills in unserved actors with the UKF's default noise (not UKF_TUNED).
    fill = UKFPredictor(UKF_DEFAULT)
    out.update(fill.predict_all(road_scene, T_NOW, [a for a in ids if a not in out]))
    return out


# --- layers ------------------------------------------------------------------------------------


def test_layers_are_probabilities_with_the_documented_shapes(lon_map):
    assert lon_map.spec == SPEC
    assert lon_map.t_index == T_NOW
    assert lon_map.occupancy.shape == SPEC.shape
    np.testing.assert_allclose(lon_map.time_edges_s, np.arange(10.0))
    assert lon_map.occupancy_by_time.shape == (9, *SPEC.shape)
    for layer in (lon_map.occupancy, lon_map.occupancy_by_time):
        assert np.isfinite(layer).all() and layer.min() >= 0 and layer.max() <= 1
    assert lon_map.offroad.dtype == bool


def test_occupancy_is_one_minus_the_product_over_actors(lon_map, predictions):
    # Per-actor layers on the whole grid combine into the cost map computed on windows.
    assert set(lon_map.served_by) == {"ahead", "left", "walker"}
    assert isinstance(predictions["ahead"], PathOccupancy)
    assert isinstance(predictions["walker"], TrajectoryMixture)
    layers = {a: actor_layers(SPEC, p) for a, p in predictions.items()}
    free = np.prod([1 - lay.occupancy for lay in layers.values()], axis=0)
    np.testing.assert_allclose(lon_map.occupancy, 1 - free, atol=1e-12)
    free_t = np.prod([1 - lay.occupancy_by_time for lay in layers.values()], axis=0)
    np.testing.assert_allclose(lon_map.occupancy_by_time, 1 - free_t, atol=1e-12)
    # Each actor's own grid, e.g. the car ahead: its current footprint is certain.
    ahead = layers["ahead"].occupancy
    assert ahead.max() <= 1 and ahead.min() >= 0
    assert lon_map.sample(np.array([[80.0, 0.0]]))[0] == pytest.approx(1.0)


def test_the_sdv_is_not_in_the_layers(lon_map):
    assert "sdv" not in lon_map.served_by and "sdv" not in lon_map.trajectories
    # The SDV's footprint (x 47.75..52.25 on lane R): no other actor is there or behind it.
    xs, ys = np.meshgrid(np.linspace(47.8, 52.2, 9), np.linspace(-0.9, 0.9, 5))
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1)
    assert lon_map.sample(pts).max() == 0.0
    assert lon_map.sample(pts, "occupancy_by_time").max() == 0.0


def test_a_pedestrian_enters_through_the_ukf(lon_map):
    assert lon_map.served_by == {"ahead": "lon", "left": "lon", "walker": "ukf"}
    (traj,) = lon_map.trajectories["walker"]
    assert traj.probability == 1.0 and traj.early is not None and traj.late is not None
    # Walking towards -y at 1.2 m/s: where it stands now is occupied, and 3 m further on
    # within the bin of second 2 to 3, not in the first second.
    assert lon_map.sample(np.array([[70.0, 12.0]]))[0] > 0.9
    ahead_3m = np.array([[70.0, 12.0 - 1.2 * 2.5]])
    assert lon_map.sample(ahead_3m, "occupancy_by_time", time_s=2.5)[0] > 0.3
    assert lon_map.sample(ahead_3m, "occupancy_by_time", time_s=0.5)[0] < 0.1


def test_time_bins_move_the_car_ahead_along_its_lane(road_scene, predictions):
    spec = GridSpec.world_aligned([150.0, 1.8], (200.0, 20.0), 0.5)  # holds its 9 s
    layers = actor_layers(spec, predictions["ahead"])
    trajs = layers.trajectories
    assert trajs and all(0 < tr.probability <= 1 for tr in trajs)
    assert [tr.probability for tr in trajs] == sorted(
        (tr.probability for tr in trajs), reverse=True
    )
    x = spec.cell_centers_world()[..., 0]
    mass = layers.occupancy_by_time.sum(axis=(1, 2))
    assert (mass > 0).all()
    centroid = (layers.occupancy_by_time * x).sum(axis=(1, 2)) / mass
    assert centroid[0] == pytest.approx(80.0, abs=8.0)  # it starts where the car is
    assert (np.diff(centroid) > 0).all()  # and moves ahead every second
    # The nominal trajectory of the most likely path lies inside the bins it passes.
    best = trajs[0]
    for b in range(9):
        i = int(np.argmin(np.abs(best.t_s - (b + 0.5))))
        row, col = spec.cell_of(best.xy_m[i])[0]
        assert layers.occupancy_by_time[b, row, col] >= best.probability - 1e-9


def test_the_reach_levels_reach_the_timed_paths(predictions):
    """Lower levels read farther reaches: the nominal trajectories end no nearer."""
    spec = GridSpec.world_aligned([150.0, 1.8], (200.0, 20.0), 0.5)
    design = actor_layers(spec, predictions["ahead"]).trajectories
    far = ReachLevels(nominal=0.05, late=0.1, early=0.05)
    farther = actor_layers(spec, predictions["ahead"], reach_levels=far).trajectories
    assert len(farther) == len(design)
    ends = [(a.s_m[-1], b.s_m[-1]) for a, b in zip(design, farther, strict=True)]
    assert all(b >= a - 1e-6 for a, b in ends) and any(b > a + 1.0 for a, b in ends)


def test_results_repeat_with_the_seed(road_scene, lon_map):
    again = costmap(road_scene, spec=SPEC)
    np.testing.assert_array_equal(again.occupancy, lon_map.occupancy)
    other = costmap(road_scene, spec=SPEC, seed=1)
    assert not np.array_equal(other.occupancy, lon_map.occupancy)  # the walker's samples


def test_a_mixture_predictor_by_name(road_scene):
    cv = costmap(road_scene, spec=SPEC, predictor="cv", mc_samples=50)
    assert set(cv.served_by.values()) == {"cv"} and cv.predictor == "cv"
    cv2 = costmap(road_scene, spec=SPEC, predictor=ConstantVelocityPredictor(), mc_samples=50)
    np.testing.assert_array_equal(cv.occupancy, cv2.occupancy)
    # Constant velocity: the car ahead at 10 m/s reaches x = 80 + 10 t.
    (traj,) = cv.trajectories["ahead"]
    np.testing.assert_allclose(traj.xy_m[-1], [170.0, 0.0], atol=1e-6)
    assert cv.sample(np.array([[105.0, 0.0]]), "occupancy_by_time", time_s=2.5)[0] > 0.9
    assert cv.sample(np.array([[105.0, 0.0]]), "occupancy_by_time", time_s=0.5)[0] == 0.0


# --- off-road ----------------------------------------------------------------------------------


def test_offroad_is_true_off_the_lanes_and_false_on_them(lon_map):
    on = np.array([[20.0, 0.0], [60.0, 3.6], [100.0, -1.6], [100.0, 5.2], [30.0, 1.8]])
    off = np.array([[60.25, -2.25], [60.25, 5.75], [60.0, 15.0], [20.0, -10.0], [-5.0, 0.0]])
    assert (lon_map.sample(on, "offroad") == 0).all()
    assert (lon_map.sample(off, "offroad") == 1).all()
    # The road (x 0..300, y -1.8..5.4) holds the cell centres y = -1.75 .. 5.25: 15 rows.
    on_road = (~lon_map.offroad).sum(axis=0)
    east = SPEC.cell_centers_world()[0, :, 0] > 0
    assert (on_road[east] == 15).all() and (on_road[~east] == 0).all()


def test_offroad_counts_drivable_areas_by_cell_centres():
    lane = lane_from_centerline("A", straight(0, 20, 0.0))
    area = shapely.Polygon([(0, 5), (10, 5), (10, 7), (2, 7), (2, 15), (0, 15)])  # an L
    lane_map = LaneMap([lane], drivable_areas=[area])
    spec = GridSpec((20, 20), 1.0, (0.0, -2.0))
    got = ~offroad_mask(spec, lane_map)
    centres = shapely.points(spec.cell_centers_world())
    want = shapely.intersects(shapely.union_all([lane.polygon(), area]), centres)
    np.testing.assert_array_equal(got, want)
    assert got[8, 1] and got[8, 5] and not got[10, 5]  # in the L's stem, its foot; its notch


# --- sampling ----------------------------------------------------------------------------------


def _hand_map() -> CostMap:
    spec = GridSpec((2, 3), 1.0, (10.0, 20.0))
    occ = np.array([[0.0, 0.2, 0.4], [0.6, 0.8, 1.0]])
    return CostMap(
        spec=spec,
        occupancy=occ,
        time_edges_s=np.array([0.0, 1.0, 2.0]),
        occupancy_by_time=np.stack([occ, occ / 2]),
        offroad=np.array([[False, False, True], [False, True, True]]),
        trajectories={},
        served_by={},
        sdv_id="sdv",
        t_index=0,
        horizon_s=2.0,
        predictor="hand",
    )


@pytest.mark.parametrize(
    ("point", "want"),
    [
        ((10.5, 20.5), 0.0),  # a cell centre
        ((11.5, 21.5), 0.8),
        ((11.0, 20.5), 0.1),  # half-way between two centres in a row
        ((10.5, 21.0), 0.3),  # between two rows
        ((11.0, 21.0), 0.4),  # the corner of four cells: their mean
        ((11.25, 20.75), 0.75 * 0.75 * 0.2 + 0.25 * 0.25 * 0.6 + 0.75 * 0.25 * 0.8),
        ((12.75, 21.5), 0.75),  # past the last centre the value blends to the fill (0) ...
        ((13.0, 21.5), 0.5),  # ... on the grid's border half-way ...
        ((13.5, 21.5), 0.0),  # ... and reads it half a cell outside
        ((50.0, 50.0), 0.0),
    ],
)
def test_bilinear_sampling_against_hand_values(point, want):
    got = _hand_map().sample(np.array([point]))
    assert got[0] == pytest.approx(want, abs=1e-12)


def test_sampling_offroad_bins_and_times():
    cm = _hand_map()
    pts = np.array([[10.5, 20.5], [12.5, 20.5], [11.0, 20.5], [90.0, 0.0]])
    np.testing.assert_allclose(cm.sample(pts, "offroad"), [0.0, 1.0, 0.0, 1.0])
    both = cm.sample(pts, "occupancy_by_time")
    assert both.shape == (2, 4)
    np.testing.assert_allclose(both[1], both[0] / 2)
    per_point = cm.sample(pts, "occupancy_by_time", time_s=np.array([0.0, 0.99, 1.0, 2.0]))
    np.testing.assert_allclose(per_point, [both[0, 0], both[0, 1], both[1, 2], both[1, 3]])
    np.testing.assert_array_equal(cm.time_bin([0.0, 1.0, 1.5, 2.0]), [0, 1, 1, 1])
    with pytest.raises(ValueError, match="within"):
        cm.time_bin(2.5)
    with pytest.raises(ConfigError, match="unknown cost map layer"):
        cm.sample(pts, "speed")
    with pytest.raises(ConfigError, match="time_s"):
        cm.sample(pts, "occupancy", time_s=1.0)
    with pytest.raises(ValueError, match="points_m"):
        cm.sample(np.zeros(3))


def test_cost_map_checks_its_fields():
    cm = _hand_map()
    with pytest.raises(ValueError, match="occupancy must hold"):
        dataclasses.replace(cm, occupancy=cm.occupancy + 0.5)
    with pytest.raises(ValueError, match="occupancy_by_time must have shape"):
        dataclasses.replace(cm, occupancy_by_time=cm.occupancy[None])


# --- mixtures as trajectories --------------------------------------------------------------------


def test_mode_trajectories_bracket_the_mean_by_one_sigma():
    t = np.arange(1, 91) * 0.1
    mean = np.stack([np.stack([10.0 * t, 0 * t], 1), np.stack([8.0 * t, 0.5 * t], 1)])
    sigma = 0.5 * t
    cov = np.zeros((2, 90, 2, 2))
    cov[:, :, 0, 0] = sigma**2
    cov[:, :, 1, 1] = 0.01
    mix = TrajectoryMixture(
        "car", 0, t, mean, cov, np.array([0.3, 0.7]), np.zeros(2), 0.0, 4.5, 1.9
    )
    trajs = mode_trajectories(mix, 9.0)
    assert [tr.probability for tr in trajs] == [0.7, 0.3]
    first = trajs[1]  # the mode at 10 m/s along +x
    np.testing.assert_allclose(first.t_s, np.arange(91) * 0.1, atol=1e-12)
    np.testing.assert_allclose(first.xy_m[1:], mean[0], atol=1e-9)
    np.testing.assert_allclose(first.v_mps[1:-1], 10.0, atol=1e-9)
    assert first.early is not None and first.late is not None
    np.testing.assert_allclose(first.early.s_m[1:], 10.0 * t + sigma, atol=1e-9)
    np.testing.assert_allclose(first.late.s_m[1:], 10.0 * t - sigma, atol=1e-9)
    np.testing.assert_allclose(first.early.xy_m[-1], [94.5, 0.0], atol=1e-9)  # extended


def test_an_early_profile_keeps_to_the_kinds_top_speed():
    # A pedestrian walking at 1.6 m/s whose UKF sigma grows by 3 m a second: one sigma
    # ahead, the early profile ran at 4.6 m/s (at 8 m/s on AV2 log adcf7d18, where it
    # reached the waiting ego's path). At the pedestrian's top speed it walks at 3 m/s.
    t = np.arange(1, 81) * 0.1
    mean = np.stack([1.6 * t, 0 * t], 1)[None]
    cov = np.zeros((1, 80, 2, 2))
    cov[0, :, 0, 0] = (3.0 * t) ** 2
    cov[0, :, 1, 1] = 0.01
    mix = TrajectoryMixture("ped", 0, t, mean, cov, np.ones(1), np.zeros(2), 0.0, 0.6, 0.6)
    top = TIMING_DEFAULT.limits_for(ActorKind.PEDESTRIAN).max_speed_mps
    (free,) = mode_trajectories(mix, 8.0)
    (capped,) = mode_trajectories(mix, 8.0, max_speed_mps=top)
    assert free.early is not None and capped.early is not None
    np.testing.assert_allclose(free.early.s_m[-1], 8.0 * (1.6 + 3.0), atol=1e-9)
    np.testing.assert_allclose(capped.early.s_m[1:], top * t, atol=1e-9)
    np.testing.assert_allclose(capped.s_m, free.s_m)  # the mean and the late profile stay
    np.testing.assert_allclose(capped.late.s_m, free.late.s_m)
    # a mean faster than the cap is not slowed: the early profile keeps its speed at least
    (fast,) = mode_trajectories(mix, 8.0, max_speed_mps=1.0)
    assert fast.early is not None
    np.testing.assert_allclose(fast.early.s_m, fast.s_m, atol=1e-9)


# --- errors ------------------------------------------------------------------------------------


def test_errors_name_the_problem(road_scene):
    with pytest.raises(SceneError, match="has no SDV"):
        costmap(dataclasses.replace(road_scene, sdv_id=None), spec=SPEC)
    with pytest.raises(SceneError, match="t_index 50 outside"):
        costmap(road_scene, t_index=50, spec=SPEC)
    tracks = dict(road_scene.tracks)
    sdv = tracks["sdv"]
    valid = sdv.valid.copy()
    valid[-1] = False
    tracks["sdv"] = dataclasses.replace(sdv, valid=valid)
    gone = dataclasses.replace(road_scene, tracks=tracks)
    with pytest.raises(SceneError, match="not observed at t_index 49"):
        costmap(gone, t_index=-1, spec=SPEC, predictor="cv")
    # t_index None: the SDV's last observed step.
    assert costmap(gone, spec=SPEC, predictor="cv", mc_samples=10).t_index == T_NOW - 1
    with pytest.raises(ConfigError, match="time_bin_s"):
        costmap(road_scene, spec=SPEC, time_bin_s=0.0)
    with pytest.raises(ConfigError, match="unknown predictor"):
        costmap(road_scene, spec=SPEC, predictor="oracle")


def test_plot_draws_a_layer(lon_map):
    ax = lon_map.plot()
    assert len(ax.images) == 2  # off-road shade and the layer
    ax = lon_map.plot(layer="occupancy_by_time", time_bin=3)
    assert "3-4 s" in ax.get_title()
    with pytest.raises(ConfigError, match="time_bin"):
        lon_map.plot(layer="occupancy_by_time")
    import matplotlib.pyplot as plt

    plt.close("all")


# --- a real scene ------------------------------------------------------------------------------


def test_a_real_av2_scene(real_scene):
    (scene,), _ = real_scene("av2/motion_forecasting")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cm = costmap(scene, t_index=49)
    assert cm.spec.shape == (400, 400) and cm.sdv_id == "AV"
    assert np.isfinite(cm.occupancy).all() and np.isfinite(cm.occupancy_by_time).all()
    observed = {a for a, tr in scene.tracks.items() if tr.valid[49] and a != "AV"}
    assert set(cm.served_by) == observed
    assert {"lon", "ukf"} <= set(cm.served_by.values())
    assert 0 < cm.offroad.mean() < 1 and cm.occupancy.max() > 0.9
    # The SDV stands on the road.
    assert cm.sample(scene.track("AV").xy_m[49][None], "offroad")[0] == 0.0


def test_the_package_exports_the_function():
    import lonplan

    assert lonplan.costmap is costmap and lonplan.CostMap is CostMap


# --- the grid helper behind the mixture layers ---------------------------------------------------


@pytest.mark.parametrize(
    "edges", [[0, 3, 7, 12], [0, 0, 5, 12], [2, 6, 6, 9], [0, 12]], ids=lambda e: str(e)
)
def test_share_by_span_matches_sweeps_of_the_slices(edges):
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 6.0, 13)
    n = 40
    centers = np.stack(
        [8.0 * t + rng.normal(0, 0.5, (n, 1)) * t, 0.2 * t**2 + rng.normal(0, 0.4, (n, 1)) * t],
        axis=-1,
    )
    d = np.gradient(centers, axis=1)
    headings = np.arctan2(d[..., 1], d[..., 0])
    spec = GridSpec.world_aligned([24.0, 3.0], (64.0, 24.0), 0.5)
    total, by_span = swept_footprint_share_by_span(spec, centers, headings, 4.5, 1.9, edges)
    np.testing.assert_array_equal(total, swept_footprint_share(spec, centers, headings, 4.5, 1.9))
    assert by_span.shape == (len(edges) - 1, *spec.shape)
    for s, (lo, hi) in enumerate(itertools.pairwise(edges)):
        want = swept_footprint_share(
            spec, centers[:, lo : hi + 1], headings[:, lo : hi + 1], 4.5, 1.9
        )
        np.testing.assert_array_equal(by_span[s], want)
    with pytest.raises(ValueError, match="span_edges"):
        swept_footprint_share_by_span(spec, centers, headings, 4.5, 1.9, [3, 1])


def test_a_single_step_scene_holds_velocities(road_scene):
    tracks = {
        a: dataclasses.replace(
            tr,
            xy_m=tr.xy_m[-1:],
            heading_rad=tr.heading_rad[-1:],
            velocity_mps=tr.velocity_mps[-1:],
            valid=tr.valid[-1:],
        )
        for a, tr in road_scene.tracks.items()
    }
    scene = dataclasses.replace(road_scene, tracks=tracks, timestamps_s=np.zeros(1))
    cm = costmap(scene, spec=SPEC, mc_samples=5)
    # LON serves the cars; the walker's velocity is held (no baseline has a step here).
    assert cm.t_index == 0
    assert cm.served_by == {"ahead": "lon", "left": "lon", "walker": "cv"}
    (traj,) = cm.trajectories["walker"]
    np.testing.assert_allclose(traj.xy_m[-1], [70.0, 12.0 - 1.2 * 9.0], atol=1e-6)


def test_static_objects_stay_and_deterministic_mixtures_are_exact(road_scene):
    cone = _straight_track("cone", 90.0, 3.6, 0.0, ActorKind.STATIC, size=(1.0, 1.0))
    scene = dataclasses.replace(road_scene, tracks={**road_scene.tracks, "cone": cone})
    cm = costmap(scene, spec=SPEC, mc_samples=20)
    assert cm.served_by["cone"] == "static"
    here = np.array([[90.0, 3.6]])
    assert cm.sample(here)[0] == 1.0
    assert (cm.sample(here, "occupancy_by_time") == 1.0).all()
    # Not spread around: 3 m on, nothing in the first second (the car on L is 28 m behind).
    assert cm.sample(np.array([[93.0, 3.6]]), "occupancy_by_time", time_s=0.5)[0] == 0.0
    # Zero covariance: one sweep per mode, so the layers hold exactly 0 or 1.
    exact = costmap(scene, spec=SPEC, predictor=ConstantVelocityPredictor(0.0))
    assert set(np.unique(exact.occupancy)) == {0.0, 1.0}
    assert set(np.unique(exact.occupancy_by_time)) == {0.0, 1.0}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_scenes_keep_the_invariants(seed):
    rng = np.random.default_rng(seed)
    kinds = [ActorKind.VEHICLE, ActorKind.PEDESTRIAN, ActorKind.CYCLIST, ActorKind.STATIC]
    tracks = [_straight_track("sdv", 50.0, 0.0, 10.0)]
    for i in range(int(rng.integers(2, 6))):
        kind = kinds[int(rng.integers(len(kinds)))]
        speed = 0.0 if kind is ActorKind.STATIC else float(rng.uniform(0, 12))
        x, y = float(rng.uniform(20, 100)), float(rng.uniform(-4, 8))
        tracks.append(_straight_track(f"a{i}", x, y, speed, kind, vy=float(rng.normal(0, 1))))
    scene = dataclasses.replace(scene_with(two_lane_road(), tracks), sdv_id="sdv")
    cm = costmap(scene, spec=SPEC, predictor="ukf", mc_samples=20, seed=seed)
    occ, by_time = cm.occupancy, cm.occupancy_by_time
    assert occ.min() >= 0 and occ.max() <= 1 and by_time.min() >= 0 and by_time.max() <= 1
    # Mixtures only: a bin's sweep is part of the whole sweep.
    assert (by_time <= occ + 1e-12).all()
    # Every actor now stands where it is recorded, with certainty, in the first bin too.
    for actor_id in cm.served_by:
        here = scene.track(actor_id).xy_m[T_NOW][None]
        assert cm.sample(here)[0] == pytest.approx(1.0)
        assert cm.sample(here, "occupancy_by_time", time_s=0.0)[0] == pytest.approx(1.0)
