"""ST footprints on a curved ego path (the corridor widens by what the ego's corners sweep)
and the yield / overtake decisions on them."""

import numpy as np
import pytest

from lonplan.geometry import box_corners
from lonplan.planning.config import SpeedQPConfig
from lonplan.planning.result import Decision
from lonplan.planning.st import EgoPath, STFootprint, speed_bounds, st_footprints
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


def _bounds(footprints: list[STFootprint], kept: dict[str, Decision] | None = None):
    return speed_bounds(
        footprints, _S_FREE, EGO_LENGTH, np.full(81, np.inf), 200.0, SpeedQPConfig(),
        _S_MAX, _S_MIN, kept=kept,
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


def _decided(fp: STFootprint, kept: dict[str, Decision] | None = None) -> Decision:
    return _bounds([fp], kept).decisions[(fp.actor_id, 0)]


def test_a_remembered_decision_is_kept_with_hysteresis():
    # The free profile (10 m/s) has its rear at 17.7 m at 2 s, where a car crosses.
    rear = 20.0 - EGO_LENGTH / 2
    # Its front 3 m behind the rear: a new decision asks for 4 m (a follower, ignored);
    # one overtaken last cycle stays overtaken (the free profile still meets the bound).
    behind = _footprint("car", 0.9, range(20, 26), rear - 5.0, rear - 3.0)
    assert _decided(behind) is Decision.IGNORE
    assert _decided(behind, {"car": Decision.OVERTAKE}) is Decision.OVERTAKE
    assert _decided(behind, {"car": Decision.YIELD}) is Decision.IGNORE  # past the 2 m band
    # Its front 0.5 m behind the rear: a new decision is a follower, a remembered yield
    # holds (the ego brakes on behind it); so does one merely 1.5 m behind.
    close = _footprint("car", 0.9, range(20, 41), rear - 1.5, rear - 0.5)
    assert _decided(close) is Decision.IGNORE
    assert _decided(close, {"car": Decision.YIELD}) is Decision.YIELD
    further = _footprint("car", 0.9, range(20, 41), rear - 2.5, rear - 1.5)
    assert _decided(further) is Decision.IGNORE
    assert _decided(further, {"car": Decision.YIELD}) is Decision.YIELD
    # Far behind (10 m): overtaken, whatever was remembered.
    far = _footprint("car", 0.9, range(20, 26), rear - 12.0, rear - 10.0)
    assert _decided(far, {"car": Decision.YIELD}) is Decision.OVERTAKE
    assert _decided(far, {"other": Decision.YIELD}) is Decision.OVERTAKE
