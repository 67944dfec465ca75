import math

import numpy as np
import pytest

from lonplan.geometry import arc_length
from lonplan.sim.boxes import boxes_overlap
from lonplan.sim.routes import LaneChain
from lonplan.sim.safety import (
    CollisionType,
    classify_collision,
    front_bumper_touches,
    is_behind_rear_axle,
    sdv_ttc,
)


@pytest.mark.parametrize(
    ("sdv_v", "other_v", "behind", "front", "straddle", "kind", "fault"),
    [
        (0.0, 5.0, False, True, False, CollisionType.STOPPED_EGO, False),
        (5.0, 0.0, False, True, False, CollisionType.STOPPED_TRACK, True),
        (5.0, 8.0, True, False, False, CollisionType.ACTIVE_REAR, False),
        (5.0, 3.0, False, True, False, CollisionType.ACTIVE_FRONT, True),
        (5.0, 3.0, False, False, False, CollisionType.ACTIVE_LATERAL, False),
        (5.0, 3.0, False, False, True, CollisionType.ACTIVE_LATERAL, True),
    ],
    ids=["stopped_ego", "stopped_track", "rear_ended", "front", "lateral", "lateral_straddling"],
)
def test_at_fault_rule(sdv_v, other_v, behind, front, straddle, kind, fault):
    assert classify_collision(sdv_v, other_v, behind, front, straddle) == (kind, fault)


def test_front_bumper_and_behind_geometry():
    ego = np.zeros(2)
    # a car just ahead, overlapping the SDV's front; one overlapping its rear
    ahead = np.array([4.3, 0.0])
    rear = np.array([-4.3, 0.0])
    assert front_bumper_touches(ego, 0.0, 4.5, 1.8, ahead, 0.0, 4.5, 1.8)
    assert not front_bumper_touches(ego, 0.0, 4.5, 1.8, rear, 0.0, 4.5, 1.8)
    np.testing.assert_array_equal(
        is_behind_rear_axle(ego, 0.0, 4.5, np.stack([ahead, rear, [0.0, 2.0]])),
        [False, True, False],
    )


def _straight_chain(length=200.0):
    xy = np.stack([np.arange(0, length + 1.0), np.zeros(int(length) + 1)], axis=1)
    return LaneChain(("a",), xy, arc_length(xy), np.zeros(len(xy), dtype=np.int64))


def test_sdv_ttc_follows_the_route_and_skips_cars_behind_or_a_stopped_sdv():
    chain = _straight_chain()
    others = np.array([[30.0, 0.0], [-20.0, 0.0]])
    args = (
        others,
        np.zeros(2),
        np.array([[-8.0, 0.0], [15.0, 0.0]]),
        np.full(2, 4.5),
        np.full(2, 1.8),
    )
    ttc = sdv_ttc(chain, np.zeros(2), 0.0, 10.0, 4.5, 1.8, *args)
    assert ttc[0] == pytest.approx(25.5 / 18.0, abs=2e-3)
    assert math.isinf(ttc[1])  # the fast car behind is not the SDV's near miss
    assert np.isinf(sdv_ttc(chain, np.zeros(2), 0.0, 0.0, 4.5, 1.8, *args)).all()


def test_sdv_ttc_along_a_turning_route():
    # the route turns left 90 degrees after 20 m; a car waits 10 m up the new road
    s = np.arange(0, 21.0)
    turn = np.stack(
        [
            20 + 10 * np.sin(np.linspace(0, np.pi / 2, 16)),
            10 - 10 * np.cos(np.linspace(0, np.pi / 2, 16)),
        ],
        1,
    )
    up = np.stack([np.full(30, 30.0), 10 + np.arange(1, 31.0)], 1)
    xy = np.vstack([np.stack([s, 0 * s], 1), turn[1:], up])
    chain = LaneChain(("a",), xy, arc_length(xy), np.zeros(len(xy), dtype=np.int64))
    car = (
        np.array([[30.0, 22.0]]),
        np.array([np.pi / 2]),
        np.zeros((1, 2)),
        np.array([4.5]),
        np.array([1.8]),
    )
    along = sdv_ttc(chain, np.zeros(2), 0.0, 10.0, 4.5, 1.8, *car, horizon_s=6.0)
    straight = sdv_ttc(None, np.zeros(2), 0.0, 10.0, 4.5, 1.8, *car, horizon_s=6.0)
    assert np.isfinite(along[0]) and math.isinf(straight[0])


@pytest.mark.parametrize("heading_off_deg", [0.0, 35.0])
def test_sdv_ttc_moves_a_turning_car_along_its_lanes(heading_off_deg):
    # A car heads south towards the SDV's road and turns left onto a road 6 m beside it:
    # at constant velocity it crosses the SDV's path, along its lanes it never comes close.
    # Heading 35 degrees off its lane (a coarse junction polyline) it still follows it.
    theta = np.linspace(np.pi, 1.5 * np.pi, 31)
    arc = np.stack([26.0 + 6.0 * np.cos(theta), 12.0 + 6.0 * np.sin(theta)], 1)
    east = np.stack([26.0 + np.arange(1, 60.0), np.full(59, 6.0)], 1)
    xy = np.vstack([np.array([[20.0, 20.0]]), arc, east])
    turn = LaneChain(("t",), xy, arc_length(xy), np.zeros(len(xy), dtype=np.int64))
    car = (
        np.array([[20.0, 12.0]]),
        np.array([np.radians(-90.0 + heading_off_deg)]),
        np.array([[0.0, -8.0]]),
        np.array([4.5]),
        np.array([1.8]),
    )
    sdv = (_straight_chain(), np.zeros(2), 0.0, 10.0, 4.5, 1.8)
    straight = sdv_ttc(*sdv, *car)
    along = sdv_ttc(*sdv, *car, other_chains=[turn])
    assert 1.0 < straight[0] < 2.0
    assert math.isinf(along[0])
    # without a chain an actor keeps its constant velocity
    np.testing.assert_array_equal(sdv_ttc(*sdv, *car, other_chains=[None]), straight)


def test_oracle_mixture_spreads_along_the_heading_by_the_brackets():
    from lonplan.sim.oracle import as_mixture
    from lonplan.timing import TimedTrajectory

    t = np.arange(11) * 0.1

    def traj(v, early=None, late=None):
        xy = np.stack([v * t, 0 * t], 1)
        return TimedTrajectory("a", 1.0, t, v * t, xy, 0 * t, np.full(11, v), 0 * t, 4.5, 1.8,
                               early=early, late=late)  # fmt: skip

    mix = as_mixture(traj(10.0, early=traj(12.0), late=traj(7.0)), 30)
    assert mix.times_s[0] == pytest.approx(0.1) and len(mix.times_s) == 10
    sigma_along = np.sqrt(mix.cov_m2[0, :, 0, 0])
    np.testing.assert_allclose(sigma_along, 3.0 * t[1:], atol=1e-3)  # the late offset is larger
    np.testing.assert_allclose(np.sqrt(mix.cov_m2[0, :, 1, 1]), 0.05)


def _parked(center, heading, length=4.5, width=1.8):
    return (
        np.array([center], dtype=np.float64),
        np.array([heading]),
        np.zeros((1, 2)),
        np.array([length]),
        np.array([width]),
    )


def test_sdv_ttc_along_lanes_starts_from_the_sdv_heading():
    # The SDV heads 15 degrees right of its lane; a parked car's rear is 0.07 m clear of its
    # left side. Turned onto the lane heading at once, the SDV's box would overlap
    # the car now (TTC 0); starting from its own heading, it touches only as it turns in.
    car = _parked((4.0, 1.5), 0.0, length=5.0)
    sdv = (_straight_chain(), np.zeros(2), np.radians(-15.0), 5.0, 4.5, 1.8)
    assert not boxes_overlap(*sdv[1:3], 4.5, 1.8, car[0], car[1], car[3], car[4])[0]
    ttc = sdv_ttc(*sdv, *car)
    assert 0.0 < ttc[0] < 1.0


def test_sdv_ttc_moves_a_box_far_beside_its_lanes_straight():
    # Cutting across a junction, the SDV is 2.8 m right of the lane SUMO assigned it and
    # 40 degrees off its heading, passing a parked bicycle 0.4 m clear: along the lane it
    # would swing into the bicycle; not on the lane, it goes straight and passes it.
    chain_h = np.radians(40.0)
    start = 2.8 * np.array([-np.sin(chain_h), np.cos(chain_h)])  # the lane's left normal
    s = np.arange(-30.0, 60.0)
    xy = start + s[:, None] * np.array([np.cos(chain_h), np.sin(chain_h)])
    chain = LaneChain(("a",), xy, arc_length(xy), np.zeros(len(xy), dtype=np.int64))
    bike = _parked((1.46, 2.07), np.radians(22.0), length=2.1, width=0.8)
    sdv = (chain, np.zeros(2), 0.0, 2.6, 4.5, 1.8)
    assert math.isinf(sdv_ttc(*sdv, *bike)[0])
    assert math.isinf(sdv_ttc(None, *sdv[1:], *bike)[0])
