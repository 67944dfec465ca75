"""ST footprints on a curved ego path (the corridor widens by what the ego's corners sweep)
and the yield / overtake decisions on them."""

import numpy as np
import pytest

from lonplan.geometry import box_corners
from lonplan.planning.config import SpeedQPConfig
from lonplan.planning.result import Decision
from lonplan.planning.st import (
    EgoPath,
    SpeedBounds,
    STFootprint,
    keeping_speed,
    speed_bounds,
    st_footprints,
)
from lonplan.timing import TimedTrajectory

EGO_LENGTH, EGO_HALF = 4.6, 0.9 + 0.3  # half width plus the corridor margin


def _right_turn(radius_m: float = 6.0) -> EgoPath:
    """Heading +y, then a quarter circle to the right (center (R, 10)), then +x: 1 m knots."""
    straight = np.stack([np.zeros(10), np.arange(10.0)], axis=1)
    a = np.linspace(np.pi, np.pi / 2, 10, endpoint=False)
    arc = np.stack([radius_m + radius_m * np.cos(a), 10.0 + radius_m * np.sin(a)], axis=1)
    out = np.stack([radius_m + np.arange(0.0, 12.0), np.full(12, 10.0 + radius_m)], axis=1)
    xy = np.concatenate([straight, arc, out])
    # resample at 1 m of arc length
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    grid = np.arange(0.0, s[-1], 1.0)
    xy = np.stack([np.interp(grid, s, xy[:, 0]), np.interp(grid, s, xy[:, 1])], axis=1)
    d = np.gradient(xy, axis=0)
    return EgoPath(grid, xy, np.arctan2(d[:, 1], d[:, 0]))


def _parked(xy: tuple[float, float], heading: float) -> TimedTrajectory:
    t = np.arange(31) * 0.1
    return TimedTrajectory(
        actor_id="car", probability=1.0, t_s=t, s_m=np.zeros(31),
        xy_m=np.tile(np.asarray(xy, float), (31, 1)), heading_rad=np.full(31, heading),
        v_mps=np.zeros(31), a_mps2=np.zeros(31), length_m=4.0, width_m=1.8,
    )  # fmt: skip


def test_the_outer_side_of_a_turn_widens_by_the_swept_corners():
    path = _right_turn(6.0)
    left, right = path.swept_widening(EGO_LENGTH, EGO_HALF)
    r = 6.0 + EGO_HALF
    expected = np.hypot(r, EGO_LENGTH / 2) - r  # ~0.35 m
    assert left.max() == pytest.approx(expected, rel=0.1)  # a right turn's outer side
    assert right.max() == 0.0
    assert left[0] == 0.0 and left[-1] == 0.0  # the straights far from the bend


def test_a_car_outside_a_turn_that_the_strip_misses_but_the_corners_sweep_is_in_the_way():
    # A car parked along the outside of the bend (left of the right-turning ego), its inner
    # corners 0.15 m beyond the straight strip: the ego's corners sweep 0.36 m past it.
    path = _right_turn(6.0)
    bend, toward = np.array([6.0, 10.0]), np.array([-1.0, 1.0]) / np.sqrt(2.0)
    inner_side = np.sqrt((6.0 + EGO_HALF + 0.15) ** 2 - 2.0**2)  # its 4 m side is a chord
    center = tuple(bend + (inner_side + 0.9) * toward)
    heading = np.pi / 4  # tangent to the bend there
    corners = box_corners(np.array([center]), np.array([heading]), 4.0, 1.8)[0]
    _, off = path.project(corners)
    assert off.min() > EGO_HALF  # the straight strip misses it
    times = np.arange(31) * 0.1
    traj = {"car": [_parked(center, heading)]}
    assert st_footprints(path, traj, times, EGO_HALF) == []
    (fp,) = st_footprints(path, traj, times, EGO_HALF, ego_length_m=EGO_LENGTH)
    assert fp.present.all() and 10.0 < fp.s_lo_m[0] < fp.s_hi_m[0] < 22.0
    # the same car as far inside the bend stays out: the inner side does not widen
    outer_side = np.sqrt((6.0 - EGO_HALF - 0.15) ** 2 - 2.0**2)
    inside = {"car": [_parked(tuple(bend + (outer_side - 0.9) * toward), heading)]}
    assert st_footprints(path, inside, times, EGO_HALF, ego_length_m=EGO_LENGTH) == []


# The ego at 10 m/s: its free profile, the hardest braking (6 m/s^2 to a stop) and the
# strongest acceleration (2 m/s^2) over the speed QP's 81 steps.
_T = np.arange(81) * 0.1
_S_FREE = 10.0 * _T
_S_MIN = np.where(_T < 10 / 6, 10 * _T - 3 * _T**2, 100 / 12)
_S_MAX = 10.0 * _T + _T**2


def _bounds(
    footprints: list[STFootprint],
    kept: dict[tuple[str, int], Decision] | None = None,
    s_max: np.ndarray | None = _S_MAX,
) -> SpeedBounds:
    return speed_bounds(
        footprints, _S_FREE, EGO_LENGTH, np.full(81, np.inf), 200.0, SpeedQPConfig(),
        s_max, _S_MIN, kept=kept,
    )  # fmt: skip


def _footprint(actor_id: str, p: float, steps: range, s_lo: float, s_hi: float) -> STFootprint:
    present = np.zeros(81, dtype=bool)
    present[list(steps)] = True
    lo, hi = np.where(present, s_lo, np.nan), np.where(present, s_hi, np.nan)
    return STFootprint(actor_id, 0, p, present, lo, hi)


def test_an_overtake_that_conflicts_with_a_hard_yield_becomes_a_yield_even_when_soft():
    # The ego at 10 m/s must stop for a certain car crossing 16-21 m ahead from 1.5 s to
    # 4 s (YIELD: s <= 11.7 m until then). A less likely car (p = 0.2) is predicted to
    # come to stand across the path at 8-11 m from 3 s on: the free profile is long past
    # it by then (an OVERTAKE: s >= 15.3 m), but the ego cannot be past it, since it
    # waits for the first car. Kept as a soft overtake, it had the ego wait at 11.7 m,
    # inside where the second car stands; it is a (soft) yield: stay behind it.
    crossing = _footprint("crossing", 0.9, range(15, 41), 16.0, 21.0)
    standing = _footprint("standing", 0.2, range(30, 81), 8.0, 11.0)
    config = SpeedQPConfig()
    sb = _bounds([crossing, standing])
    assert sb.decisions[("crossing", 0)] is Decision.YIELD
    assert sb.decisions[("standing", 0)] is Decision.YIELD
    assert np.all(np.isneginf(sb.soft_lower_m)) and np.all(np.isneginf(sb.hard_lower_m))
    # behind the standing car, or as near as the hardest braking gets (soft bounds ask
    # no more than that)
    behind = np.maximum(8.0 - EGO_LENGTH / 2 - config.min_gap_m, _S_MIN[30:] + 0.1)
    assert np.all(sb.soft_upper_m[30:] <= behind + 1e-9)
    assert sb.hard_upper_m[40] == pytest.approx(16.0 - EGO_LENGTH / 2 - config.min_gap_m)
    # alone, the standing car is overtaken: the ego is past it long before it stops
    alone = _bounds([standing])
    assert alone.decisions[("standing", 0)] is Decision.OVERTAKE


def _decided(fp: STFootprint, kept: Decision | None = None, key: str = "car") -> Decision:
    """``fp``'s decision, with ``kept`` remembered for the footprint (key, 0)."""
    return _bounds([fp], None if kept is None else {(key, 0): kept}).decisions[(fp.actor_id, 0)]


def test_a_remembered_decision_is_kept_with_hysteresis():
    # The free profile (10 m/s) has its rear at 17.7 m at 2 s, where a car crosses.
    rear = 20.0 - EGO_LENGTH / 2
    # Its front 3 m behind the rear: a new decision asks for 4 m (a follower, ignored);
    # one overtaken last cycle stays overtaken (the free profile still meets the bound).
    behind = _footprint("car", 0.9, range(20, 26), rear - 5.0, rear - 3.0)
    assert _decided(behind) is Decision.IGNORE
    assert _decided(behind, Decision.OVERTAKE) is Decision.OVERTAKE
    assert _decided(behind, Decision.YIELD) is Decision.IGNORE  # past the 2 m band
    # Its front 0.5 m behind the rear: a new decision is a follower, a remembered yield
    # holds (the ego brakes on behind it); so does one merely 1.5 m behind.
    close = _footprint("car", 0.9, range(20, 41), rear - 1.5, rear - 0.5)
    assert _decided(close) is Decision.IGNORE
    assert _decided(close, Decision.YIELD) is Decision.YIELD
    further = _footprint("car", 0.9, range(20, 41), rear - 2.5, rear - 1.5)
    assert _decided(further) is Decision.IGNORE
    assert _decided(further, Decision.YIELD) is Decision.YIELD
    # Far behind (10 m): overtaken, whatever was remembered.
    far = _footprint("car", 0.9, range(20, 26), rear - 12.0, rear - 10.0)
    assert _decided(far, Decision.YIELD) is Decision.OVERTAKE
    assert _decided(far, Decision.YIELD, key="other") is Decision.OVERTAKE


def test_a_yield_that_no_braking_meets_is_an_overtake_where_acceleration_passes():
    # The dilemma zone. A long footprint across the path at 12-18.5 m from 2 s to 2.4 s:
    # the free profile's rear (17.7 m at 2 s) does not clear it, the hardest braking
    # (8.3 m) cannot stay 2 m behind it, the strongest acceleration (24 m) passes it.
    # Yielding only stopped the ego inside where the actor comes; it goes on instead.
    across = _footprint("across", 0.9, range(20, 25), 12.0, 18.5)
    sb = _bounds([across])
    assert sb.decisions[("across", 0)] is Decision.OVERTAKE
    assert sb.hard_lower_m[20] == pytest.approx(18.5 + EGO_LENGTH / 2 + SpeedQPConfig().min_gap_m)
    assert (sb.hard_lower_m <= _S_MAX - 0.1 + 1e-9).all()
    # without the reach known, as before: a yield
    alone = _bounds([across], s_max=None)
    assert alone.decisions[("across", 0)] is Decision.YIELD
    # a car standing 8 m ahead cannot be passed: a yield, braking as hard as it can
    standing = _footprint("standing", 0.9, range(1, 81), 8.0, 12.6)
    assert _bounds([standing]).decisions[("standing", 0)] is Decision.YIELD
    # behind a car standing at 15 m, the ego cannot pass it: a yield again (it conflicts)
    ahead = _footprint("ahead", 0.9, range(1, 81), 15.0, 19.6)
    sb = _bounds([across, ahead])
    assert sb.decisions[("ahead", 0)] is Decision.YIELD
    assert sb.decisions[("across", 0)] is Decision.YIELD


def _braking_across(v0: float = 12.0, decel: float = 3.0) -> TimedTrajectory:
    """A car heading +x along y = 0 from x = -40 that brakes to a stop (held after)."""
    t = np.arange(81) * 0.1
    stop = v0 / decel
    s = np.where(t < stop, v0 * t - decel * t**2 / 2, v0**2 / (2 * decel))
    v = np.maximum(v0 - decel * t, 0.0)
    xy = np.stack([s - 40.0, np.zeros(81)], axis=1)
    return TimedTrajectory(
        actor_id="car", probability=1.0, t_s=t, s_m=s, xy_m=xy, heading_rad=np.zeros(81),
        v_mps=v, a_mps2=np.where(t < stop, -decel, 0.0), length_m=4.0, width_m=1.8,
    )  # fmt: skip


def test_a_footprint_also_holds_the_actor_keeping_its_speed():
    # Predicted to brake from 12 m/s to a stop 24 m on (x = -16), the car keeps its speed
    # instead: along its path, then straight on past its end, at 12 m/s throughout.
    traj = _braking_across()
    kept = keeping_speed(traj)
    assert np.allclose(kept.s_m, 12.0 * traj.t_s) and np.allclose(kept.v_mps, 12.0)
    assert np.allclose(kept.xy_m[:, 0], 12.0 * traj.t_s - 40.0) and np.allclose(kept.xy_m[:, 1], 0)
    assert kept.early is None and kept.late is None and np.allclose(kept.a_mps2, 0.0)
    parked = keeping_speed(_parked((1.0, 2.0), 0.3))  # a standing car stays where it is
    assert np.allclose(parked.xy_m, [1.0, 2.0]) and np.allclose(parked.v_mps, 0.0)
    # The ego's path runs north across x = 0: the braking car never gets there; keeping its
    # speed, it crosses the corridor from about 3 s on (its front at -EGO_HALF at 3.0 s).
    y = np.arange(-30.0, 30.0, 1.0)
    path = EgoPath(y + 30.0, np.stack([np.zeros_like(y), y], axis=1), np.full_like(y, np.pi / 2))
    times = np.arange(81) * 0.1
    assert st_footprints(path, {"car": [traj]}, times, EGO_HALF) == []
    (fp,) = st_footprints(path, {"car": [traj]}, times, EGO_HALF, keep_speed=True)
    first = int(np.argmax(fp.present))
    assert times[first] == pytest.approx((40.0 - 2.0 - EGO_HALF) / 12.0, abs=0.11)
    assert fp.s_lo_m[first] == pytest.approx(30.0 - 0.9, abs=0.05)
    assert fp.s_hi_m[first] == pytest.approx(30.0 + 0.9, abs=0.05)


def _merging(actor_id: str, p: float, s0: float) -> STFootprint:
    """A car that joins the ego's path at ``s0`` (its rear) at 3 s and drives on at 12 m/s."""
    present = _T >= 3.0 - 1e-9
    lo = np.where(present, s0 + 12.0 * (_T - 3.0), np.nan)
    return STFootprint(actor_id, 0, p, present, lo, lo + 4.0)


def test_the_decisions_hold_where_a_yield_holds_the_ego_back():
    # A less likely path of one car (p = 0.21) stands across the ego's path at 20-25 m
    # from 1 s on: the ego yields and waits at 15.7 m. Against the free profile (its rear
    # at 27.7 m at 3 s), another path (p = 0.28) crossing at 14-18 m from 3 s to 4 s is
    # overtaken, and one joining the path there at 3 s is a follower: both are where the
    # held-back ego waits. Decided against the free profile, such a path was ignored while
    # the yield to another held the ego inside its way (SUMO episode 26): both are yields.
    config = SpeedQPConfig()
    standing = _footprint("standing", 0.21, range(10, 81), 20.0, 25.0)
    crossing = _footprint("crossing", 0.28, range(30, 41), 14.0, 18.0)
    merging = _merging("merging", 0.28, 14.0)
    assert _decided(crossing, key="crossing") is Decision.OVERTAKE
    assert _decided(merging, key="merging") is Decision.IGNORE
    sb = _bounds([standing, crossing, merging])
    assert sb.decisions[("standing", 0)] is Decision.YIELD
    assert sb.decisions[("crossing", 0)] is Decision.YIELD
    assert sb.decisions[("merging", 0)] is Decision.YIELD
    assert np.all(np.isneginf(sb.soft_lower_m))
    behind_them = 14.0 - EGO_LENGTH / 2 - config.min_gap_m
    assert np.all(sb.soft_upper_m[30:41] <= behind_them + 1e-9)
    # a car joining behind where the held-back ego waits stays a follower
    behind = _merging("behind", 0.28, 6.0)
    assert _bounds([standing, behind]).decisions[("behind", 0)] is Decision.IGNORE


def test_a_car_closing_up_from_behind_a_waiting_ego_is_not_yielded_to():
    # The ego waits 1.7 m behind where a car stands ahead of it (a hard yield). A car
    # closes up from behind at 4 m/s: its footprint first meets the path at 1.9 s, its
    # rear 7.9 m behind the ego's centre and its front just inside the ego's rear. Its
    # overtake conflicts with the yield ahead, and as a forced yield it clamped the ego
    # to where it is for the whole horizon (AV2 log adcf7d18: the ego never started off
    # behind a lead car creeping at 0.8 m/s). Its rear is behind the ego's: it is its to
    # yield.
    config = SpeedQPConfig()
    at_rest = np.zeros(81)
    standing = _footprint("standing", 0.9, range(1, 81), 6.0, 10.6)
    present = _T >= 1.9 - 1e-9
    lo = np.where(present, -7.9 + 4.0 * (_T - 1.9), np.nan)
    closing = STFootprint("closing", 0, 0.9, present, lo, lo + 5.7)
    sb = speed_bounds(
        [standing, closing], at_rest, EGO_LENGTH, np.full(81, np.inf), 200.0, config,
        _T**2, at_rest,
    )  # fmt: skip
    assert sb.decisions[("standing", 0)] is Decision.YIELD
    assert sb.decisions[("closing", 0)] is Decision.IGNORE
    np.testing.assert_allclose(sb.hard_upper_m[1:], 6.0 - EGO_LENGTH / 2 - config.min_gap_m)
    # a car that first meets the path ahead of the ego's rear is still yielded to
    ahead = STFootprint("ahead", 0, 0.9, present, lo + 8.0, lo + 13.7)
    sb = speed_bounds(
        [standing, ahead], at_rest, EGO_LENGTH, np.full(81, np.inf), 200.0, config,
        _T**2, at_rest,
    )  # fmt: skip
    assert sb.decisions[("ahead", 0)] is Decision.YIELD


def test_a_lane_change_waits_for_a_car_alongside_whose_corner_it_meets_behind_its_rear():
    # Grid episode 68: the ego at 12 m/s is to change lanes; a car at 10.8 m/s rides
    # beside it in the target lane, its centre 2.8 m behind the ego's. The ego's path meets
    # the car's front corner at 0.8 s, from 7.56 to 8.64 m, while the ego's rear is at
    # 7.69 m: the car's rear is behind the ego's, its front past it. As a car from behind
    # it was ignored, and the ego changed lanes into it and was rear-ended.
    config = SpeedQPConfig()
    half = EGO_LENGTH / 2
    free = 12.0 * _T + 0.39  # the ego's rear at 0.8 s: 7.69 m
    present = _T >= 0.8 - 1e-9
    lo = np.where(present, 7.56 + 10.8 * (_T - 0.8), np.nan)
    beside = STFootprint("beside", 0, 0.6, present, lo, lo + 1.08)
    assert free[8] - half == pytest.approx(7.69)

    def decision(fp: STFootprint, cuts_in: bool) -> Decision:
        sb = speed_bounds(
            [fp], free, EGO_LENGTH, np.full(81, np.inf), 200.0, config, free + _T**2, free,
            cuts_in=cuts_in,
        )  # fmt: skip
        return sb.decisions[(fp.actor_id, 0)]

    assert decision(beside, cuts_in=False) is Decision.IGNORE  # its own lane: from behind
    assert decision(beside, cuts_in=True) is Decision.YIELD
    # a car whose front too first meets the path behind the ego's rear is a follower
    behind = STFootprint("behind", 0, 0.6, present, lo - 2.0, lo - 0.92)
    assert decision(behind, cuts_in=True) is Decision.IGNORE
