from contextlib import nullcontext as does_not_raise

import numpy as np
import pytest

from lonplan import MapError, MapWarning
from lonplan.map import Lane, LaneMap
from tests.synthetic import fork_map, lane_from_centerline, roundabout_map, straight

GOOD = straight(0, 10)


@pytest.mark.parametrize(
    ("centerline", "expectation"),
    [
        (GOOD, does_not_raise()),
        (
            np.array([[0.0, 0.0], [0.0, 0.0], [1e-9, 0.0]]),
            pytest.raises(MapError, match="fewer than two distinct"),
        ),
        (np.array([[0.0, 0.0], [np.nan, 1.0]]), pytest.raises(MapError, match="NaN or infinite")),
        (
            np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]),
            pytest.raises(MapError, match=r"shape \(L, 2\)"),
        ),
        ([["a", "b"], ["c", "d"]], pytest.raises(MapError, match="not a numeric array")),
    ],
    ids=["good", "one-distinct-point", "nan", "3d", "strings"],
)
def test_lane_validation(centerline, expectation):
    with expectation:
        Lane("x", centerline, GOOD + np.array([0, 1.8]), GOOD - np.array([0, 1.8]))


def test_lane_error_names_the_lane():
    with pytest.raises(MapError, match="lane 'bad-7'"):
        Lane("bad-7", GOOD, np.array([[0.0, 0.0]]), GOOD)


def test_duplicate_and_empty_maps():
    lane = lane_from_centerline("a", GOOD)
    with pytest.raises(MapError, match="duplicate lane id 'a'"):
        LaneMap([lane, lane])
    with pytest.raises(MapError, match="has no lanes"):
        LaneMap([])


def test_dangling_references_warn_or_raise_in_strict_mode():
    lanes = [lane_from_centerline("a", GOOD, successors=("ghost",), left_neighbor="nope")]
    with pytest.warns(MapWarning, match=r"a -> ghost, nope"):
        lane_map = LaneMap(lanes)
    assert lane_map.lane("a").successors == () and lane_map.lane("a").left_neighbor is None
    with pytest.raises(MapError, match="reference missing lanes"):
        LaneMap(lanes, strict=True)


def test_graph_tree_and_queries():
    lane_map = fork_map()
    assert set(lane_map.graph.successors("A")) == {"B", "C"}
    assert lane_map.has_branches()
    near = [lane_map.lane_ids[i] for i in lane_map.lanes_near(np.array([10.0, 2.5]), 2.0)]
    assert near == ["A"]
    d = lane_map.distance_to_lanes(np.array([[10.0, 0.0], [10.0, 10.0]]))
    assert d[0] == 0.0 and d[1] == pytest.approx(10.0 - 1.8)
    assert lane_map.lane("A").width_m == pytest.approx(3.6)
    with pytest.raises(MapError, match="no lane 'Z'"):
        lane_map.lane("Z")


def test_cycles_are_allowed():
    ring = roundabout_map()
    assert len(ring) == 4 and ring.graph.number_of_edges() == 4
