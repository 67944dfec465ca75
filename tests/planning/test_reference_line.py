"""The reference line: Frenet frame, corridor edges, routes from logs."""

from __future__ import annotations

import numpy as np
import pytest

from lonplan.errors import MapError, SceneError
from lonplan.geometry import arc_length
from lonplan.planning.reference_line import ReferenceLine, check_route, route_from_log
from lonplan.scene import Scene
from tests.planning.scenes import road, single_lane
from tests.synthetic import fork_map, roundabout_map, track_along


def test_frenet_round_trip_on_a_curve():
    ref = ReferenceLine.from_lanes(roundabout_map(), ["Q0", "Q1"])
    rng = np.random.default_rng(0)
    s = rng.uniform(2.0, 55.0, 50)
    lat = rng.uniform(-2.0, 2.0, 50)
    s2, l2 = ref.project(ref.to_world(s, lat))
    np.testing.assert_allclose(s2, s, atol=0.05)
    np.testing.assert_allclose(l2, lat, atol=0.02)
    # Curvature of the 20 m ring, left turn positive.
    inner = (ref.s_m > 5) & (ref.s_m < ref.route_end_s_m - 5)
    np.testing.assert_allclose(ref.kappa_1pm[inner], 1 / 20, atol=2e-3)


def test_corridor_holds_same_direction_neighbours():
    ref = ReferenceLine.from_lanes(road(), ["R"])
    mid = (ref.s_m > 5) & (ref.s_m < 395)
    np.testing.assert_allclose(ref.left_m[mid], 3.6 + 1.8, atol=1e-6)
    np.testing.assert_allclose(ref.right_m[mid], -1.8, atol=1e-6)
    alone = ReferenceLine.from_lanes(single_lane(), ["R"])
    np.testing.assert_allclose(alone.left_m[mid], 1.8, atol=1e-6)
    # Past the route the last edges are held.
    assert alone.s_m[-1] > 400 and alone.left_m[-1] == pytest.approx(1.8)


def test_corridor_is_continuous_at_lane_joints():
    ref = ReferenceLine.from_lanes(fork_map(), ["A", "C"])
    assert (ref.left_m > 1.7).all() and (ref.right_m < -1.7).all()


def _drive(lane_map, points: np.ndarray, speed: float = 8.0) -> Scene:
    s = arc_length(points)
    t = np.arange(0.0, s[-1] / speed, 0.1)
    xy = np.stack([np.interp(t * speed, s, points[:, k]) for k in range(2)], axis=1)
    return Scene("log", lane_map, t, {"sdv": track_along("sdv", xy)}, sdv_id="sdv")


def test_route_from_log_follows_the_fork_branch_taken():
    m = fork_map()
    approach = np.stack([np.linspace(20, 50, 31), np.zeros(31)], axis=1)
    left = _drive(m, np.vstack([approach, m.lane("C").stations_xy_m[1:40]]))
    straight = _drive(m, np.vstack([approach, m.lane("B").stations_xy_m[1:40]]))
    assert route_from_log(left, 10) == ("A", "C")
    assert route_from_log(straight, 10) == ("A", "B")


def test_route_from_log_extends_along_successors():
    ring = roundabout_map()  # quarter arcs of 31.4 m
    a = np.linspace(0.2, 0.6, 20)  # a short log within Q0
    scene = _drive(ring, np.stack([20 * np.cos(a), 20 * np.sin(a)], axis=1), speed=5.0)
    # Q0's predecessor (the SDV is near Q0's start), then successors until 80 m ahead.
    route = route_from_log(scene, 0, min_length_m=80.0)
    assert route == ("Q3", "Q0", "Q1", "Q2")
    assert len(check_route(ring, route)) == len(route)
    # A longer log into Q1 (and a shorter minimum) keeps the lanes it drove through.
    a = np.linspace(0.2, 2.2, 60)
    scene = _drive(ring, np.stack([20 * np.cos(a), 20 * np.sin(a)], axis=1), speed=5.0)
    assert route_from_log(scene, 0, min_length_m=30.0) == ("Q3", "Q0", "Q1")


@pytest.mark.parametrize(
    ("route", "match"),
    [
        ([], "empty"),
        (["R", "nope"], "no lane 'nope'"),
        (["R", "L"], "not a successor"),
        ("R", "string"),
    ],
    ids=["empty", "unknown", "not-chained", "string"],
)
def test_bad_routes_are_map_errors(route, match):
    with pytest.raises(MapError, match=match):
        ReferenceLine.from_lanes(road(), route)


def test_route_from_log_needs_an_sdv_on_a_lane():
    m = road()
    off = _drive(m, np.array([[0.0, 50.0], [30.0, 50.0]]))
    with pytest.raises(SceneError, match="on no lane"):
        route_from_log(off, 0)
    no_sdv = Scene("x", m, off.timestamps_s, off.tracks, sdv_id=None)
    with pytest.raises(SceneError, match="no SDV"):
        route_from_log(no_sdv, 0)
