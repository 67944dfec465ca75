import numpy as np
import pytest

from lonplan.io.motion import velocity_from_positions


def test_constant_velocity_is_exact_and_gaps_are_not_bridged():
    t = np.arange(10) * 0.1
    xy = np.stack([3.0 * t, -1.0 * t], axis=1)
    valid = np.ones(10, dtype=bool)
    valid[4] = False  # a gap: steps 3 and 5 must not be differenced across it
    xy[4] = [1e6, 1e6]  # garbage at the invalid step must not leak
    vel = velocity_from_positions(xy[None], valid[None], t)[0]
    np.testing.assert_allclose(vel[valid], np.tile([3.0, -1.0], (9, 1)), atol=1e-9)
    assert (vel[4] == 0).all()


def test_isolated_step_has_zero_velocity_and_uneven_steps_are_used():
    t = np.array([0.0, 0.1, 0.25, 0.3, 0.5])
    xy = np.stack([2.0 * t, np.zeros(5)], axis=1)
    valid = np.array([True, True, True, False, True])
    vel = velocity_from_positions(xy[None], valid[None], t, smooth=False)[0]
    np.testing.assert_allclose(vel[:3, 0], 2.0)
    assert (vel[4] == 0).all()


def test_smoothing_damps_jitter():
    rng = np.random.default_rng(0)
    t = np.arange(100) * 0.1
    xy = np.stack([5.0 * t, np.zeros(100)], axis=1) + rng.normal(0, 0.05, (100, 2))
    valid = np.ones((1, 100), dtype=bool)
    raw = velocity_from_positions(xy[None], valid, t, smooth=False)[0]
    smooth = velocity_from_positions(xy[None], valid, t)[0]
    assert np.std(smooth[:, 0] - 5.0) < 0.8 * np.std(raw[:, 0] - 5.0)
    assert np.mean(smooth[:, 0]) == pytest.approx(5.0, abs=0.05)


def test_shapes_are_checked():
    with pytest.raises(ValueError, match=r"xy_m \(A,T,2\)"):
        velocity_from_positions(np.zeros((3, 2)), np.ones(3, dtype=bool), np.arange(3.0))
