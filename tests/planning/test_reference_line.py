"""The reference line: Frenet frame, corridor edges, routes from logs."""

from __future__ import annotations

import numpy as np
import pytest

from lonplan.errors import MapError, SceneError
from lonplan.geometry import arc_length
from lonplan.map import LaneMap
from lonplan.planning.reference_line import ReferenceLine, check_route, route_from_log
from lonplan.scene import Scene
from tests.planning.scenes import road, single_lane
from tests.synthetic import (
    arc,
    fork_map,
    lane_from_centerline,
    roundabout_map,
    straight,
    track_along,
)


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


def _kinked_route() -> LaneMap:
    """Two lanes meeting at a 10 degree kink, the second a coarse polyline turn of 45 degree
    steps (as SUMO builds junction lanes), then a sub-metre lane pointing backwards."""
    a = straight(0.0, 50.0, 0.0, n=6)
    turn = np.deg2rad(10.0)
    b = a[-1] + np.outer(np.linspace(0.0, 30.0, 4), [np.cos(turn), np.sin(turn)])
    steps = np.deg2rad([10.0, 55.0, 100.0])
    c = b[-1] + np.cumsum(np.stack([np.cos(steps), np.sin(steps)], axis=1) * 4.0, axis=0)
    c = np.vstack([b[-1], c])
    back = np.vstack([c[-1], c[-1] - 0.2 * np.array([np.cos(steps[-1]), np.sin(steps[-1])])])
    lanes = [
        lane_from_centerline("A", a, successors=("B",)),
        lane_from_centerline("B", b, successors=("C",)),
        lane_from_centerline("C", c, successors=("D",)),
        lane_from_centerline("D", back),
    ]
    return LaneMap(lanes, map_id="kinked")


def test_reference_line_is_smooth_through_kinks_and_cusps():
    lane_map = _kinked_route()
    ref = ReferenceLine.from_lanes(lane_map, ["A", "B", "C", "D"])
    heading = np.unwrap(ref.heading_rad)
    # Stations every 0.5 m of the smoothed line's own arc length.
    np.testing.assert_allclose(np.diff(ref.s_m), 0.5, atol=1e-6)
    np.testing.assert_allclose(np.diff(arc_length(ref.xy_m)), 0.5, atol=5e-3)
    # No heading step (the raw chain steps by 10 degrees at the joint, 45 in the turn), no
    # reversal, and a curvature that a car can drive, continuous along s.
    joint = np.abs(ref.s_m - 50.0) < 5.0
    assert np.degrees(np.abs(np.diff(heading[joint]))).max() < 2.0
    assert np.all(np.diff(heading) > -0.02)  # a left turn all through: the cusp is gone
    assert np.abs(ref.kappa_1pm).max() < 0.5
    assert np.abs(np.diff(ref.kappa_1pm)).max() < 0.05
    # Curvature is the heading's derivative; the line stays within 0.4 m of the lanes.
    np.testing.assert_allclose(np.gradient(heading, ref.s_m), ref.kappa_1pm, atol=0.01)
    raw = np.vstack([lane_map.lanes[x].stations_xy_m for x in "ABC"])
    on_route = (ref.s_m >= 0.0) & (ref.s_m <= ref.route_end_s_m)
    _, offset = ReferenceLine.from_lanes(lane_map, ["A", "B", "C"]).project(raw)
    assert np.abs(offset).max() < 0.4
    s_raw, l_raw = ref.project(raw)
    assert np.abs(l_raw).max() < 0.4 and on_route.sum() > 0
    # The first route lane starts at s = 0 and the stations run past the route end.
    assert ref.s_m[0] < 0.0 < ref.route_end_s_m < ref.s_m[-1]
    assert s_raw.min() == pytest.approx(0.0, abs=0.1)


def test_projection_near_the_route_start_on_a_looping_route():
    # Out along y = 0, a U-turn of radius 4, back along y = 8: a point at y = 4.5 is nearer
    # the way back, but the ego is where its route starts.
    out = straight(0.0, 50.0, 0.0, n=11)
    turn = arc((50.0, 4.0), 4.0, -np.pi / 2, np.pi / 2, n=20)
    back = straight(50.0, 0.0, 8.0, n=11)
    lane_map = LaneMap(
        [
            lane_from_centerline("A", out, successors=("B",)),
            lane_from_centerline("B", turn, successors=("C",)),
            lane_from_centerline("C", back),
        ],
        map_id="loop",
    )
    ref = ReferenceLine.from_lanes(lane_map, ["A", "B", "C"])
    point = np.array([10.0, 4.5])
    s_any, _ = ref.project(point[None])
    assert s_any[0] > 60.0  # the nearest station is on the way back
    s, lat = ref.project_near(point, ref.route_start_s_m)
    assert s == pytest.approx(10.0, abs=0.3) and lat == pytest.approx(4.5, abs=0.3)
    # With the ego's heading: driving out it stays on the way out; driving back (past the
    # U-turn, its route still listing the lanes it came by) it is on the way back.
    assert ref.project_near(point, ref.route_start_s_m, 0.0) == pytest.approx((s, lat))
    s_back, lat_back = ref.project_near(point, ref.route_start_s_m, np.pi)
    assert s_back == pytest.approx(float(s_any[0]), abs=0.3) and s_back > 90.0
    assert lat_back == pytest.approx(3.5, abs=0.3)
    # On a route that does not loop, the same as the plain projection.
    for x in (3.0, 20.0, 47.0):
        p = np.array([x, -1.2])
        s_plain, l_plain = ref.project(p[None])
        assert ref.project_near(p, ref.route_start_s_m) == pytest.approx(
            (float(s_plain[0]), float(l_plain[0])), abs=1e-9
        )
