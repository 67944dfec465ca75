import math

import numpy as np
import pytest
import shapely

from lonplan.geometry import box_corners
from lonplan.sim.boxes import boxes_overlap, time_to_collision


def _poly(c, h, length, width):
    return shapely.Polygon(box_corners(np.asarray(c)[None], np.array([h]), length, width)[0])


def test_overlap_agrees_with_shapely_on_random_boxes():
    rng = np.random.default_rng(0)
    n = 3000
    ca = rng.uniform(-4, 4, (n, 2))
    cb = rng.uniform(-4, 4, (n, 2))
    ha, hb = rng.uniform(-np.pi, np.pi, (2, n))
    la, lb = rng.uniform(0.5, 6.0, (2, n))
    wa, wb = rng.uniform(0.3, 2.5, (2, n))
    got = boxes_overlap(ca, ha, la, wa, cb, hb, lb, wb)
    agree = 0
    for i in range(n):
        a, b = _poly(ca[i], ha[i], la[i], wa[i]), _poly(cb[i], hb[i], lb[i], wb[i])
        if a.distance(b) < 1e-6 and a.intersection(b).area < 1e-6:
            continue  # touching within round-off: either answer is right
        assert got[i] == a.intersects(b), i
        agree += 1
    assert agree > 0.99 * n
    assert 0.2 < got.mean() < 0.8  # both outcomes are exercised


def test_overlap_broadcasts_one_box_against_many():
    centers = np.array([[0.0, 0.0], [4.6, 0.0], [10.0, 0.0], [0.0, 1.9]])
    got = boxes_overlap([0.0, 0.0], 0.0, 4.5, 1.8, centers, np.zeros(4), 4.5, 1.8)
    assert got.tolist() == [True, False, False, False]  # 4.6 m apart: 0.1 m gap; 1.9 > 1.8


def test_touching_boxes_do_not_overlap():
    assert not boxes_overlap([0, 0], 0.0, 4.0, 2.0, [4.0, 0.0], 0.0, 4.0, 2.0)
    assert boxes_overlap([0, 0], 0.0, 4.0, 2.0, [3.999, 0.0], 0.0, 4.0, 2.0)


def _straight(speed, n=31, dt=0.1, heading=0.0, start=(0.0, 0.0)):
    t = np.arange(n) * dt
    forward = np.array([math.cos(heading), math.sin(heading)])
    return np.asarray(start) + (speed * t)[:, None] * forward, np.full(n, heading)


@pytest.mark.parametrize(
    ("other", "velocity", "expected"),
    [
        # head-on: gap 30 - 4.5 = 25.5 m closed at 10 + 8 m/s
        ([30.0, 0.0], [-8.0, 0.0], 25.5 / 18.0),
        # a stopped car ahead: 20 - 4.5 m at 10 m/s
        ([20.0, 0.0], [0.0, 0.0], 15.5 / 10.0),
        # a slower lead car: 12 - 4.5 m closed at 10 - 6 m/s
        ([12.0, 0.0], [6.0, 0.0], 7.5 / 4.0),
        # the same 20 m ahead: 15.5 / 4 s is beyond the 3 s horizon
        ([20.0, 0.0], [6.0, 0.0], math.inf),
        # the same car in the next lane never touches
        ([10.0, 3.5], [-8.0, 0.0], math.inf),
        # overlapping now
        ([2.0, 0.5], [0.0, 0.0], 0.0),
    ],
    ids=[
        "head_on",
        "stopped_ahead",
        "slower_lead",
        "lead_beyond_horizon",
        "next_lane",
        "overlapping",
    ],
)
def test_ttc_on_hand_cases(other, velocity, expected):
    ego_c, ego_h = _straight(10.0)
    ttc = time_to_collision(
        ego_c, ego_h, 4.5, 1.8,
        np.array([other]), np.zeros(1), np.array([velocity]), np.array([4.5]), np.array([1.8]),
        0.1,
    )  # fmt: skip
    if math.isinf(expected):
        assert math.isinf(ttc[0])
    else:
        assert ttc[0] == pytest.approx(expected, abs=2e-3)


def test_ttc_of_a_crossing_car():
    # Ego east at 10 m/s from x=0; a car going north at 10 m/s from (20, -20): both fronts
    # meet the crossing box; first contact when ego front reaches x = 20 - 1.0 (half the
    # other's width 2.0) ... checked against a dense sampling instead of a closed form.
    ego_c, ego_h = _straight(10.0, n=41)
    args = (np.array([[20.0, -20.0]]), np.array([math.pi / 2]), np.array([[0.0, 10.0]]),
            np.array([4.5]), np.array([2.0]))  # fmt: skip
    ttc = time_to_collision(ego_c, ego_h, 4.5, 1.8, *args, 0.1)[0]
    t = np.arange(0, 4.0, 1e-4)
    hits = boxes_overlap(
        np.stack([10.0 * t, 0 * t], 1), 0.0, 4.5, 1.8,
        np.stack([20.0 + 0 * t, -20.0 + 10.0 * t], 1), math.pi / 2, 4.5, 2.0,
    )  # fmt: skip
    assert ttc == pytest.approx(t[np.argmax(hits)], abs=2e-4)


def test_box_corners_take_per_box_sizes():
    rng = np.random.default_rng(5)
    center = rng.uniform(-10, 10, (6, 2))
    heading = rng.uniform(-np.pi, np.pi, 6)
    length, width = rng.uniform(2, 6, 6), rng.uniform(1, 3, 6)
    many = box_corners(center, heading, length[:, None], width[:, None])
    for k in range(6):
        one = box_corners(center[k : k + 1], heading[k : k + 1], length[k], width[k])[0]
        np.testing.assert_allclose(many[k], one)
        assert shapely.Polygon(many[k]).area == pytest.approx(length[k] * width[k])
