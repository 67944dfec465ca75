import numpy as np
import pytest

from lonplan import ConfigError, candidate_paths, occupancy_labels
from lonplan.labels import occupancy_labels_multi
from lonplan.map import LaneMap
from tests.synthetic import lane_from_centerline, scene_with, straight, track_along, two_lane_road


def _drive(lane_map: LaneMap, xy: np.ndarray, valid: np.ndarray | None = None):
    scene = scene_with(lane_map, [track_along("a", xy, valid=valid)])
    return scene, candidate_paths(scene, "a", 0)


def test_straight_drive_marks_the_swept_cells_and_nothing_else():
    t = np.arange(101) * 0.1  # 10 s at 10 m/s along R
    xy = np.stack([10.0 + 10.0 * t, np.zeros_like(t)], axis=1)
    scene, paths = _drive(two_lane_road(), xy)
    y = occupancy_labels(scene, "a", 0, paths, horizon_s=3.0)
    r = [p.lane_ids for p in paths].index(("R",))
    # Footprint front reaches x = 10 + 30 + 2.25 = 42.25, i.e. s = 32.25: cells 0..6.
    assert y[r].tolist() == [1] * 7 + [0] * 33
    assert (y[1 - r] == 0).all()  # the neighbour lane stays free (footprint |y| < 0.95)
    assert y.dtype == np.int8 and y.shape == (2, 40)


def test_track_ending_before_the_horizon_makes_negatives_unknown():
    t = np.arange(101) * 0.1
    xy = np.stack([10.0 + 10.0 * t, np.zeros_like(t)], axis=1)
    valid = t <= 2.0
    scene, paths = _drive(two_lane_road(), xy, valid)
    y = occupancy_labels(scene, "a", 0, paths, horizon_s=3.0)
    r = [p.lane_ids for p in paths].index(("R",))
    # Seen until 2 s: front at 10 + 20 + 2.25 -> s = 22.25, cells 0..4 positive.
    assert y[r].tolist() == [1] * 5 + [-1] * 35
    assert (y[1 - r] == -1).all()


def test_scene_end_before_the_horizon_is_unknown_too():
    t = np.arange(21) * 0.1
    xy = np.stack([10.0 + 10.0 * t, np.zeros_like(t)], axis=1)
    scene, paths = _drive(two_lane_road(), xy)
    y = occupancy_labels(scene, "a", 0, paths, horizon_s=6.0)
    assert set(np.unique(y)) == {-1, 1}


def test_lane_change_reaches_the_neighbour_lane_cells():
    t = np.arange(61) * 0.1
    lateral = np.clip((t - 2.0) / 2.0, 0, 1) * 3.6  # R -> L between 2 s and 4 s
    xy = np.stack([10.0 + 10.0 * t, lateral], axis=1)
    scene, paths = _drive(two_lane_road(), xy)
    y = occupancy_labels(scene, "a", 0, paths, horizon_s=6.0)
    left = y[[p.lane_ids for p in paths].index(("L",))]
    # The footprint's left edge (y + 0.95) crosses y = 1.8 after about 2.5 s, near s = 27 m;
    # the front reaches s = 62.25 m at 6 s.
    assert left.tolist() == [0] * 5 + [1] * 8 + [0] * 27


def test_invalid_cells_are_unknown():
    t = np.arange(101) * 0.1
    xy = np.stack([10.0 + 10.0 * t, np.zeros_like(t)], axis=1)
    scene, paths = _drive(LaneMap([lane_from_centerline("D", straight(0, 100))]), xy)
    y = occupancy_labels(scene, "a", 0, paths, horizon_s=9.0)
    assert (y[0, ~paths[0].cell_valid] == -1).all()
    assert (y[0, paths[0].cell_valid] == 1).all()  # it drives off the dead end


def test_bad_horizon_and_no_paths():
    t = np.arange(11) * 0.1
    scene, paths = _drive(two_lane_road(), np.stack([10 + t, 0 * t], 1))
    with pytest.raises(ConfigError, match="horizon_s must be > 0"):
        occupancy_labels(scene, "a", 0, paths, horizon_s=0.0)
    assert occupancy_labels(scene, "a", 0, [], horizon_s=3.0).shape == (0, 0)


def test_multi_horizon_labels_equal_one_horizon_at_a_time():
    t = np.arange(101) * 0.1
    lateral = np.clip((t - 2.0) / 2.0, 0, 1) * 3.6
    xy = np.stack([10.0 + 10.0 * t, lateral], axis=1)
    valid = t <= 7.5
    scene, paths = _drive(two_lane_road(), xy, valid)
    multi = occupancy_labels_multi(scene, "a", 0, paths, (1.0, 3.0, 6.0, 9.0))
    for r, h in enumerate((1.0, 3.0, 6.0, 9.0)):
        assert (multi[:, r] == occupancy_labels(scene, "a", 0, paths, h)).all()
    assert (multi[:, 3] == 1).sum() > (multi[:, 0] == 1).sum()
