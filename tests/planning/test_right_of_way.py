"""Right of way: actors that must give way to the ego at a junction are held at their lines."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lonplan.map import LaneMap
from lonplan.planning import PLAN_DEFAULT, PLAN_PRESETS, Decision, Planner, PlanStatus
from lonplan.planning.right_of_way import hold_at_stop_lines
from tests.planning.scenes import cost_map, moving, scene, timed
from tests.synthetic import lane_from_centerline, straight

X_J = 60.0  # the junction's centre; the ego's road runs along y = 0, the cross road x = X_J
EGO_ROUTE = ("W", ":J_0", "E")


def junction_map(cross_yields: bool = True) -> LaneMap:
    """The ego's road W -> :J_0 -> E and a cross road S -> :J_1 -> N (northwards).

    ``cross_yields``: the cross road's link :J_1 gives way to the ego's :J_0 (else the
    ego's gives way to it).
    """

    def north(y0: float, y1: float) -> np.ndarray:
        return np.c_[np.full(11, X_J), np.linspace(y0, y1, 11)]

    return LaneMap(
        [
            lane_from_centerline("W", straight(0, X_J - 5), successors=(":J_0",)),
            lane_from_centerline(
                ":J_0", straight(X_J - 5, X_J + 5, n=3), successors=("E",), predecessors=("W",),
                is_intersection=True, yields_to=() if cross_yields else (":J_1",),
            ),
            lane_from_centerline("E", straight(X_J + 5, 400), predecessors=(":J_0",)),
            lane_from_centerline("S", north(-100, -5), successors=(":J_1",)),
            lane_from_centerline(
                ":J_1", north(-5, 5), successors=("N",), predecessors=("S",),
                is_intersection=True, yields_to=(":J_0",) if cross_yields else (),
            ),
            lane_from_centerline("N", north(5, 200), predecessors=(":J_1",)),
        ],
        map_id="junction",
    )  # fmt: skip


def cross_car(y_now: float, v: float = 10.0, with_lanes: bool = True):
    """The cross road's car at (X_J, y_now) heading north, and its trajectory over S, :J_1, N."""
    track = moving("cross", X_J, y_now, v, heading=np.pi / 2)
    traj = timed(track)
    if with_lanes:
        on_s = y_now + 100.0  # its arc length along S (which starts at y = -100)
        starts = np.array([-on_s, 95.0 - on_s, 105.0 - on_s])
        traj = dataclasses.replace(traj, lane_ids=("S", ":J_1", "N"), lane_start_s_m=starts)
    return track, traj


def held(traj, lane_map=None, route=EGO_ROUTE, link_states=None):
    out = hold_at_stop_lines(
        {"cross": (traj,)}, lane_map or junction_map(), route, link_states, decel_mps2=3.0
    )
    return out["cross"][0]


def test_a_car_on_the_minor_road_that_can_stop_waits_at_its_line():
    _, traj = cross_car(-30.0)  # front 22.75 m short of the line, 16.7 m to stop from 10 m/s
    out = held(traj)
    line_y = -5.0 - traj.length_m / 2
    assert out.xy_m[:, 1].max() <= line_y + 1e-9
    assert out.xy_m[:, 1].max() > line_y - 1.0  # up to the line, no farther back
    stopped = out.s_m >= out.s_m.max() - 1e-9
    assert (out.v_mps[stopped] == 0).all()
    np.testing.assert_array_equal(out.xy_m[:5], traj.xy_m[:5])  # it still drives up to it


@pytest.mark.parametrize(
    "case",
    [
        "committed",
        "at the line",
        "ego has to yield",
        "ego elsewhere",
        "no lanes",
        "green",
        "priority green",
    ],
)
def test_the_car_keeps_its_timing_where_it_need_not_or_cannot_give_way(case):
    y_now, lane_map, route, states, v = -30.0, junction_map(), EGO_ROUTE, None, 10.0
    if case == "committed":
        y_now = -15.0  # front 7.75 m short of the line: braking at 3 m/s^2 needs 16.7 m
    elif case == "at the line":
        y_now, v = -8.0, 1.5  # front 0.75 m short, starting off: it goes when it judges
    elif case == "ego has to yield":
        lane_map = junction_map(cross_yields=False)
    elif case == "ego elsewhere":
        route = ("E",)  # past the junction: the car's link gives way to no link of the route
    elif case == "green":
        lane_map, states = junction_map(cross_yields=False), {":J_1": "g"}
    elif case == "priority green":  # a "G" gives way to no one, whatever the junction says
        states = {":J_1": "G"}
    _, traj = cross_car(y_now, v, with_lanes=case != "no lanes")
    assert held(traj, lane_map, route, states) is traj


@pytest.mark.parametrize("a0, waits", [(0.0, False), (-2.0, False), (-4.5, True)])
def test_a_car_braking_harder_than_the_give_way_deceleration_can_still_stop(a0, waits):
    """Front 12.75 m short of its line at 10 m/s: braking at 3 m/s^2 needs 16.7 m, so a car
    keeping its speed (or braking softer) is committed; one already braking at 4.5 m/s^2
    stops within 11.1 m, and waits there."""
    _, traj = cross_car(-20.0)
    a = traj.a_mps2.copy()
    a[0] = a0
    traj = dataclasses.replace(traj, a_mps2=a)
    assert (held(traj) is not traj) is waits


@pytest.mark.parametrize("state", ["r", "y", "u"])
def test_a_red_or_yellow_signal_holds_a_car_that_has_right_of_way_otherwise(state):
    """Also one already at its line; a green without priority ("g") keeps the junction's
    own logic."""
    for y_now, v in ((-30.0, 10.0), (-8.0, 1.5)):
        _, traj = cross_car(y_now, v)
        out = held(traj, junction_map(cross_yields=False), ("E",), {":J_1": state})
        assert out.xy_m[:, 1].max() <= -5.0 - traj.length_m / 2 + 1e-9
    _, traj = cross_car(-30.0)
    out = held(traj, junction_map(), EGO_ROUTE, {":J_1": "g"})
    assert out.xy_m[:, 1].max() <= -5.0 - traj.length_m / 2 + 1e-9


def test_a_car_on_the_egos_route_before_the_junction_is_left_alone():
    """A lead car's own link (here the ego's) is no crossing, whatever it gives way to."""
    track = moving("lead", 30.0, 0.0, 10.0)
    traj = dataclasses.replace(
        timed(track), lane_ids=EGO_ROUTE, lane_start_s_m=np.array([-30.0, 25.0, 35.0])
    )
    # Its link (the ego's) shows red, so the car would be held were it not on the route.
    out = hold_at_stop_lines({"lead": (traj,)}, junction_map(), EGO_ROUTE, {":J_0": "r"})
    assert out["lead"][0] is traj


def test_the_timing_brackets_are_held_too():
    _, traj = cross_car(-30.0)
    fast = dataclasses.replace(
        traj, s_m=1.5 * traj.s_m, xy_m=np.c_[traj.xy_m[:, 0], -30.0 + 1.5 * traj.s_m]
    )
    out = held(dataclasses.replace(traj, early=fast, late=traj))
    for part in (out, out.early, out.late):
        assert part.xy_m[:, 1].max() <= -5.0 - traj.length_m / 2 + 1e-9


def _plan(right_of_way: bool, cross_yields: bool = True):
    lane_map = junction_map(cross_yields)
    ego = moving("ego", 20.0, 0.0, 10.0)  # its front at the junction in about 3.5 s
    track, traj = cross_car(-30.0)  # there in 3 s, 22.75 m short of its line
    sc = scene(lane_map, ego, [track])
    config = PLAN_DEFAULT if right_of_way else PLAN_PRESETS["no_right_of_way"]
    cm = cost_map(sc, {"cross": [traj]}, [traj])
    return Planner(config).plan(sc, route_lanes=EGO_ROUTE, cost_map=cm)


def test_by_default_the_ego_on_the_priority_road_drives_on_where_it_yielded_without_it():
    without = _plan(right_of_way=False)
    assert without.decisions["cross"] is Decision.YIELD
    priority = _plan(right_of_way=True)
    assert priority.status is PlanStatus.OPTIMAL
    assert "cross" not in priority.decisions or priority.decisions["cross"] is Decision.IGNORE
    at_4s = round(4.0 / (priority.trajectory.t_s[1] - priority.trajectory.t_s[0]))
    assert priority.trajectory.xy_m[at_4s, 0] > X_J + 5.0  # through the junction by then
    assert without.trajectory.xy_m[at_4s, 0] < priority.trajectory.xy_m[at_4s, 0] - 8.0
    # On the minor road the ego still gives way.
    minor = _plan(right_of_way=True, cross_yields=False)
    assert minor.decisions["cross"] is Decision.YIELD
