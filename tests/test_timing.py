"""Timing along a path with ruckig (lonplan.timing)."""

from __future__ import annotations

import math
from contextlib import nullcontext as does_not_raise

import numpy as np
import pytest

from lonplan.config import TIMING_DEFAULT, KinematicLimits, TimingConfig
from lonplan.errors import ConfigError, SceneError
from lonplan.predictors.path_occupancy import ActorState
from lonplan.scene import ActorKind
from lonplan.timing import TimedTrajectory, _Solver, sample_profile, time_along
from tests.synthetic import arc

TOL = 1e-6


def _line(length_m: float = 300.0, n: int = 301) -> tuple[np.ndarray, np.ndarray]:
    s = np.linspace(0.0, length_m, n)
    return np.stack([s, np.zeros_like(s)], axis=1), s


def _state(v: float = 10.0, a: float = 0.0, kind=ActorKind.VEHICLE, xy=(0.0, 0.0), heading=0.0):
    length, width = kind.default_size_m
    return ActorState(kind, np.array(xy, float), heading, v, a, length, width)


def _check_limits(tr: TimedTrajectory, limits: KinematicLimits) -> None:
    assert (tr.v_mps >= -TOL).all()
    assert (tr.v_mps <= tr.speed_cap_mps + 1e-6).all()
    assert (tr.a_mps2 <= limits.max_accel_mps2 + 1e-6).all()
    assert (tr.a_mps2 >= -limits.max_decel_mps2 - 1e-6).all()
    assert (np.abs(tr.jerk_mps3) <= limits.max_jerk_mps3 + 1e-6).all()
    assert (np.diff(tr.s_m) >= -TOL).all()  # never reverses


def test_random_cases_stay_within_limits_and_reach_the_reach() -> None:
    rng = np.random.default_rng(7)
    kinds = [ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST, ActorKind.CYCLIST]
    curve = np.vstack([arc((0, 40), 40, -np.pi / 2, 0.0, n=60)[:-1], _line(200)[0] + [40, 40]])
    curve_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
    clamped = reached = 0
    for case in range(80):
        kind = kinds[case % len(kinds)]
        limits = TIMING_DEFAULT.limits_for(kind)
        center, stations = _line() if case % 2 else (curve, curve_s)
        v0 = rng.uniform(0.0, min(20.0, limits.max_speed_mps))
        a0 = rng.uniform(-limits.max_decel_mps2, limits.max_accel_mps2)
        reach = v0 * 9.0 * rng.uniform(0.2, 1.4) + rng.uniform(0.0, 20.0)
        early, late = reach + rng.uniform(0, 40), max(0.0, reach - rng.uniform(0, 40))
        limit = np.where(stations < 60, rng.uniform(8, 20), np.nan)
        tr = time_along(
            center, stations, _state(v0, a0, kind), reach, 9.0,
            early_s_m=early, late_s_m=late, speed_limit_mps=limit,
        )  # fmt: skip
        assert tr.early is not None and tr.late is not None
        for profile in (tr, tr.early, tr.late):
            _check_limits(profile, limits)
            assert profile.t_s[0] == 0.0 and profile.t_s[-1] == pytest.approx(9.0)
            assert len(profile.t_s) == 91
            assert profile.v_mps[0] == pytest.approx(v0, rel=1e-3)  # along the tangent
            if not profile.reach_clamped:
                assert profile.s_m[-1] == pytest.approx(profile.target_s_m, abs=0.05)
        assert (tr.early.s_m >= tr.s_m - 1e-6).all(), case
        assert (tr.s_m >= tr.late.s_m - 1e-6).all(), case
        clamped += tr.reach_clamped
        reached += not tr.reach_clamped
    assert reached > 40 and clamped > 0  # both kinds of case were drawn


def test_constant_speed_when_the_reach_matches_it() -> None:
    center, s = _line()
    tr = time_along(center, s, _state(10.0), 90.0, 9.0)
    assert not tr.reach_clamped
    np.testing.assert_allclose(tr.v_mps, 10.0, atol=1e-6)
    np.testing.assert_allclose(tr.s_m, 10.0 * tr.t_s, atol=1e-5)
    np.testing.assert_allclose(tr.xy_m[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.heading_rad, 0.0, atol=1e-12)


def test_gentle_changes_use_the_comfortable_limits() -> None:
    center, s = _line()
    limits = TIMING_DEFAULT.limits_for(ActorKind.VEHICLE)
    for reach in (40.0, 70.0, 110.0):
        tr = time_along(center, s, _state(10.0), reach, 9.0)
        assert not tr.reach_clamped
        assert tr.s_m[-1] == pytest.approx(reach, abs=0.05)
        assert tr.a_mps2.max() <= limits.comfort_accel_mps2 + 1e-6
        assert tr.a_mps2.min() >= -limits.comfort_decel_mps2 - 1e-6


def test_a_reach_nearer_than_the_stopping_distance_is_clamped_to_a_stop() -> None:
    center, s = _line()
    tr = time_along(center, s, _state(15.0), 5.0, 9.0)
    assert tr.reach_clamped
    assert tr.s_m[-1] > 5.0
    assert tr.v_mps[-1] == pytest.approx(0.0, abs=1e-9)
    _check_limits(tr, TIMING_DEFAULT.limits_for(ActorKind.VEHICLE))
    assert tr.a_mps2.min() == pytest.approx(-6.0)  # the firmest allowed brake


def test_a_reach_too_far_is_clamped_to_the_fastest_run() -> None:
    center, s = _line(400.0, 401)
    tr = time_along(center, s, _state(5.0), 350.0, 9.0)
    assert tr.reach_clamped
    assert tr.s_m[-1] < 350.0
    assert tr.a_mps2.max() == pytest.approx(3.0)  # full throttle towards the cap
    tr = time_along(center, s, _state(30.0), 350.0, 9.0)
    assert tr.reach_clamped
    np.testing.assert_allclose(tr.v_mps[-30:], tr.speed_cap_mps, atol=1e-6)


def test_a_target_behind_the_actor_means_standing() -> None:
    center, s = _line()
    tr = time_along(center, s, _state(0.0, xy=(20.0, 0.0)), 5.0, 9.0)
    assert not tr.reach_clamped
    np.testing.assert_allclose(tr.s_m, 0.0, atol=1e-12)
    np.testing.assert_allclose(tr.xy_m[:, 0], 20.0, atol=1e-12)
    assert tr.target_s_m == 0.0


def test_speed_cap_from_lane_limits_and_curvature() -> None:
    center, s = _line()
    limit = np.full(len(s), 10.0)
    tr = time_along(center, s, _state(5.0), 200.0, 9.0, speed_limit_mps=limit)
    assert tr.speed_cap_mps == pytest.approx(10.0 * TIMING_DEFAULT.speed_limit_factor)
    assert tr.reach_clamped and tr.v_mps.max() <= 12.0 + 1e-6
    ring = arc((0, 0), 20.0, 0.0, 2 * np.pi * 0.9, n=400)
    ring_s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ring, axis=0), axis=1))])
    tr = time_along(ring, ring_s, _state(2.0, xy=(20.0, 0.0), heading=np.pi / 2), 80.0, 9.0)
    expected = math.sqrt(3.0 * 20.0)  # a_lat 3 m/s^2 on a 20 m radius
    assert tr.speed_cap_mps == pytest.approx(expected, rel=0.02)
    # Never below the current speed: no brake at t = 0 for a car a little too fast.
    tr = time_along(center, s, _state(13.0), 117.0, 9.0, speed_limit_mps=limit)
    assert tr.speed_cap_mps == pytest.approx(13.0)
    assert tr.a_mps2[0] == pytest.approx(0.0)


def test_lateral_offset_settles_onto_the_centerline() -> None:
    center, s = _line()
    tr = time_along(center, s, _state(10.0, xy=(0.0, 1.8)), 90.0, 9.0)
    assert tr.xy_m[0] == pytest.approx([0.0, 1.8])
    assert tr.xy_m[-1, 1] == pytest.approx(0.0, abs=1e-12)
    assert (np.diff(tr.xy_m[:, 1]) <= 1e-12).all()
    assert tr.heading_rad.min() < 0.0  # turning right, towards the lane
    assert np.abs(tr.heading_rad).max() < 0.2


def test_reach_time_later_than_the_horizon() -> None:
    center, s = _line()
    full = time_along(center, s, _state(10.0), 60.0, 9.0)
    part = time_along(center, s, _state(10.0), 60.0, 3.0, reach_time_s=9.0)
    np.testing.assert_allclose(part.s_m, full.s_m[:31], atol=1e-9)
    longer = time_along(center, s, _state(10.0), 60.0, 12.0, reach_time_s=9.0)
    assert longer.s_m[90] == pytest.approx(60.0, abs=0.05)
    assert (np.diff(longer.s_m[90:]) >= 0).all()


def test_vectorized_sampling_matches_ruckig_at_time() -> None:
    rng = np.random.default_rng(3)
    solver = _Solver()
    t = np.arange(0.0, 12.0, 0.05)
    worst = 0.0
    for _ in range(150):
        v0, a0, vt = rng.uniform(0, 20), rng.uniform(-6, 3), rng.uniform(0, 25)
        bounds = (rng.uniform(0.5, 3), rng.uniform(0.5, 6), rng.uniform(0.5, 6))
        traj = solver.ramp((rng.uniform(-5, 5), v0, a0), vt, 25.0, bounds)
        ours = np.array(sample_profile(traj, t))
        theirs = np.array([[traj.at_time(float(x))[i][0] for x in t] for i in range(3)])
        worst = max(worst, float(np.abs(ours - theirs).max()))
    assert worst < 1e-9


@pytest.mark.parametrize(
    ("kwargs", "expectation"),
    [
        ({}, does_not_raise()),
        ({"reach_s_m": math.nan}, pytest.raises(ConfigError, match="reach_s_m")),
        ({"early_s_m": math.inf}, pytest.raises(ConfigError, match="early_s_m")),
        ({"horizon_s": 0.0}, pytest.raises(ConfigError, match="horizon_s")),
        ({"horizon_s": 9.05}, pytest.raises(ConfigError, match="multiple")),
        ({"dt_s": -0.1}, pytest.raises(ConfigError, match="dt_s")),
        ({"reach_time_s": math.nan}, pytest.raises(ConfigError, match="reach_time_s")),
        ({"probability": 1.5}, pytest.raises(ConfigError, match="probability")),
        ({"speed_limit_mps": np.ones(3)}, pytest.raises(ConfigError, match="speed_limit")),
        ({"state": "car"}, pytest.raises(SceneError, match="ActorState")),
        ({"centerline_m": np.full((301, 2), np.nan)}, pytest.raises(SceneError, match="finite")),
        ({"centerline_m": np.zeros((301, 2)), "stations_s_m": np.zeros(301)},
         pytest.raises(SceneError, match="positive length")),
        ({"stations_s_m": np.zeros(5)}, pytest.raises(SceneError, match="must be")),
    ],
    ids=[
        "good", "nan-reach", "inf-early", "zero-horizon", "not-a-multiple", "negative-dt",
        "nan-reach-time", "probability", "limit-shape", "not-a-state", "nan-centerline",
        "zero-length", "station-shape",
    ],
)  # fmt: skip
def test_bad_inputs(kwargs, expectation) -> None:
    center, s = _line()
    args = {"centerline_m": center, "stations_s_m": s, "state": _state(), "reach_s_m": 50.0}
    args.update(kwargs)
    with expectation:
        time_along(**args)


@pytest.mark.parametrize("field", ["speed_mps", "accel_mps2", "heading_rad"])
def test_a_nan_state_is_a_scene_error(field) -> None:
    values = {"speed_mps": 1.0, "accel_mps2": 0.0, "heading_rad": 0.0, field: math.nan}
    with pytest.raises(SceneError, match=field):
        ActorState(ActorKind.VEHICLE, np.zeros(2), length_m=4.5, width_m=1.9, **values)


def test_timing_config() -> None:
    assert TIMING_DEFAULT.limits_for(ActorKind.BUS).max_accel_mps2 == 1.5
    assert TIMING_DEFAULT.limits_for("static") == TIMING_DEFAULT.limits_for("vehicle")
    with pytest.raises(ConfigError, match="vehicle"):
        TimingConfig(limits=(("bus", TIMING_DEFAULT.limits_for("bus")),))
    with pytest.raises(ConfigError, match="comfort_accel"):
        KinematicLimits(1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match="speed_limit_factor"):
        TimingConfig(speed_limit_factor=0.0)


def test_timed_trajectory_checks_its_shapes() -> None:
    t = np.arange(3) * 0.1
    good = {
        "actor_id": "a", "probability": 0.5, "t_s": t, "s_m": t, "xy_m": np.zeros((3, 2)),
        "heading_rad": t, "v_mps": t, "a_mps2": t, "length_m": 4.5, "width_m": 1.9,
    }  # fmt: skip
    assert TimedTrajectory(**good).horizon_s == pytest.approx(0.2)
    with pytest.raises(ValueError, match="xy_m"):
        TimedTrajectory(**{**good, "xy_m": np.zeros((2, 2))})
    with pytest.raises(ValueError, match="probability"):
        TimedTrajectory(**{**good, "probability": -0.1})
    with pytest.raises(ValueError, match="NaN"):
        TimedTrajectory(**{**good, "v_mps": np.array([0.0, np.nan, 0.0])})


def test_the_benchmark_reference_computes_the_same_profiles() -> None:
    from benchmarks.timing_bench import assert_same, ref_timed
    from lonplan.paths import candidate_paths
    from lonplan.predictors.path_occupancy import PathOccupancy, actor_state
    from lonplan.search import most_likely_paths
    from tests.synthetic import fork_map, scene_with, track_along

    xy = np.stack([np.linspace(0, 10, 11), np.full(11, 0.7)], axis=1)
    scene = scene_with(fork_map(), [track_along("car", xy)])
    paths = candidate_paths(scene, "car", 10)
    p = np.stack([np.linspace(1.0, 0.0, 40) ** (1 + i) for i in range(len(paths))])
    occ = PathOccupancy(
        "car", 10, 9.0, tuple(paths), p, p[:, None], (9.0,),
        np.stack([q.cell_keys for q in paths]), np.stack([q.cell_valid for q in paths]),
        state=actor_state(scene, "car", 10),
    )  # fmt: skip
    best = most_likely_paths(occ)
    assert_same([b.timed() for b in best], [ref_timed(b) for b in best], "fork")
