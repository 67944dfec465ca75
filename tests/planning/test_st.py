"""ST footprints on a curved ego path: the corridor widens by what the ego's corners sweep."""

import numpy as np
import pytest

from lonplan.geometry import box_corners
from lonplan.planning.st import EgoPath, st_footprints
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
