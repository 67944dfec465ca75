import numpy as np
import pytest

from lonplan.errors import ConfigError
from lonplan.sim.comfort import CHANNELS, NUPLAN_COMFORT, ComfortBounds, comfort_signals

DT = 0.1


def test_nuplan_values():
    b = NUPLAN_COMFORT
    assert (b.min_lon_accel_mps2, b.max_lon_accel_mps2) == (-4.05, 2.40)
    assert b.max_abs_lat_accel_mps2 == 4.89
    assert (b.max_abs_lon_jerk_mps3, b.max_abs_mag_jerk_mps3) == (4.13, 8.37)
    assert (b.max_abs_yaw_rate_radps, b.max_abs_yaw_accel_radps2) == (0.95, 1.93)


def test_constant_speed_straight_is_comfortable_everywhere():
    s = comfort_signals(np.full(100, 10.0), np.full(100, 0.3), DT)
    assert s.comfortable.all()
    assert set(s.within) == set(CHANNELS)
    np.testing.assert_allclose(s.lon_accel_mps2, 0.0, atol=1e-9)


def test_hard_braking_breaks_the_acceleration_bound_on_its_steps_only():
    v = np.concatenate([np.full(40, 15.0), 15.0 - 6.0 * DT * np.arange(1, 21), np.full(40, 3.0)])
    s = comfort_signals(v, np.zeros_like(v), DT)
    bad = ~s.within["lon_accel"]
    assert bad[45:55].all()  # inside the -6 m/s^2 ramp
    assert not bad[:30].any() and not bad[-30:].any()
    share = s.comfortable.mean()
    assert 0.5 < share < 0.9  # the accounting is per step


def test_lateral_acceleration_and_yaw_rate_on_a_circle():
    # 12 m/s on a 20 m radius: yaw rate 0.6 rad/s (ok), lateral 7.2 m/s^2 (not ok)
    t = np.arange(100) * DT
    s = comfort_signals(np.full(100, 12.0), 0.6 * t, DT)
    np.testing.assert_allclose(s.yaw_rate_radps, 0.6, atol=1e-6)
    np.testing.assert_allclose(s.lat_accel_mps2, 7.2, atol=1e-5)
    assert s.within["yaw_rate"].all() and not s.within["lat_accel"].any()


def test_heading_wrap_is_no_yaw_spike():
    h = np.linspace(3.0, 3.4, 50)
    wrapped = (h + np.pi) % (2 * np.pi) - np.pi
    s = comfort_signals(np.full(50, 5.0), wrapped, DT)
    assert s.within["yaw_rate"].all() and s.within["yaw_accel"].all()


def test_short_and_bad_inputs():
    s = comfort_signals(np.array([5.0, 5.0, 5.0]), np.zeros(3), DT)
    assert s.comfortable.all()
    with pytest.raises(ValueError, match="one length"):
        comfort_signals(np.zeros(3), np.zeros(4), DT)
    with pytest.raises(ValueError, match="finite"):
        comfort_signals(np.array([1.0, np.nan]), np.zeros(2), DT)
    with pytest.raises(ConfigError):
        ComfortBounds(min_lon_accel_mps2=1.0)
