"""UKF (CTRA) and constant-velocity baselines against closed forms and a synthetic process."""

from __future__ import annotations

import dataclasses
from contextlib import nullcontext as does_not_raise

import numpy as np
import pytest

from lonplan.baselines import (
    predict_constant_velocity,
    predict_ukf,
    scored_actor_frames,
    tune_ukf,
    ukf_nll,
)
from lonplan.baselines.ukf import _ctra_step, _process_noise
from lonplan.config import UKFConfig
from lonplan.errors import ConfigError, SceneError
from lonplan.scene import ActorKind, Scene, Track
from tests.synthetic import scene_with, track_along, two_lane_road

DT = 0.1
# Near-exact measurements and almost no process noise: the filter must reproduce the motion.
EXACT = UKFConfig(
    position_std_m=0.01,
    heading_std_rad=0.001,
    speed_std_mps=0.01,
    jerk_psd_m2_s5=1e-4,
    yaw_accel_psd_rad2_s3=1e-6,
)


def _straight(v=12.0, heading=0.6, n=131, start=(5.0, -3.0)):
    t = np.arange(n) * DT
    d = np.array([np.cos(heading), np.sin(heading)])
    return np.asarray(start) + v * t[:, None] * d, v * d


def _circle(v=12.0, radius=40.0, n=131):
    ang = -np.pi / 2 + v / radius * np.arange(n) * DT
    return np.stack([radius * np.cos(ang), radius * np.sin(ang)], 1), ang


def _psd_and_growing(cov):
    assert np.allclose(cov, np.swapaxes(cov, -1, -2), atol=1e-12)
    assert np.linalg.eigvalsh(cov).min() >= -1e-12
    trace = np.trace(cov, axis1=-2, axis2=-1)
    assert (np.diff(trace) > 0).all()


# --- closed-form cases --------------------------------------------------------------------------


@pytest.mark.parametrize("config", [EXACT, UKFConfig()], ids=["exact", "default"])
def test_straight_constant_speed_matches_extrapolation(config):
    xy, vel = _straight()
    scene = scene_with(two_lane_road(), [track_along("a", xy)])
    pred = predict_ukf(scene, 30, config=config)["a"]
    assert pred.num_modes == 1 and pred.mode_prob.tolist() == [1.0]
    assert pred.times_s.shape == (90,) and np.isclose(pred.times_s[-1], 9.0)
    truth = xy[30] + pred.times_s[:, None] * vel
    err = np.linalg.norm(pred.mean_m[0] - truth, axis=1)
    if config is EXACT:
        assert err.max() < 0.02  # within 2 cm over 9 s
    else:
        # The default heading/yaw-rate spread shortens the unscented mean a little (the mean of
        # points spread over an arc lies inside it): 1.5 cm at 1 s, 1.4 m at 9 s (sigma 37 m).
        assert err[9] < 0.03
        assert err.max() < 0.015 * np.linalg.norm(vel) * 9.0
        assert (err < 0.1 * np.sqrt(np.trace(pred.cov_m2[0], axis1=1, axis2=2))).all()
    _psd_and_growing(pred.cov_m2[0])
    np.testing.assert_allclose(pred.start_xy_m, xy[30])


def test_constant_turn_follows_the_circle():
    radius, v = 40.0, 12.0
    xy, ang = _circle(v, radius)
    scene = scene_with(two_lane_road(), [track_along("c", xy)])
    pred = predict_ukf(scene, 30, config=EXACT)["c"]
    mean = pred.mean_m[0]
    r = np.linalg.norm(mean, axis=1)
    assert np.abs(r - radius).max() < 0.2  # on the circle (a straight line leaves it by 50 m)
    a = ang[30] + v / radius * pred.times_s
    truth = radius * np.stack([np.cos(a), np.sin(a)], 1)
    err = np.linalg.norm(mean - truth, axis=1)
    assert err[29] < 0.05 and err.max() < 0.3
    _psd_and_growing(pred.cov_m2[0])


def test_ctra_step_small_yaw_rate_limit_is_continuous():
    eps = UKFConfig().yaw_rate_eps_radps
    base = np.array([1.0, 2.0, 0.3, 10.0, 0.0, 1.5])
    states = np.repeat(base[None], 6, 0)
    states[:, 4] = [0.0, 0.999 * eps, 1.001 * eps, -1.001 * eps, 0.05, -0.999 * eps]
    out = _ctra_step(states, np.full(6, 0.5), eps, False)
    s = 10.0 * 0.5 + 0.5 * 1.5 * 0.25
    np.testing.assert_allclose(out[0, :2], [1 + s * np.cos(0.3), 2 + s * np.sin(0.3)])
    np.testing.assert_allclose(out[1, :2], out[2, :2], atol=1e-8)  # the branches meet
    np.testing.assert_allclose(out[3, :2], out[5, :2], atol=1e-8)
    # A finite yaw rate against fine straight-line integration of the same motion.
    x = base.copy()
    x[4] = 0.05
    for _ in range(5000):
        x = _ctra_step(x[None], np.array([1e-4]), 1.0, False)[0]  # always the straight limit
    np.testing.assert_allclose(out[4], x, atol=1e-4)


def test_stop_at_zero_speed_stops_instead_of_reversing():
    state = np.array([[0.0, 0.0, 0.0, 2.0, 0.0, -4.0]])
    out = _ctra_step(state, np.array([1.0]), 1e-4, True)
    assert out[0, 3] == 0.0 and np.isclose(out[0, 0], 0.5)  # stops after v^2 / 2a = 0.5 m
    assert _ctra_step(state, np.array([1.0]), 1e-4, False)[0, 3] == -2.0


def test_process_noise_is_symmetric_psd():
    q = _process_noise(np.array([0.0, 1.0, -2.0]), np.array(0.1), np.full(3, 2.0), np.full(3, 0.1))
    assert np.allclose(q, np.swapaxes(q, 1, 2))
    assert np.linalg.eigvalsh(q).min() > -1e-15


# --- vectorization ------------------------------------------------------------------------------


def test_all_actors_at_once_equal_one_at_a_time():
    rng = np.random.default_rng(0)
    tracks = []
    for i in range(6):
        xy, _ = _straight(v=rng.uniform(3, 15), heading=rng.uniform(-3, 3))
        xy = xy + rng.normal(0, 0.2, xy.shape)
        valid = np.ones(len(xy), bool)
        valid[: rng.integers(0, 25)] = False  # actors appear at different steps
        valid[rng.integers(0, 30, 3)] = False  # and have gaps
        valid[30] = True
        tracks.append(track_along(f"a{i}", xy, valid=valid))
    xy, _ = _circle()
    tracks.append(track_along("circle", xy))
    scene = scene_with(two_lane_road(), tracks)
    together = predict_ukf(scene, 30)
    assert set(together) == {t.track_id for t in tracks}
    for tid, pred in together.items():
        alone = predict_ukf(scene, 30, actor_ids=[tid])[tid]
        np.testing.assert_allclose(pred.mean_m, alone.mean_m, rtol=0, atol=1e-9)
        np.testing.assert_allclose(pred.cov_m2, alone.cov_m2, rtol=0, atol=1e-9)


# --- tuning on a synthetic CTRA process ----------------------------------------------------------


def _ctra_scene(seed, jerk_psd, yaw_psd, name, num_actors=12, num_steps=71, sub=10):
    """Actors driven by white jerk and yaw acceleration (Euler at DT / sub), noisy observations."""
    rng = np.random.default_rng(seed)
    n = num_actors
    x, y = rng.uniform(-100, 100, n), rng.uniform(-100, 100, n)
    psi, v = rng.uniform(-np.pi, np.pi, n), rng.uniform(6, 14, n)
    w, acc = rng.normal(0, 0.03, n), rng.normal(0, 0.3, n)
    h = DT / sub
    states = np.empty((num_steps, 4, n))
    for k in range(num_steps):
        states[k] = x, y, psi, v
        for _ in range(sub):
            x, y = x + v * np.cos(psi) * h, y + v * np.sin(psi) * h
            psi, v = psi + w * h, v + acc * h
            acc = acc + np.sqrt(jerk_psd * h) * rng.normal(size=n)
            w = w + np.sqrt(yaw_psd * h) * rng.normal(size=n)
    tracks = {}
    for i in range(n):
        xs, ys, ps, vs = states[:, :, i].T
        direction = np.stack([np.cos(ps), np.sin(ps)], 1)
        tracks[f"{name}{i}"] = Track(
            track_id=f"{name}{i}",
            kind=ActorKind.VEHICLE,
            xy_m=np.stack([xs, ys], 1) + rng.normal(0, 0.3, (num_steps, 2)),
            heading_rad=ps + rng.normal(0, 0.1, num_steps),
            velocity_mps=(vs + rng.normal(0, 0.3, num_steps))[:, None] * direction,
            valid=np.ones(num_steps, bool),
            length_m=4.5,
            width_m=1.9,
        )
    return Scene(
        scene_id=f"{name}{seed}",
        map=two_lane_road(),
        timestamps_s=np.arange(num_steps) * DT,
        tracks=tracks,
    )


def test_tuning_recovers_the_process_and_improves_held_out_nll():
    true_jerk, true_yaw = 1.0, 1e-3
    train = [_ctra_scene(s, true_jerk, true_yaw, "train") for s in range(3)]
    held_out = [_ctra_scene(100 + s, true_jerk, true_yaw, "test") for s in range(2)]
    jerk_grid, yaw_grid = (0.01, 0.1, 1.0, 10.0), (1e-4, 1e-3, 1e-2, 1e-1)
    times = (1.0, 2.0, 3.0)
    result = tune_ukf(train, jerk_grid, yaw_grid, eval_times_s=times)
    assert result.config.jerk_psd_m2_s5 in jerk_grid
    assert result.config.yaw_accel_psd_rad2_s3 in yaw_grid
    assert result.nll.shape == (4, 4) and result.num_actor_frames > 100
    assert result.best_nll == pytest.approx(
        ukf_nll(train, result.config, eval_times_s=times), rel=1e-9
    )
    # Gaussian over 1..3 s, so the NLL's minimum sits at the generating densities.
    assert (result.config.jerk_psd_m2_s5, result.config.yaw_accel_psd_rad2_s3) == (1.0, 1e-3)
    tuned = ukf_nll(held_out, result.config, eval_times_s=times)
    default = ukf_nll(held_out, UKFConfig(), eval_times_s=times)
    far = ukf_nll(
        held_out,
        dataclasses.replace(UKFConfig(), jerk_psd_m2_s5=0.01, yaw_accel_psd_rad2_s3=1e-1),
        eval_times_s=times,
    )
    assert tuned < default - 0.5 and tuned < far - 0.5


def test_tuning_rejects_bad_grids_and_empty_sets():
    scene = _ctra_scene(0, 1.0, 1e-3, "x", num_actors=2, num_steps=40)
    with pytest.raises(ConfigError, match="non-empty"):
        tune_ukf([scene], jerk_psd_grid_m2_s5=())
    with pytest.raises(SceneError, match="no actor-frame"):
        tune_ukf([scene])  # 4 s of data: no frame has 9 s of future
    assert scored_actor_frames(scene) == []


# --- skipped and rejected actors -----------------------------------------------------------------


def _scene_for_histories():
    xy, _ = _straight(n=60)
    valid_short = np.zeros(60, bool)
    valid_short[30:] = True  # first seen at t = 30
    valid_late = np.zeros(60, bool)
    valid_late[35:] = True  # not observed at t = 30
    tracks = [
        track_along("full", xy),
        track_along("short", xy + np.array([0.0, 5.0]), valid=valid_short),
        track_along("late", xy + np.array([0.0, 10.0]), valid=valid_late),
    ]
    return scene_with(two_lane_road(), tracks)


@pytest.mark.parametrize(
    ("actor_ids", "expectation", "predicted"),
    [
        (None, does_not_raise(), {"full"}),
        (["full"], does_not_raise(), {"full"}),
        (["short"], pytest.raises(SceneError, match="'short' has 1 valid steps"), None),
        (["late"], pytest.raises(SceneError, match="'late' is not observed"), None),
        (["nobody"], pytest.raises(SceneError, match="no track 'nobody'"), None),
    ],
    ids=["all-skips-short-and-absent", "named-ok", "named-short", "named-absent", "unknown"],
)
def test_short_and_missing_histories(actor_ids, expectation, predicted):
    scene = _scene_for_histories()
    with expectation:
        out = predict_ukf(scene, 30, actor_ids=actor_ids)
        assert set(out) == predicted


def test_single_step_history_is_served_when_allowed():
    scene = _scene_for_histories()
    out = predict_ukf(scene, 30, config=UKFConfig(min_history_steps=1))
    assert set(out) == {"full", "short"}
    assert np.isfinite(out["short"].mean_m).all()


@pytest.mark.parametrize(
    ("kwargs", "expectation"),
    [
        ({"horizon_s": 0.0}, pytest.raises(ConfigError, match="horizon_s")),
        ({"horizon_s": float("nan")}, pytest.raises(ConfigError, match="horizon_s")),
        ({"horizon_s": 3.0}, does_not_raise()),
    ],
    ids=["zero-horizon", "nan-horizon", "ok"],
)
def test_horizon_checks(kwargs, expectation):
    scene = _scene_for_histories()
    with expectation:
        assert predict_ukf(scene, 30, **kwargs)["full"].times_s.shape == (30,)


def test_bad_configs_and_single_step_scene():
    with pytest.raises(ConfigError, match="kappa"):
        UKFConfig(kappa=-6.0)
    with pytest.raises(ConfigError, match="position_std_m"):
        UKFConfig(position_std_m=0.0)
    track = Track(
        "a",
        ActorKind.VEHICLE,
        np.zeros((1, 2)),
        np.zeros(1),
        np.zeros((1, 2)),
        np.ones(1, bool),
        4.5,
        1.9,
    )
    one = scene_with(two_lane_road(), [track])
    with pytest.raises(SceneError, match="single timestep"):
        predict_ukf(one, 0)


# --- constant velocity --------------------------------------------------------------------------


def test_constant_velocity_closed_form():
    xy, vel = _straight()
    scene = _scene_for_histories()
    out = predict_constant_velocity(scene, 30, sigma_growth_mps=0.5)
    assert set(out) == {"full", "short"}
    pred = out["full"]
    np.testing.assert_allclose(pred.mean_m[0], xy[30] + pred.times_s[:, None] * vel, atol=1e-9)
    np.testing.assert_allclose(pred.cov_m2[0, :, 0, 0], (0.5 * pred.times_s) ** 2)
    np.testing.assert_allclose(pred.cov_m2[0, :, 0, 1], 0.0)
    zero = predict_constant_velocity(scene, 30, ["full"], sigma_growth_mps=0.0)["full"]
    assert (zero.cov_m2 == 0).all()
    with pytest.raises(SceneError, match="not observed"):
        predict_constant_velocity(scene, 30, ["late"])
    with pytest.raises(ConfigError, match="sigma_growth_mps"):
        predict_constant_velocity(scene, 30, sigma_growth_mps=-1.0)
