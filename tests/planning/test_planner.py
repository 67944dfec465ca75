"""Planning cycles on hand-made scenes: following, nudging, stopping, yielding, fallbacks."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely

from lonplan.errors import ConfigError, MapError, SceneError
from lonplan.geometry import box_corners, boxes_overlap, wrap_angle
from lonplan.map import LaneMap
from lonplan.planning import (
    PLAN_DEFAULT,
    Decision,
    PlanConfig,
    Planner,
    PlanResult,
    PlanStatus,
    RememberedDecision,
    Signal,
    plan,
)
from lonplan.planning.obstacles import StaticActor, first_contact, lateral_bounds
from lonplan.planning.planner import _recalled, _remembered
from lonplan.planning.qp import QPResult, QPStatus
from lonplan.planning.reference_line import ReferenceLine
from lonplan.scene import ActorKind, Scene, Track
from tests.planning.scenes import (
    STEPS,
    cost_map,
    moving,
    road,
    scene,
    single_lane,
    timed,
)
from tests.synthetic import arc, fork_map, lane_from_centerline, straight

EGO_X, EGO_V = 20.0, 10.0
LIM = PLAN_DEFAULT.limits

# What plan_lane_change accepts without comparing: no fallback needed.
ACCEPTABLE = (PlanStatus.OPTIMAL, PlanStatus.OPTIMAL_INACCURATE)


def run(others=(), lane_map=None, probability=1.0, occupancy=True, planner=None, **kw):
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    sc = scene(lane_map or road(), ego, others)
    movers = [timed(t, probability) for t in others if np.linalg.norm(t.velocity_mps[-1]) > 0.5]
    cm = cost_map(sc, {t.actor_id: [t] for t in movers}, movers if occupancy else ())
    result = (planner or Planner()).plan(sc, route_lanes=("R",), cost_map=cm, **kw)
    return sc, movers, result


def assert_sane(result: PlanResult, tol: float = 0.06, jerk_mps3: float | None = None) -> None:
    """Finite, v >= 0, acceleration and jerk within the limits (QP tolerances).

    ``jerk_mps3``: the jerk's magnitude limit, if not the comfort range (emergency stops).
    """
    lo, hi = (
        (LIM.jerk_min_mps3, LIM.jerk_max_mps3) if jerk_mps3 is None else (-jerk_mps3, jerk_mps3)
    )
    tr = result.trajectory
    for name in ("xy_m", "v_mps", "a_mps2", "jerk_mps3", "s_m", "l_m", "kappa", "heading_rad"):
        assert np.isfinite(getattr(tr, name)).all(), name
    assert (tr.v_mps >= 0).all()
    assert (tr.a_mps2[1:] >= LIM.a_min_mps2 - tol).all()
    assert (tr.a_mps2[1:] <= LIM.a_max_mps2 + tol).all()
    assert (tr.jerk_mps3[:-1] >= lo - 10 * tol).all()
    assert (tr.jerk_mps3[:-1] <= hi + 10 * tol).all()
    assert (np.diff(tr.s_m) >= -1e-9).all()


@pytest.mark.parametrize("lead_y", [0.0, 0.4], ids=["centred", "offset"])
def test_follows_a_lead_car_in_its_lane_without_swerving(lead_y):
    lead = moving("lead", EGO_X + 30.0, lead_y, 6.0)
    _, (traj,), result = run([lead])
    assert result.status is PlanStatus.OPTIMAL and result.ok
    assert result.decisions["lead"] is Decision.YIELD
    tr = result.trajectory
    assert np.abs(tr.l_m).max() < 0.3  # the occupancy is soft: no lane change, no swerve
    assert np.abs(result.path.l_m).max() < 0.3
    assert tr.v_mps[-1] < 8.0 and tr.v_mps.max() < EGO_V + 0.1  # slows down behind it
    gap = traj.xy_m[: tr.num_steps, 0] - tr.xy_m[:, 0] - 4.5
    assert gap.min() >= PLAN_DEFAULT.speed.min_gap_m - 0.05
    assert_sane(result)


def test_free_road_cruises_at_the_lane_limit_or_cruise_speed():
    _, _, result = run(lane_map=road(speed_limit_mps=12.0))
    assert result.status is PlanStatus.OPTIMAL and result.ok
    assert result.trajectory.v_mps[-1] == pytest.approx(12.0, abs=0.3)
    _, _, result = run()
    assert result.trajectory.v_mps[-1] == pytest.approx(PLAN_DEFAULT.speed.v_cruise_mps, abs=0.3)


def test_nudges_around_a_stopped_car_on_the_lane_edge():
    parked = moving("parked", 70.0, -1.3, 0.0)  # spans y in [-2.25, -0.35]
    _, _, result = run([parked])
    assert result.status is PlanStatus.OPTIMAL and result.ok
    assert result.decisions["parked"] is Decision.NUDGE_LEFT
    path = result.path
    near = np.abs(path.xy_m[:, 0] - 70.0) < 2.25 + 2.25  # the ego overlaps the car in x
    need = -0.35 + 0.95 + PLAN_DEFAULT.path.lateral_margin_m
    assert (path.l_m[near] >= need - 1e-3).all()
    assert (path.l_m >= path.lower_m - 1e-3).all() and (path.l_m <= path.upper_m + 1e-3).all()
    # The ego's boxes along the trajectory clear the parked car by the margin.
    tr = result.trajectory
    car = shapely.Polygon(box_corners(np.array([[70.0, -1.3]]), np.zeros(1), 4.5, 1.9)[0])
    ego = [shapely.Polygon(c) for c in box_corners(tr.xy_m, tr.heading_rad, 4.5, 1.9)]
    assert min(car.distance(e) for e in ego) >= PLAN_DEFAULT.path.lateral_margin_m - 0.05
    # It comes back to its lane afterwards and keeps its speed.
    assert abs(path.l_m[-1]) < 0.1 and result.trajectory.v_mps.min() > 9.0
    assert_sane(result)


@pytest.mark.parametrize(
    "v, kind, kept",
    [
        (0.7, ActorKind.CYCLIST, True),
        (1.2, ActorKind.CYCLIST, False),
        (0.7, ActorKind.VEHICLE, False),
    ],
    ids=["creeping", "riding", "car-pulling-out"],
)
def test_a_non_vehicle_the_last_plan_took_as_static_stays_static_until_it_is_fast(v, kind, kept):
    """Hysteresis of what is static: a cyclist creeping at 0.7 m/s on the lane edge is a
    moving actor to a fresh planner, but stays an actor to pass (NUDGE_LEFT) after a recent
    plan that took it as static, up to ``static_release_mps``; a car starting off there
    is pulling out, and moving at once."""
    pc = PLAN_DEFAULT.path
    assert pc.static_speed_mps < 0.7 < pc.static_release_mps < 1.2
    size = (1.8, 0.7) if kind is ActorKind.CYCLIST else (4.5, 1.9)
    actor = moving("cyc", 70.0, -1.3, v, kind=kind, size=size)
    planner = Planner()
    _, _, fresh = run([actor], planner=planner)
    assert "cyc" not in fresh.static_ids and fresh.decisions.get("cyc") is not Decision.NUDGE_LEFT
    was_static = frozenset({"cyc"})
    planner.previous = dataclasses.replace(fresh, time_s=fresh.time_s - 0.2, static_ids=was_static)
    _, _, again = run([actor], planner=planner)
    assert ("cyc" in again.static_ids) is kept
    assert (again.decisions.get("cyc") is Decision.NUDGE_LEFT) is kept
    assert_sane(again)
    # A stale plan (or another SDV's) holds nothing over.
    stale = fresh.time_s - PLAN_DEFAULT.previous_plan_max_age_s - 0.1
    planner.previous = dataclasses.replace(fresh, time_s=stale, static_ids=was_static)
    _, _, later = run([actor], planner=planner)
    assert "cyc" not in later.static_ids
    with pytest.raises(ConfigError, match="static_release_mps"):
        dataclasses.replace(pc, static_release_mps=0.4)


def test_stopped_car_leaving_no_room_is_a_stop_fence():
    parked = moving("parked", 70.0, -1.3, 0.0)
    _, _, result = run([parked], lane_map=single_lane())
    assert result.decisions["parked"] is Decision.STOP
    assert result.status is PlanStatus.OPTIMAL and result.ok
    front = result.trajectory.xy_m[:, 0] + 2.25
    assert front.max() <= 70.0 - 2.25 - PLAN_DEFAULT.speed.stop_gap_m + 0.05
    assert np.abs(result.path.l_m).max() < 0.05  # no lateral bound from it
    assert_sane(result)


def test_an_ego_at_rest_past_its_stop_fence_holds():
    # At rest 0.5 m inside the 3 m stop gap of a parked car: the fence lies behind the
    # bumper, out of any reach. The plan is the hold, not a stop fallback every cycle.
    ego = moving("ego", EGO_X, 0.0, 0.0)
    parked = moving("parked", EGO_X + 4.5 + PLAN_DEFAULT.speed.stop_gap_m - 0.5, -1.3, 0.0)
    sc = scene(single_lane(), ego, [parked])
    result = Planner().plan(sc, route_lanes=("R",), cost_map=cost_map(sc))
    assert result.status is PlanStatus.OPTIMAL, result.fallback_reason
    assert result.decisions["parked"] is Decision.STOP
    assert result.iterations[1] == 0  # no speed QP: its single feasible point is the hold
    # where the ego already is stays reported: inside the gap, past the fence
    assert not result.ok and "hard upper s-bound by 0.50 m" in result.violations[0]
    np.testing.assert_allclose(result.trajectory.v_mps, 0.0, atol=1e-9)
    assert np.ptp(result.trajectory.s_m) < 1e-6


def test_an_ego_creeping_inside_the_stop_gap_stops_gently_a_little_nearer():
    # Handed over 2.84 m behind a car standing in its lane (at a red light), creeping up
    # at 1.85 m/s and braking at 1.57 m/s^2 (random episode 0): the full 3 m gap is out
    # of every reach. Before the gap shrank, every cycle was an emergency stop (6 m/s^2
    # at 15 m/s^3) that still passed the fence; now it stops at 2.8 m/s^2, 2.1 m behind.
    v0, a0, gap0 = 1.85, -1.57, 2.84
    t = (np.arange(STEPS) - (STEPS - 1)) * 0.1
    ego = moving("ego", EGO_X, 0.0, v0)
    ego = dataclasses.replace(ego, velocity_mps=np.stack([v0 + a0 * t, np.zeros(STEPS)], axis=1))
    parked = moving("parked", EGO_X + 4.5 + gap0, 0.0, 0.0)
    sc = scene(single_lane(), ego, [parked])
    result = Planner().plan(sc, route_lanes=("R",), cost_map=cost_map(sc))
    assert result.status in ACCEPTABLE and result.ok, result.fallback_reason
    assert result.decisions["parked"] is Decision.STOP
    tr = result.trajectory
    gap = EGO_X + gap0 - tr.xy_m[:, 0]  # bumper to bumper
    assert PLAN_DEFAULT.speed.stop_gap_min_m <= gap.min() < PLAN_DEFAULT.speed.stop_gap_m
    assert tr.v_mps[-1] < 0.05
    assert tr.a_mps2.min() >= -LIM.stop_decel_mps2 - 0.1  # a comfortable stop
    assert_sane(result)


def test_queued_car_straddling_the_lane_is_followed_not_passed():
    queued = moving("queued", 80.0, 0.1, 0.0)  # on the lane's centre, the neighbour free
    _, _, result = run([queued])
    assert result.decisions["queued"] is Decision.STOP
    assert np.abs(result.path.l_m).max() < 0.05 and result.ok


def test_obstacle_across_the_road_too_close_gives_an_emergency_stop():
    wall = moving("wall", EGO_X + 14.0, 1.8, 0.0, kind=ActorKind.STATIC, size=(1.0, 9.0))
    _, _, result = run([wall])
    assert result.status is PlanStatus.FALLBACK_STOP
    assert result.decisions["wall"] is Decision.STOP
    reason = result.fallback_reason or ""
    assert f"emergency stop at {LIM.emergency_decel_mps2:.1f} m/s^2, jerk" in reason
    tr = result.trajectory
    # Too close even for the emergency deceleration at the comfort jerk: it brakes at once.
    assert_sane(result, tol=1e-6, jerk_mps3=LIM.emergency_jerk_mps3)
    assert tr.jerk_mps3.min() < LIM.jerk_min_mps3 - 1.0
    assert tr.v_mps[-1] == 0.0 and tr.a_mps2[-1] == 0.0
    assert (tr.a_mps2 >= -LIM.emergency_decel_mps2 - 1e-9).all()
    # It cannot stop before the stop line: the result says so instead of hiding it.
    assert not result.ok and "hard upper s-bound" in result.violations[0]


def test_obstacle_across_the_road_far_ahead_is_stopped_for_smoothly():
    wall = moving("wall", EGO_X + 70.0, 1.8, 0.0, kind=ActorKind.STATIC, size=(1.0, 9.0))
    _, _, result = run([wall])
    assert result.status is PlanStatus.OPTIMAL and result.ok
    tr = result.trajectory
    assert tr.xy_m[-1, 0] + 2.25 <= EGO_X + 69.5 - PLAN_DEFAULT.speed.stop_gap_m + 0.05
    assert tr.a_mps2.min() > -LIM.stop_decel_mps2  # a gentle stop
    assert_sane(result)


def signalled_road() -> LaneMap:
    """Lane A (x 0..60) ends at a signal's stop line; B (x 60..400) goes on."""
    return LaneMap(
        [
            lane_from_centerline("A", straight(0, 60, 0.0, n=7), successors=("B",)),
            lane_from_centerline("B", straight(60, 400, 0.0, n=35), predecessors=("A",)),
        ],
        map_id="signal",
    )


@pytest.mark.parametrize(
    ("ego_x", "ego_v", "ego_a", "signal", "stops"),
    [
        (20.0, 10.0, 0.0, Signal.YELLOW, True),
        (50.0, 0.0, 0.0, Signal.YELLOW, True),
        (43.75, 7.0, 0.0, Signal.YELLOW, True),
        (43.75, 7.0, 2.0, Signal.YELLOW, False),
        (37.75, 10.0, 0.0, Signal.YELLOW, False),
        (37.75, 10.0, 0.0, Signal.RED, True),
        (48.0, 10.0, 0.0, Signal.RED, False),
        (61.0, 10.0, 0.0, Signal.RED, False),
    ],
    ids=["far", "at rest", "steady", "accelerating", "yellow", "red", "too late", "past"],
)
def test_a_signal_is_a_stop_fence_while_the_ego_can_still_stop(ego_x, ego_v, ego_a, signal, stops):
    # 11 m from the front to the stop gap at 7 m/s: a jerk-limited stop at 3 m/s^2 needs
    # 10.7 m from a steady speed, but some 16 m from 2 m/s^2 of acceleration (the jerk
    # limit takes 1.25 s to turn it into braking): too late at a yellow. 17 m at 10 m/s:
    # a yellow needs 20 m, a red is stopped for at up to 6 m/s^2 (15 m).
    ego = moving("ego", ego_x, 0.0, ego_v)
    t = (np.arange(STEPS) - (STEPS - 1)) * 0.1
    ego = dataclasses.replace(
        ego, velocity_mps=np.stack([ego_v + ego_a * t, np.zeros(STEPS)], axis=1)
    )
    sc = scene(signalled_road(), ego)
    result = Planner().plan(
        sc, route_lanes=("A", "B"), cost_map=cost_map(sc), stop_lanes={"A": signal}
    )
    front = result.trajectory.xy_m[:, 0] + 2.25
    if stops:  # the front stops the stop gap before the line
        if signal is Signal.YELLOW:  # and within comfort
            assert front.max() <= 60.0 - PLAN_DEFAULT.speed.stop_gap_m + 0.05
            assert result.status in ACCEPTABLE and result.ok, result.fallback_reason
            assert result.trajectory.a_mps2.min() >= LIM.a_comfort_min_mps2
        else:  # a red seen late: the gap shrinks rather than the ego braking for all of it
            assert front.max() <= 60.0 - PLAN_DEFAULT.speed.stop_gap_min_m + 0.05
            assert front.max() > 60.0 - PLAN_DEFAULT.speed.stop_gap_m + 0.5
            assert result.status in ACCEPTABLE and result.ok, result.fallback_reason
            assert result.trajectory.a_mps2.min() >= LIM.a_comfort_min_mps2 - 1e-3
    else:  # too late to stop: it drives on
        assert front.max() > 70.0
    assert_sane(result)
    free = Planner().plan(
        sc, route_lanes=("A", "B"), cost_map=cost_map(sc), stop_lanes={"Z": Signal.RED}
    )
    assert free.trajectory.xy_m[-1, 0] + 2.25 > 70.0  # a lane off the route: no stop


def test_an_ego_creeping_up_to_a_red_light_stops_instead_of_creeping_on():
    # Random episode 2 (CV): 3.3 m before a red light's line at 0.5 m/s, braking gently.
    # Each cycle moves the ego 0.2 s along its plan. When a shrunk stop gap left room
    # beyond the comfortable stop, the ego took it, sped up from 0.2 to 3 m/s and came too
    # near the line to stop for it (the line was dropped as too late): it ran the red.
    x, v, a = 60.0 - 2.25 - 3.3, 0.5, -0.4
    t = (np.arange(STEPS) - (STEPS - 1)) * 0.1
    for _ in range(15):
        ego = moving("ego", x, 0.0, v)
        history = np.maximum(v + a * t, 0.0)
        ego = dataclasses.replace(ego, velocity_mps=np.stack([history, np.zeros(STEPS)], axis=1))
        sc = scene(signalled_road(), ego)
        result = Planner().plan(
            sc, route_lanes=("A", "B"), cost_map=cost_map(sc), stop_lanes={"A": Signal.RED}
        )
        assert result.status in ACCEPTABLE, result.fallback_reason
        front = result.trajectory.xy_m[:, 0] + 2.25
        assert front.max() <= 60.0 - PLAN_DEFAULT.speed.stop_gap_min_m + 0.05
        tr = result.trajectory
        x, v, a = float(tr.xy_m[2, 0]), float(tr.v_mps[2]), float(tr.a_mps2[2])
        assert v <= 0.55  # it never speeds up
    assert v < 0.05
    assert x + 2.25 <= 60.0 - PLAN_DEFAULT.speed.stop_gap_m + 0.5


def crossing(x: float, arrive_s: float, v: float = 10.0) -> Track:
    """A car heading north across the road, its center at y = 0 after ``arrive_s``."""
    return moving("cross", x, -v * arrive_s, v, heading=np.pi / 2)


def test_yields_to_a_crossing_car_it_would_meet():
    _, (traj,), result = run([crossing(EGO_X + 40.0, 3.0)], lane_map=single_lane())
    assert result.decisions["cross"] is Decision.YIELD
    assert result.status is PlanStatus.OPTIMAL and result.ok
    tr = result.trajectory
    # While the crossing car is on the road, the ego's front stays before its side.
    on_road = np.abs(traj.xy_m[: tr.num_steps, 1]) < 1.8 + 2.25 + 1.0
    front = tr.xy_m[:, 0] + 2.25
    assert (front[on_road] <= EGO_X + 40.0 - 0.95 - PLAN_DEFAULT.speed.min_gap_m + 0.05).all()
    assert_sane(result)


def test_a_yield_or_overtake_is_remembered_for_a_while():
    """The yield / overtake test's hysteresis (lonplan.planning.st) needs each footprint's
    last YIELD or OVERTAKE at its conflict point: for ``decision_memory_s``, of the same
    scene's SDV only."""
    planner = Planner()
    sc, _, first = run([crossing(EGO_X + 40.0, 3.0)], lane_map=single_lane(), planner=planner)
    now = first.time_s
    (entry,) = first.decision_memory
    assert (entry.actor_id, entry.decision, entry.time_s) == ("cross", Decision.YIELD, now)
    # where the car crosses the ego's lane (its width 1.9 m and the ego's corridor)
    assert abs(entry.conflict_xy[0] - (EGO_X + 40.0)) < 1.5 and abs(entry.conflict_xy[1]) < 0.1
    young = dataclasses.replace(entry, time_s=now - 0.9)
    old = dataclasses.replace(entry, actor_id="old", time_s=now - 1.1)
    planner.previous = dataclasses.replace(first, time_s=now - 0.2, decision_memory=(young, old))
    assert planner._decision_memory(sc, first.t_index) == (young,)
    planner.previous = dataclasses.replace(planner.previous, sdv_id="another")
    assert planner._decision_memory(sc, first.t_index) == ()


def test_each_footprint_recalls_the_decision_at_its_conflict_point():
    """An actor's paths meet the ego's path at different places: each footprint recalls
    its actor's entry nearest to its own conflict point (within decision_match_m), never
    another actor's. In episode 26 of the spider closed loop a yield to one of car 150's
    paths, recalled for its other two, turned the most likely one, overtaken a cycle
    before, into a yield that no braking met (the speed QP was relaxed)."""
    yield_, overtake, ignore = Decision.YIELD, Decision.OVERTAKE, Decision.IGNORE
    memory = (
        RememberedDecision("car", yield_, 1.0, (10.0, 0.0)),
        RememberedDecision("car", overtake, 1.0, (20.0, 0.0)),
        RememberedDecision("gone", overtake, 1.0, (5.0, 0.0)),
    )
    points = {
        ("car", 0): (19.0, 1.0),  # its overtaken path, renumbered
        ("car", 1): (13.5, 0.0),  # its yielded path, the conflict point moved 3.5 m
        ("car", 2): (50.0, 0.0),  # a new path
        ("new", 0): (10.0, 0.0),  # another actor at the yield's point
    }
    radius = PLAN_DEFAULT.speed.decision_match_m
    recalled = _recalled(memory, points, radius)
    assert recalled == {("car", 0): 1, ("car", 1): 0}
    assert _recalled(memory, {("car", 0): (14.5, 0.0)}, radius) == {}  # 4.5 m from both
    # decided otherwise, forgotten; recalled by none (the footprint missed the path this
    # cycle), kept; decided YIELD or OVERTAKE, remembered now at its point
    decided = {
        ("car", 0): ignore,
        ("car", 1): yield_,
        ("car", 2): overtake,
        ("new", 0): Decision.ALONGSIDE,
    }
    assert _remembered(memory, recalled, decided, points, 1.2) == (
        RememberedDecision("gone", overtake, 1.0, (5.0, 0.0)),
        RememberedDecision("car", yield_, 1.2, (13.5, 0.0)),
        RememberedDecision("car", overtake, 1.2, (50.0, 0.0)),
    )


def test_passes_before_a_crossing_car_that_comes_late():
    _, _, result = run([crossing(EGO_X + 20.0, 5.0)], lane_map=single_lane())
    assert result.decisions["cross"] is Decision.OVERTAKE
    assert result.status is PlanStatus.OPTIMAL and result.ok
    assert result.trajectory.v_mps.min() > 9.0
    assert_sane(result)


def test_a_crossing_car_behind_where_the_ego_stops_for_a_fence_changes_nothing():
    """The decisions compare a footprint with the ego's free profile, which stops at the
    fences: the car crossing 20 m ahead in 3 s passes behind the ego braking for the wall
    at 50 m. Against a free profile that drove through the wall it was an overtake, and
    the ego kept its speed to pass it, then braked harder for the wall."""
    wall = moving("wall", EGO_X + 50.0, 1.8, 0.0, kind=ActorKind.STATIC, size=(1.0, 9.0))
    _, _, alone = run([wall], lane_map=single_lane())
    _, _, result = run([wall, crossing(EGO_X + 20.0, 3.0)], lane_map=single_lane())
    assert result.decisions["wall"] is Decision.STOP
    assert result.decisions.get("cross", Decision.IGNORE) is Decision.IGNORE
    assert result.status is PlanStatus.OPTIMAL and result.ok
    np.testing.assert_allclose(result.trajectory.s_m, alone.trajectory.s_m, atol=0.05)
    assert result.trajectory.v_mps.max() <= EGO_V + 0.01
    assert_sane(result)


def test_a_car_catching_up_from_behind_is_left_to_yield_while_the_ego_follows_its_lead():
    """Passing first is the follower's decision until the lead makes the ego slow down; the
    follower then first appears behind the ego however hard it brakes, so it is ignored,
    not yielded to (that would ask the ego to stay behind it: an emergency stop)."""
    lead = moving("lead", EGO_X + 30.0, 0.0, 4.0)
    follower = moving("follower", EGO_X - 20.0, 0.0, 10.0)
    _, _, result = run([lead, follower], lane_map=single_lane())
    assert result.decisions["lead"] is Decision.YIELD
    assert result.decisions.get("follower", Decision.IGNORE) is Decision.IGNORE
    assert result.status is PlanStatus.OPTIMAL and result.ok
    tr = result.trajectory
    # It brakes for the lead within comfort, not to a stop.
    assert tr.a_mps2.min() >= LIM.a_comfort_min_mps2 - 0.05
    assert tr.v_mps[-1] > 2.0
    assert_sane(result)


def test_unlikely_crossing_car_is_a_soft_constraint():
    _, _, hard = run([crossing(EGO_X + 40.0, 3.0)], lane_map=single_lane())
    _, _, soft = run([crossing(EGO_X + 40.0, 3.0)], lane_map=single_lane(), probability=0.05)
    assert soft.status is PlanStatus.OPTIMAL and soft.ok
    # The unlikely car slows the ego less than the certain one.
    assert soft.trajectory.s_m[40] > hard.trajectory.s_m[40] + 0.5


def _failed(n: int) -> QPResult:
    return QPResult(QPStatus.FAILED, np.zeros(n), np.zeros(1), float("nan"), 0, 0.0, "forced")


def test_path_qp_failure_falls_back_to_the_reference():
    planner = Planner()
    planner.path_qp.solve = lambda data, warm=None, max_iter=None: _failed(3 * data.num_knots)  # type: ignore[method-assign]
    _, _, result = run(planner=planner)
    assert result.status is PlanStatus.FALLBACK_REFERENCE and result.ok
    assert np.abs(result.trajectory.l_m).max() < 1e-9


def test_path_fallback_starts_where_and_as_the_ego_points():
    planner = Planner()
    planner.path_qp.solve = lambda data, warm=None, max_iter=None: _failed(3 * data.num_knots)  # type: ignore[method-assign]
    ego = moving("ego", EGO_X, 0.4, EGO_V, heading=0.1)
    sc = scene(road(), ego)
    result = planner.plan(sc, route_lanes=("R",), cost_map=cost_map(sc))
    assert result.status is PlanStatus.FALLBACK_REFERENCE and result.ok
    path = result.path
    assert path.l_m[0] == pytest.approx(0.4, abs=1e-6)
    assert path.heading_rad[0] == pytest.approx(0.1, abs=1e-3)
    # back on the reference, within the comfortable lateral acceleration
    assert abs(path.l_m[-1]) < 1e-9
    a_lat = np.abs(path.kappa) * EGO_V**2
    assert a_lat.max() <= LIM.a_lat_comfort_mps2 + 0.05


def test_path_fallback_turns_out_of_a_large_heading_error_within_a_bounded_swerve():
    planner = Planner()
    planner.path_qp.solve = lambda data, warm=None, max_iter=None: _failed(3 * data.num_knots)  # type: ignore[method-assign]
    ego = moving("ego", EGO_X, 0.4, EGO_V, heading=0.8)
    sc = scene(road(), ego)
    path = planner.plan(sc, route_lanes=("R",), cost_map=cost_map(sc)).path
    # it does not drive on along the error (0.8 rad would leave the road within 10 m)
    assert path.l_m.max() <= 0.4 + 1.0 + 1e-6
    assert 0.0 < path.heading_rad[0] < 0.8
    assert (np.abs(path.kappa) * EGO_V**2).max() <= LIM.a_lat_comfort_mps2 + 0.05


def test_path_fallback_that_would_hit_a_static_car_stops_before_it():
    planner = Planner()
    planner.path_qp.solve = lambda data, warm=None, max_iter=None: _failed(3 * data.num_knots)  # type: ignore[method-assign]
    parked = moving("parked", 70.0, -1.3, 0.0)
    _, _, result = run([parked], planner=planner)
    assert result.status is PlanStatus.FALLBACK_REFERENCE
    assert "stopping before it" in (result.fallback_reason or "")
    assert result.trajectory.xy_m[-1, 0] + 2.25 < 70.0 - 2.25 and result.ok


def test_speed_qp_failure_reuses_the_previous_plan_then_stops():
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    sc = scene(road(), ego)
    cm = cost_map(sc)
    planner = Planner()
    first = planner.plan(sc, t_index=STEPS - 2, route_lanes=("R",), cost_map=cm)
    assert first.status is PlanStatus.OPTIMAL
    planner.speed_qp.solve = lambda data, warm=None, max_iter=None: _failed(5 * data.num_steps)  # type: ignore[method-assign]
    second = planner.plan(sc, t_index=STEPS - 1, route_lanes=("R",), cost_map=cm)
    assert second.status is PlanStatus.FALLBACK_PREVIOUS and second.ok
    # The previous profile 0.1 s on (its first sample is the ego's measured speed).
    np.testing.assert_allclose(
        second.trajectory.v_mps[1:70], first.trajectory.v_mps[2:71], atol=1e-6
    )
    planner.reset()
    third = planner.plan(sc, t_index=STEPS - 1, route_lanes=("R",), cost_map=cm)
    assert third.status is PlanStatus.FALLBACK_STOP and third.ok
    assert third.trajectory.v_mps[-1] == 0.0
    assert_sane(third, tol=1e-6)


def test_warm_cycles_reuse_the_workspace():
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    lead = moving("lead", EGO_X + 30.0, 0.0, 6.0)
    sc = scene(road(), ego, [lead])
    cm = cost_map(sc, {"lead": [timed(lead)]}, [timed(lead)])
    planner = Planner()
    cold = planner.plan(sc, route_lanes=("R",), cost_map=cm)
    warm = planner.plan(sc, route_lanes=("R",), cost_map=cm)
    assert warm.iterations[1] < cold.iterations[1]
    np.testing.assert_allclose(warm.trajectory.s_m, cold.trajectory.s_m, atol=0.05)


def test_random_scenes_respect_bounds_and_limits():
    """Seeded random static and moving actors: every plan is sane; bounds hold unless reported."""
    rng = np.random.default_rng(0)
    planner = Planner()
    for i in range(8):
        others = []
        for k in range(int(rng.integers(1, 4))):
            x = EGO_X + rng.uniform(15.0, 110.0)
            y = rng.choice([-1.4, 0.0, 1.4, 3.6, 5.0])
            v = 0.0 if rng.random() < 0.4 else rng.uniform(2.0, 14.0)
            others.append(moving(f"a{i}_{k}", x, y, v))
        _, _, result = run(others, planner=planner, probability=float(rng.uniform(0.1, 1.0)))
        assert_sane(result, tol=1e-6 if result.status is PlanStatus.FALLBACK_STOP else 0.06)
        if result.status is not PlanStatus.FALLBACK_STOP:
            assert result.ok, (i, result.status, result.violations)
        p = result.path
        reached = p.arc_m <= result.trajectory.s_m[-1]
        inside = (p.l_m >= p.lower_m - 0.01) & (p.l_m <= p.upper_m + 0.01)
        assert inside[reached].all() or not result.ok


def test_plan_on_a_log_reads_the_route_and_slows_for_the_curve():
    m = fork_map()
    c = m.lane("C").stations_xy_m
    approach = np.stack([np.linspace(20, 50, 31), np.zeros(31)], axis=1)
    pts = np.vstack([approach, c[1:40]])
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    t = np.arange(0, s[-1] / 8.0, 0.1)
    xy = np.stack([np.interp(t * 8.0, s, pts[:, k]) for k in range(2)], axis=1)
    from tests.synthetic import track_along

    sc = Scene("log", m, t, {"sdv": track_along("sdv", xy)}, sdv_id="sdv")
    result = plan(sc, t_index=10, cost_map=cost_map(sc), planner=Planner())
    assert result.route_lanes == ("A", "C")
    assert result.status is PlanStatus.OPTIMAL and result.ok
    tr = result.trajectory
    lat = tr.v_mps**2 * np.abs(tr.kappa)
    assert lat.max() <= LIM.a_lat_max_mps2 + 0.1
    assert lat.max() <= LIM.a_lat_comfort_mps2 + 0.3  # the reference keeps to comfort


def test_plan_builds_the_cost_map_when_none_is_given():
    lead = moving("lead", EGO_X + 30.0, 0.0, 6.0)
    sc = scene(road(), moving("ego", EGO_X, 0.0, EGO_V), [lead])
    result = plan(sc, predictor="cv", route_lanes=("R",), planner=Planner())
    assert result.status is PlanStatus.OPTIMAL and result.decisions["lead"] is Decision.YIELD


def test_bad_inputs_raise_typed_errors():
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    sc = scene(road(), ego)
    cm = cost_map(sc)
    planner = Planner()
    with pytest.raises(MapError, match="empty"):
        planner.plan(sc, route_lanes=(), cost_map=cm)
    with pytest.raises(MapError, match="not a successor"):
        planner.plan(sc, route_lanes=("R", "L"), cost_map=cm)
    with pytest.raises(MapError, match="string"):
        planner.plan(sc, route_lanes="R", cost_map=cm)
    with pytest.raises(SceneError, match="no SDV"):
        planner.plan(
            Scene("x", sc.map, sc.timestamps_s, sc.tracks), route_lanes=("R",), cost_map=cm
        )
    hidden = Track(
        "ego", ActorKind.VEHICLE, ego.xy_m, ego.heading_rad, ego.velocity_mps,
        np.r_[np.ones(STEPS - 1, bool), False], 4.5, 1.9,
    )  # fmt: skip
    with pytest.raises(SceneError, match="not observed"):
        planner.plan(scene(road(), hidden), t_index=STEPS - 1, route_lanes=("R",), cost_map=cm)
    far = scene(road(), moving("ego", EGO_X, 30.0, EGO_V))
    with pytest.raises(SceneError, match="from its route"):
        planner.plan(far, route_lanes=("R",), cost_map=cm)
    xy = ego.xy_m.copy()
    xy[-1, 0] = np.nan
    with pytest.raises(SceneError, match="NaN"):  # a NaN state never reaches the planner
        Track("ego", ActorKind.VEHICLE, xy, ego.heading_rad, ego.velocity_mps, ego.valid, 4.5, 1.9)
    with pytest.raises(ConfigError, match="config differs"):
        plan(sc, config=PlanConfig(name="other"), route_lanes=("R",), cost_map=cm, planner=planner)
    with pytest.raises(ConfigError, match="p_hard"):
        PlanConfig(speed=PLAN_DEFAULT.speed.__class__(p_hard=0.0))


def test_iterates_at_the_iteration_cap_are_checked_before_use():
    from lonplan.planning import SolverConfig

    lead = moving("lead", EGO_X + 30.0, 0.0, 6.0)
    for cap in (3, 60):
        config = PlanConfig(speed_solver=SolverConfig(rho=0.1, scaling=10, max_iter=cap))
        _, _, result = run([lead], planner=Planner(config))
        assert result.status is not PlanStatus.OPTIMAL
        assert_sane(result, tol=1e-6 if result.status is PlanStatus.FALLBACK_STOP else 0.06)
        if result.status is PlanStatus.OPTIMAL_INACCURATE:
            assert result.ok and "iteration cap" in (result.fallback_reason or "")


def test_a_cycle_keeps_to_its_qp_iteration_budget():
    lead = moving("lead", EGO_X + 30.0, 0.0, 6.0)
    config = PlanConfig(path_iterations_per_cycle=50, qp_iterations_per_cycle=150)
    planner = Planner(config)
    run([lead], planner=planner)  # a cold start may use the path solver's own cap
    _, _, warm = run([lead], planner=planner)
    path_iters, speed_iters = warm.iterations
    assert path_iters <= 50 and path_iters + speed_iters <= 150
    assert warm.ok and warm.trajectory.num_steps > 0


def test_a_spent_qp_budget_moves_the_chain_on_to_the_previous_plan():
    lead = moving("lead", EGO_X + 30.0, 0.0, 6.0)
    planner = Planner()
    run([lead], planner=planner, t_index=STEPS - 2)
    # the same QPs (default knots and steps), the next cycle on a budget the path spends
    planner.config = PlanConfig(path_iterations_per_cycle=25, qp_iterations_per_cycle=26)
    _, _, result = run([lead], planner=planner, t_index=STEPS - 1)
    assert result.status is PlanStatus.FALLBACK_PREVIOUS and result.ok
    assert "budget of the cycle spent" in (result.fallback_reason or "")
    assert result.iterations[1] == 0  # no speed QP was solved
    assert_sane(result)


def test_a_cycle_without_a_previous_plan_gets_the_cold_budget():
    # On a budget that the path QPs spend, the first cycle still plans (its speed QP starts
    # cold and gets qp_iterations_cold_cycle); the next moves on to the previous plan.
    lead = moving("lead", EGO_X + 30.0, 0.0, 6.0)
    planner = Planner(PlanConfig(path_iterations_per_cycle=25, qp_iterations_per_cycle=26))
    _, _, first = run([lead], planner=planner, t_index=STEPS - 2)
    assert first.status is PlanStatus.OPTIMAL and first.iterations[1] > 0
    _, _, second = run([lead], planner=planner, t_index=STEPS - 1)
    assert second.status is PlanStatus.FALLBACK_PREVIOUS
    assert "budget of the cycle spent" in (second.fallback_reason or "")
    with pytest.raises(ConfigError, match="qp_iterations_cold_cycle"):
        PlanConfig(qp_iterations_cold_cycle=599)


def test_an_ego_outside_its_corridor_at_speed_steers_back_with_the_qp():
    # 2.5 m left of a single lane's corridor at 12 m/s: the bounds fade over 3 s of
    # driving (36 m), within the curvature limits; a 10 m fade would be infeasible.
    ego = moving("ego", EGO_X, 1.8 + 2.5, 12.0)
    sc = scene(single_lane(), ego)
    result = Planner().plan(sc, route_lanes=("R",), cost_map=cost_map(sc, {}, ()))
    assert result.status is PlanStatus.OPTIMAL, result.fallback_reason
    tr = result.trajectory
    assert tr.l_m[-1] == pytest.approx(0.0, abs=0.3)
    assert_sane(result)


def test_consecutive_cycles_continue_the_path_curvature():
    # The ego 1 m right of its lane: the first plan steers back (l'' != 0 at once); a cycle
    # 0.2 s later starts from that plan's curvature where the ego is, not from scratch.
    planner = Planner()
    ego = moving("ego", EGO_X, -1.0, EGO_V)
    sc = scene(single_lane(), ego)
    first = planner.plan(sc, route_lanes=("R",), cost_map=cost_map(sc, {}, ()))
    tr = first.trajectory
    k = 2  # 0.2 s later, the ego where the first plan put it
    moved = moving("ego", float(tr.xy_m[k, 0]), float(tr.xy_m[k, 1]), float(tr.v_mps[k]))
    moved = Track(
        track_id="ego",
        kind=moved.kind,
        xy_m=moved.xy_m,
        heading_rad=np.full(STEPS, tr.heading_rad[k]),
        velocity_mps=moved.velocity_mps,
        valid=moved.valid,
        length_m=moved.length_m,
        width_m=moved.width_m,
    )
    later = Scene(
        scene_id=sc.scene_id,
        map=sc.map,
        timestamps_s=sc.timestamps_s + 0.2,
        tracks={"ego": moved},
        sdv_id="ego",
    )
    second = planner.plan(later, route_lanes=("R",), cost_map=cost_map(later, {}, ()))
    near = int(np.argmin(np.linalg.norm(first.path.xy_m - moved.xy_m[-1], axis=1)))
    assert abs(first.path.kappa[near]) > 1e-3
    assert second.path.kappa[0] == pytest.approx(first.path.kappa[near], abs=1e-4)
    fresh = Planner().plan(later, route_lanes=("R",), cost_map=cost_map(later, {}, ()))
    assert abs(fresh.path.kappa[0] - first.path.kappa[near]) > abs(
        second.path.kappa[0] - first.path.kappa[near]
    )


@pytest.mark.parametrize("behind_m, v", [(2.0, 11.0), (8.0, 20.0)], ids=["alongside", "closing"])
def test_a_lane_change_into_a_car_on_the_target_lane_waits_on_the_own_lane(behind_m, v):
    # The route goes on from lane L only (a lane change now); a car comes up L beside the
    # ego. Changing now needs the relaxed speed QP (it breaks the car's hard bounds);
    # keeping lane R, which ends at x = 100 m (a stop fence there), needs no fallback.
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    car = moving("car", EGO_X - behind_m, 3.6, v)
    sc = scene(road(100.0), ego, [car])
    movers = [timed(car)]
    cm = cost_map(sc, {"car": movers}, movers)
    alone = Planner().plan(sc, route_lanes=("L",), cost_map=cm)
    assert alone.status is PlanStatus.RELAXED and alone.violations
    result, changes = Planner().plan_lane_change(sc, None, ("L",), ("R",), cm)
    assert not changes
    assert result.status in ACCEPTABLE and not result.violations
    assert_sane(result)
    tr = result.trajectory
    assert np.abs(tr.xy_m[:, 1]).max() < 0.3  # stays on R
    assert tr.xy_m[-1, 0] + ego.length_m / 2 <= 100.0  # short of R's end


def test_a_lane_change_decides_the_target_lanes_traffic_as_a_cut_in(monkeypatch):
    # The ego 3.6 m off lane L (a lane change, its centre still on R) cuts into L's traffic: the
    # speed bounds are told so, and not on its own lane R (see st's from-behind rule).
    import lonplan.planning.planner as planner_module

    seen: list[bool] = []
    original = planner_module.speed_bounds

    def spy(*args, **kwargs):
        seen.append(kwargs["cuts_in"])
        return original(*args, **kwargs)

    monkeypatch.setattr(planner_module, "speed_bounds", spy)
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    car = moving("car", EGO_X - 2.8, 3.6, EGO_V - 1.2)
    sc = scene(road(100.0), ego, [car])
    movers = [timed(car)]
    cm = cost_map(sc, {"car": movers}, movers)
    Planner().plan(sc, route_lanes=("L",), cost_map=cm)
    Planner().plan(sc, route_lanes=("R",), cost_map=cm)
    assert seen == [True, False]


def test_a_lane_change_into_a_slower_car_just_ahead_stops_at_the_own_lanes_end_instead():
    # Grid episode 68 (the oracle's run): the ego, at 16 m/s on lane R, which ends 30 m on,
    # must change to L, where a car drives at 10 m/s just ahead of it. Yielding to it needs
    # more braking than the limits give, so changing lanes takes the relaxed speed QP,
    # which passes 6 m into the car's hard bound; keeping R needs an emergency stop at its
    # end. Both are fallbacks, the stop the deeper one by status, but it runs into nobody.
    ego = moving("ego", EGO_X, 0.0, 16.0)
    car = moving("car", EGO_X + 7.0, 3.6, 10.0)
    sc = scene(road(50.0), ego, [car])
    movers = [timed(car)]
    cm = cost_map(sc, {"car": movers}, movers)
    alone = Planner().plan(sc, route_lanes=("L",), cost_map=cm)
    assert alone.status is PlanStatus.RELAXED
    assert alone.actor_overrun_m > PLAN_DEFAULT.speed.min_gap_m  # into the car itself
    result, changes = Planner().plan_lane_change(sc, None, ("L",), ("R",), cm)
    assert not changes and result.status is PlanStatus.FALLBACK_STOP
    assert result.actor_overrun_m == 0.0
    assert_sane(result, jerk_mps3=LIM.emergency_jerk_mps3)
    tr = result.trajectory
    assert np.abs(tr.xy_m[:, 1]).max() < 0.3 and tr.v_mps[-1] == pytest.approx(0.0, abs=1e-6)
    assert tr.xy_m[-1, 0] + ego.length_m / 2 <= 50.0 + 0.1  # at R's end, not past it


def test_the_two_plans_of_a_lane_change_cycle_share_its_iteration_budget():
    # The car alongside again, with a budget of 300 iterations: the lane change's plan
    # spends it, and the own lane gets a third of it, not a budget of its own.
    cfg = dataclasses.replace(
        PLAN_DEFAULT, qp_iterations_per_cycle=300, qp_iterations_cold_cycle=300
    )
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    car = moving("car", EGO_X - 2.0, 3.6, 11.0)
    sc = scene(road(100.0), ego, [car])
    movers = [timed(car)]
    cm = cost_map(sc, {"car": movers}, movers)
    alone = Planner(cfg).plan(sc, route_lanes=("L",), cost_map=cm)
    result, _ = Planner(cfg).plan_lane_change(sc, None, ("L",), ("R",), cm)
    assert_sane(result)
    # a cold first path start is not counted against the budget (the solver's own cap)
    used = min(alone.iterations[0], cfg.path_iterations_per_cycle) + alone.iterations[1]
    keep = int(np.sum(np.subtract(result.iterations, alone.iterations)))
    assert 0 < keep <= max(cfg.qp_iterations_per_cycle - used, cfg.qp_iterations_per_cycle // 3)


def test_a_lane_change_with_a_gap_on_the_target_lane_is_taken_at_once():
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    car = moving("car", EGO_X - 40.0, 3.6, 12.0)  # far behind: the ego fits in front
    sc = scene(road(100.0), ego, [car])
    movers = [timed(car)]
    cm = cost_map(sc, {"car": movers}, movers)
    planner = Planner()
    result, changes = planner.plan_lane_change(sc, None, ("L",), ("R",), cm)
    assert changes and result.status is PlanStatus.OPTIMAL and not result.violations
    assert abs(result.trajectory.xy_m[-1, 1] - 3.6) < 0.1
    assert planner.previous is result


def _sharp_left_turn(radius_m: float = 3.0) -> LaneMap:
    """Lane R: straight along x to x = 30, a left turn of ``radius_m``, then straight up."""
    from tests.synthetic import lane_from_centerline

    th = np.linspace(-np.pi / 2, 0.0, 12)[1:-1]
    bend = np.c_[30.0 + radius_m * np.cos(th), radius_m + radius_m * np.sin(th)]
    before = np.c_[np.arange(0.0, 30.1, 2.0), np.zeros(16)]
    after = np.c_[np.full(15, 30.0 + radius_m), radius_m + np.arange(0.0, 29.0, 2.0)]
    return LaneMap([lane_from_centerline("R", np.vstack([before, bend, after]))], map_id="bend")


def test_a_static_actor_that_the_box_swings_into_on_a_sharp_bend_stops_the_ego():
    # A cyclist stopped right of the lane where it bends at a 3 m radius (a junction's
    # internal lane can): the Frenet bounds pass it on the left, but the ego's box, turning,
    # swings into it. The world-frame check puts a stop fence before the contact.
    ego = moving("ego", EGO_X, 0.0, 4.0)
    bike = moving("bike", 31.0, -1.7, 0.0, kind=ActorKind.CYCLIST, size=(1.8, 0.7))
    sc = scene(_sharp_left_turn(), ego, [bike])
    result = Planner().plan(sc, route_lanes=("R",), cost_map=cost_map(sc, {}, ()))
    assert result.decisions["bike"] is Decision.STOP
    assert_sane(result)
    tr = result.trajectory
    hit = boxes_overlap(tr.xy_m, tr.heading_rad, ego.length_m, ego.width_m,
                        bike.xy_m[-1], 0.0, bike.length_m, bike.width_m)  # fmt: skip
    assert not hit.any()
    box = StaticActor("bike", ActorKind.CYCLIST, bike.xy_m[-1], 0.0, 1.8, 0.7)
    path = result.path
    contact = first_contact(
        path.xy_m, path.heading_rad, path.arc_m, ego.length_m, ego.width_m, [box], 0.1
    )
    assert contact is not None  # the path does swing into it: only the speed keeps clear
    assert tr.s_m.max() <= contact[0] - PLAN_DEFAULT.speed.stop_gap_m + 0.05
    # One braking ramp onto the fence (the reference approaches it), not a stop short of
    # it and a start again towards it.
    assert (np.diff(tr.v_mps) <= 0.05).all() and tr.v_mps[-1] < 0.1


def test_an_ego_past_a_u_turn_plans_along_the_way_back():
    # A route that turns back on itself (SUMO builds such junction lanes): out along y = 0,
    # a U-turn of radius 1.5, back along y = 3. The ego, past the turn and heading back, is
    # within 3 m of the way out too, whose stations lie nearer the route's start; its plan
    # must run the way it drives, not flip onto the way out.
    from tests.synthetic import arc, lane_from_centerline, straight

    turn = arc((30.0, 1.5), 1.5, -np.pi / 2, np.pi / 2, n=12)
    lane_map = LaneMap(
        [
            lane_from_centerline("A", straight(0.0, 30.0, 0.0, n=16), successors=("B",)),
            lane_from_centerline("B", turn, successors=("C",)),
            lane_from_centerline("C", straight(30.0, 0.0, 3.0, n=16)),
        ],
        map_id="u-turn",
    )
    ego = moving("ego", 27.0, 2.9, 5.0, heading=np.pi)
    sc = scene(lane_map, ego)
    result = Planner().plan(sc, route_lanes=("A", "B", "C"), cost_map=cost_map(sc, {}, ()))
    assert_sane(result)
    tr = result.trajectory
    np.testing.assert_allclose(tr.xy_m[0], ego.xy_m[-1], atol=0.05)
    assert np.abs(wrap_angle(tr.heading_rad - np.pi)).max() < 0.3
    assert (np.diff(tr.xy_m[:, 0]) <= 1e-6).all() and tr.xy_m[-1, 0] < 20.0
    assert np.abs(tr.xy_m[:, 1] - 3.0).max() < 0.6


def test_first_contact_is_the_first_pose_whose_box_overlaps():
    x = np.arange(0.0, 30.0, 1.0)
    xy, heading = np.c_[x, np.zeros_like(x)], np.zeros_like(x)
    car = StaticActor("car", ActorKind.VEHICLE, np.array([20.0, 2.5]), 0.0, 4.0, 2.0)
    behind = StaticActor("behind", ActorKind.VEHICLE, np.array([0.5, 0.0]), 0.0, 4.0, 2.0)
    # The ego (4.5 x 1.9) passes 2.5 m from the car's center: 0.55 m clear.
    assert first_contact(xy, heading, x, 4.5, 1.9, [car], 0.1) is None
    assert first_contact(xy, heading, x, 4.5, 1.9, [car], 0.6) == (16.0, "car")
    # an actor that the first pose overlaps already is not a contact the plan can avoid
    assert first_contact(xy, heading, x, 4.5, 1.9, [behind], 0.1) is None


def test_a_car_near_where_a_looping_route_crosses_itself_is_projected_on_one_pass():
    # Out east along y = 0, left around a block, then south along x = 20 across the way out.
    # A car stands north of the way out and west of the way back: its near corners are
    # nearest the way out (2.0 m to its left), its far ones the way back (to its right).
    # Projected corner by corner, its box spans the loop and holds l = 0: a false stop.
    loop = np.vstack(
        [
            arc((40.0, 10.0), 10.0, -np.pi / 2, 0.0, n=10),
            arc((40.0, 30.0), 10.0, 0.0, np.pi / 2, n=10),
            arc((30.0, 30.0), 10.0, np.pi / 2, np.pi, n=10),
            np.stack([np.full(13, 20.0), np.linspace(25.0, -35.0, 13)], axis=1),
        ]
    )
    lane_map = LaneMap(
        [
            lane_from_centerline("A", straight(0.0, 40.0, 0.0, n=9), successors=("B",)),
            lane_from_centerline("B", loop[1:]),
        ],
        map_id="crossing",
    )
    ref = ReferenceLine.from_lanes(lane_map, ["A", "B"])
    car = StaticActor("car", ActorKind.VEHICLE, np.array([16.5, 4.4]), np.pi / 2, 4.8, 1.9)
    corners = box_corners(car.xy_m[None], np.array([car.heading_rad]), 4.8, 1.9)[0]
    s_plain, l_plain = ref.project(corners)
    assert np.ptp(s_plain) > 60.0 and l_plain.min() < 0.0 < l_plain.max()
    knots = ref.route_start_s_m + np.arange(40, dtype=np.float64) * 2.0
    s_out, l_out = ref.project(corners, (float(knots[0]), float(knots[-1])))
    np.testing.assert_allclose(np.sort(s_out), [15.55, 15.55, 17.45, 17.45], atol=0.05)
    np.testing.assert_allclose(np.sort(l_out), [2.0, 2.0, 6.8, 6.8], atol=0.05)
    bounds = lateral_bounds(ref, knots, 0.0, 4.5, 1.9, [car], PLAN_DEFAULT.path, 8.0)
    # On the way out it is 2.0 m left of the reference: no stop, no fence.
    assert bounds.decisions["car"] is not Decision.STOP and not bounds.fences_s_ref_m
    # The same car across the way out is a stop, its fence at its rear.
    across = dataclasses.replace(car, xy_m=np.array([16.5, 0.0]), heading_rad=0.0)
    stop = lateral_bounds(ref, knots, 0.0, 4.5, 1.9, [across], PLAN_DEFAULT.path, 8.0)
    assert stop.decisions["car"] is Decision.STOP
    assert stop.fences_s_ref_m["car"] == pytest.approx(14.1, abs=0.3)


def _platoon_on_the_target_lane(road_m: float, shift_m: float = 0.0):
    # The ego at rest on R; three cars come up L from behind at 12 m/s, 24 m apart.
    ego = moving("ego", EGO_X, 0.0, 0.0)
    cars = [moving(f"c{i}", x + shift_m, 3.6, 12.0) for i, x in enumerate((12.0, -12.0, -36.0))]
    sc = scene(road(road_m), ego, cars)
    movers = [timed(c) for c in cars]
    return sc, cost_map(sc, {c.actor_id: [c] for c in movers}, movers)


def test_a_lane_change_that_waits_for_a_gap_drives_on_along_the_own_lane_first():
    sc, cm = _platoon_on_the_target_lane(150.0)
    alone = Planner().plan(sc, route_lanes=("L",), cost_map=cm)
    # Changing now is acceptable, but the ego stands until the cars have passed.
    assert not alone.violations and alone.trajectory.s_m[-1] < PLAN_DEFAULT.lane_change_wait_m
    result, changes = Planner().plan_lane_change(sc, None, ("L",), ("R",), cm)
    assert not changes and result.status in ACCEPTABLE and not result.violations
    tr = result.trajectory
    assert np.abs(tr.xy_m[:, 1]).max() < 0.3  # on R
    assert tr.s_m[-1] >= alone.trajectory.s_m[-1] + PLAN_DEFAULT.lane_change_gain_m
    # Near R's end, keeping it gains too little: the ego waits for the gap where it is.
    sc, cm = _platoon_on_the_target_lane(40.0)
    _, changes = Planner().plan_lane_change(sc, None, ("L",), ("R",), cm)
    assert changes


def test_a_kept_lane_stays_kept_while_it_goes_further_than_the_lane_change():
    # 12 m later the lane change would no longer wait (it covers more than
    # lane_change_wait_m): a fresh planner changes, one that kept its lane a cycle ago
    # compares again and keeps it, since R still goes lane_change_gain_m further.
    later, cm_later = _platoon_on_the_target_lane(150.0, shift_m=12.0)
    assert Planner().plan_lane_change(later, None, ("L",), ("R",), cm_later)[1]
    planner = Planner()
    sc, cm = _platoon_on_the_target_lane(150.0)
    assert not planner.plan_lane_change(sc, None, ("L",), ("R",), cm)[1]
    assert not planner.plan_lane_change(later, None, ("L",), ("R",), cm_later)[1]
    # Once the target lane is clear, the lane change goes as far: it is taken.
    clear = scene(road(150.0), moving("ego", EGO_X, 0.0, 0.0))
    assert planner.plan_lane_change(clear, None, ("L",), ("R",), cost_map(clear, {}, ()))[1]


def test_a_lane_change_is_taken_where_the_own_lane_cannot_be_planned_on():
    ego = moving("ego", EGO_X, 0.0, EGO_V)
    car = moving("car", EGO_X - 2.0, 3.6, 11.0)
    sc = scene(road(100.0), ego, [car])
    movers = [timed(car)]
    cm = cost_map(sc, {"car": movers}, movers)
    result, changes = Planner().plan_lane_change(sc, None, ("L",), ("nowhere",), cm)
    assert changes and result.status is PlanStatus.RELAXED  # the change, its fallback shown
