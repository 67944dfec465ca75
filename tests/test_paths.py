import warnings

import numpy as np
import pytest
import shapely

from lonplan import PATHS_PAPER, PathConfig, SceneError, SceneWarning, candidate_paths
from lonplan.map import LaneMap
from lonplan.scene import ActorKind
from tests.synthetic import (
    fork_map,
    lane_from_centerline,
    roundabout_map,
    scene_with,
    straight,
    track_along,
    two_lane_road,
)


def _scene_at(lane_map: LaneMap, xy: tuple[float, float], heading: float = 0.0, **kw: object):
    """A one-track scene: the actor at xy moving at 10 m/s along heading, 20 steps."""
    t = np.arange(20) * 0.1
    direction = np.array([np.cos(heading), np.sin(heading)])
    pts = np.asarray(xy) + t[:, None] * 10.0 * direction
    return scene_with(lane_map, [track_along("a", pts, **kw)])  # type: ignore[arg-type]


def test_fork_gives_two_paths_sharing_cells_before_the_split():
    paths = candidate_paths(_scene_at(fork_map(), (10.0, 0.0)), "a", 0)
    assert sorted(p.lane_ids for p in paths) == [("A", "B"), ("A", "C")]
    b, c = paths
    # A runs 40 m past the projection: cells 0..7 end inside A (7 * 4.8 + 4.8 = 38.4 m).
    assert (b.cell_keys[:8] == c.cell_keys[:8]).all()
    assert not np.intersect1d(b.cell_keys[8:], c.cell_keys[8:]).size
    for p in paths:
        assert p.num_cells == PATHS_PAPER.num_cells
        assert p.length_m == pytest.approx(PATHS_PAPER.path_length_m)
        assert p.cell_valid.all()
        assert p.start_s_m == pytest.approx(10.0)
        assert shapely.area(p.cell_polygons[0]) == pytest.approx(4.8 * 3.6, rel=1e-3)
        assert (shapely.is_valid(p.cell_polygons)).all()
    for k in range(8):
        assert shapely.equals_exact(b.cell_polygons[k], c.cell_polygons[k], tolerance=1e-9)


def test_curved_cells_cover_the_centerline():
    (path,) = [
        p for p in candidate_paths(_scene_at(fork_map(), (10.0, 0.0)), "a", 0) if "C" in p.lane_ids
    ]
    union = shapely.union_all(path.cell_polygons[path.cell_valid])
    inner = path.centerline_m[path.stations_s_m < path.length_m - 0.01]
    assert shapely.covered_by(shapely.points(inner), union.buffer(1e-6)).all()
    # Cells along the 30 m-radius turn keep (roughly) the lane's area.
    assert shapely.area(path.cell_polygons[10]) == pytest.approx(4.8 * 3.6, rel=0.05)


def test_neighbour_lane_within_radius_is_its_own_path():
    paths = candidate_paths(_scene_at(two_lane_road(), (10.0, 1.0)), "a", 0)
    assert sorted(p.lane_ids for p in paths) == [("L",), ("R",)]
    assert not np.intersect1d(paths[0].cell_keys, paths[1].cell_keys).size


def test_opposite_lane_is_dropped_unless_nothing_else_remains():
    lanes = [
        lane_from_centerline("R", straight(0, 300, 0.0, n=31)),
        lane_from_centerline("O", straight(300, 0, -3.6, n=31)),
    ]
    lane_map = LaneMap(lanes)
    assert [p.lane_ids for p in candidate_paths(_scene_at(lane_map, (10.0, -1.0)), "a", 0)] == [
        ("R",)
    ]
    # Heading -x near R only: R points the other way but is all there is.
    near_r = candidate_paths(_scene_at(lane_map, (200.0, 1.0), heading=np.pi), "a", 0)
    assert [p.lane_ids for p in near_r] == [("R",)]


def test_a_crossing_lane_at_right_angles_is_no_start_lane():
    # A SUMO grid's junction: the crossing lane N runs at exactly 90 degrees to E.
    lanes = [
        lane_from_centerline("E", straight(0, 300, 0.0, n=31)),
        lane_from_centerline("N", np.stack([np.full(21, 12.0), np.linspace(-100, 100, 21)], 1)),
    ]
    lane_map = LaneMap(lanes)
    scene = _scene_at(lane_map, (10.0, 0.0))
    near = lane_map.lanes_near(np.array([10.0, 0.0]), 2.0)
    assert {lane_map.lane_ids[i] for i in near} == {"E", "N"}  # N is within the radius
    assert [p.lane_ids for p in candidate_paths(scene, "a", 0)] == [("E",)]
    # Within 90 degrees it is one: the same lane tilted by 1 degree towards the actor's heading.
    tilt = np.deg2rad(1.0)
    ys = np.linspace(-100, 100, 21)
    lanes[1] = lane_from_centerline("N", np.stack([12.0 + ys * np.tan(tilt), ys], 1))
    tilted = candidate_paths(_scene_at(LaneMap(lanes), (10.0, 0.0)), "a", 0)
    assert {p.lane_ids[0] for p in tilted} == {"E", "N"}


@pytest.mark.parametrize(
    ("x", "expected_starts"),
    [(49.5, {"A"}), (51.0, {"B", "C"})],
    ids=["before-joint-keeps-predecessor", "past-joint-keeps-successors"],
)
def test_lane_joint_gives_no_duplicate_paths(x, expected_starts):
    paths = candidate_paths(_scene_at(fork_map(), (x, 0.0)), "a", 0)
    assert {p.lane_ids[0] for p in paths} == expected_starts
    assert len({p.lane_ids for p in paths}) == len(paths) == 2


def test_dead_end_invalidates_the_cells_past_it():
    lane_map = LaneMap([lane_from_centerline("D", straight(0, 100))])
    (path,) = candidate_paths(_scene_at(lane_map, (10.0, 0.0)), "a", 0)
    assert path.length_m == pytest.approx(90.0)
    # A cell is valid when at least half of it lies before the dead end: k <= 18.
    assert path.cell_valid.sum() == 19 and path.cell_valid[:19].all()
    assert shapely.is_empty(path.cell_polygons[~path.cell_valid]).all()


def test_cycle_in_the_lane_graph_ends_at_the_length_limit():
    (path,) = candidate_paths(_scene_at(roundabout_map(), (20.0, 0.5), heading=np.pi / 2), "a", 0)
    assert path.length_m == pytest.approx(PATHS_PAPER.path_length_m)
    assert len(path.lane_ids) > 4  # went around the ring more than once
    assert path.cell_valid.all()


def test_actor_off_the_map_gets_no_paths_and_a_warning():
    with pytest.warns(SceneWarning, match="no vehicle lane within 2.0 m"):
        assert candidate_paths(_scene_at(two_lane_road(), (10.0, 40.0)), "a", 0) == []


def test_pedestrian_gets_no_paths_silently():
    scene = _scene_at(two_lane_road(), (10.0, 0.0), kind=ActorKind.PEDESTRIAN)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert candidate_paths(scene, "a", 0) == []


def test_path_cap_and_config_validation():
    paths = candidate_paths(_scene_at(fork_map(), (10.0, 0.0)), "a", 0, PathConfig(max_paths=1))
    assert len(paths) == 1
    short = candidate_paths(
        _scene_at(fork_map(), (10.0, 0.0)), "a", 0, PathConfig(num_cells=5, cell_length_m=2.0)
    )
    assert all(p.num_cells == 5 and p.length_m == pytest.approx(10.0) for p in short)
    with pytest.raises(Exception, match="num_cells must be >= 1"):
        PathConfig(num_cells=0)


def test_bad_actor_or_time_raises_scene_error():
    xy = straight(0, 19, n=20)
    valid = np.ones(20, bool)
    valid[5] = False
    scene = scene_with(two_lane_road(), [track_along("a", xy, valid=valid)])
    with pytest.raises(SceneError, match="no track 'b'"):
        candidate_paths(scene, "b", 0)
    with pytest.raises(SceneError, match="not observed at t_index 5"):
        candidate_paths(scene, "a", 5)
    with pytest.raises(SceneError, match="outside"):
        candidate_paths(scene, "a", 20)
