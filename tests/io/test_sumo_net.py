import subprocess
import warnings

import numpy as np
import pytest
import shapely

from lonplan.datagen.sumo_tools import sumo_binary
from lonplan.errors import DataFormatError
from lonplan.io.av2_map import read_av2_map, write_av2_map
from lonplan.io.sumo_net import hole_free_polygons, lane_boundaries, read_sumo_net
from lonplan.map.lane_map import LaneKind

LANE_WIDTH_M = 3.2  # netgenerate's default


def _netgenerate(path, *args):
    subprocess.run(
        [str(sumo_binary("netgenerate")), "--seed", "1", "--no-internal-links", "false",
         "--no-turnarounds", "true", *args, "-o", str(path)],
        check=True, capture_output=True,
    )  # fmt: skip
    return path


@pytest.fixture(scope="module")
def grid_net(tmp_path_factory):
    path = tmp_path_factory.mktemp("net") / "grid.net.xml"
    return _netgenerate(path, "--grid", "--grid.number", "3", "--grid.length", "100", "-L", "2")


@pytest.fixture(scope="module")
def grid_map(grid_net):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the reader's references must all resolve
        return read_sumo_net(grid_net)


def test_every_vehicle_lane_is_read_with_its_sumo_id(grid_net, grid_map):
    import sumolib

    net = sumolib.net.readNet(str(grid_net), withInternal=True)
    expected = {lane.getID() for edge in net.getEdges() for lane in edge.getLanes()}
    assert set(grid_map.lane_ids) == expected
    assert grid_map.map_id == "grid"
    assert any(lid.startswith(":") for lid in expected)


def test_internal_lanes_are_intersection_lanes_between_normal_lanes(grid_map):
    internal = [lane for lane in grid_map.lanes.values() if lane.lane_id.startswith(":")]
    normal = [lane for lane in grid_map.lanes.values() if not lane.lane_id.startswith(":")]
    assert internal and all(lane.is_intersection for lane in internal)
    assert not any(lane.is_intersection for lane in normal)
    for lane in internal:
        assert lane.successors and lane.predecessors, lane.lane_id
        # Following internal lanes always reaches a normal lane.
        nxt = lane
        for _ in range(5):
            if not nxt.lane_id.startswith(":"):
                break
            nxt = grid_map.lane(nxt.successors[0])
        assert not nxt.lane_id.startswith(":")
    for lane in grid_map.lanes.values():
        for succ in lane.successors:
            assert lane.lane_id in grid_map.lane(succ).predecessors


def test_junction_entries_give_way_as_the_net_file_says(grid_net, grid_map):
    """yields_to follows the file: a major link ('M') gives way to no one, a minor one ('m')
    to the via lanes its <request> response names, all of them foes in its junction."""
    import xml.etree.ElementTree as ET

    root = ET.parse(grid_net).getroot()
    entries = {
        c.get("via"): c.get("state")
        for c in root.iter("connection")
        if c.get("via") and not c.get("from").startswith(":")
    }
    assert set(entries.values()) == {"M", "m"}
    by_lane = {}  # incoming lane -> its connections' via lanes, in file order
    for c in root.iter("connection"):
        if c.get("via") and not c.get("from").startswith(":"):
            by_lane.setdefault(f"{c.get('from')}_{c.get('fromLane')}", []).append(c.get("via"))
    vias = {}  # junction -> its links' via lanes by link index (incoming lanes in order)
    requests = {}
    for junction in root.iter("junction"):
        if junction.get("type") == "priority":
            incoming = junction.get("incLanes").split()
            vias[junction.get("id")] = [v for lane in incoming for v in by_lane.get(lane, [])]
            requests[junction.get("id")] = {
                int(r.get("index")): (r.get("response"), r.get("foes"))
                for r in junction.iter("request")
            }
    checked = 0
    for via, state in entries.items():
        junction = via[1:].rsplit("_", 2)[0]
        lanes = vias[junction]
        response, foes = requests[junction][lanes.index(via)]
        expected = {lanes[j] for j in range(len(lanes)) if response[-(j + 1)] == "1"}
        got = grid_map.lane(via).yields_to
        assert set(got) == expected, via
        assert (state == "M") == (not got), via
        assert all(foes[-(lanes.index(x) + 1)] == "1" for x in got)
        checked += 1
    assert checked == len(entries) > 40
    normal = [lane for lane in grid_map.lanes.values() if not lane.is_intersection]
    assert not any(lane.yields_to for lane in normal)


def test_the_graph_branches_at_junctions(grid_map):
    assert grid_map.has_branches()
    forks = [lane for lane in grid_map.lanes.values() if len(lane.successors) > 1]
    assert all(not lane.is_intersection for lane in forks)
    assert all(grid_map.lane(s).is_intersection for lane in forks for s in lane.successors)


def test_neighbours_follow_sumo_lane_indices(grid_map):
    lane0, lane1 = grid_map.lane("A0A1_0"), grid_map.lane("A0A1_1")
    assert lane0.left_neighbor == "A0A1_1" and lane0.right_neighbor is None
    assert lane1.right_neighbor == "A0A1_0" and lane1.left_neighbor is None


def test_boundaries_are_a_lane_width_apart(grid_map):
    widths = np.concatenate([lane.width_m for lane in grid_map.lanes.values()])
    assert np.median(widths) == pytest.approx(LANE_WIDTH_M, abs=0.01)
    straight = grid_map.lane("A0A1_0")
    np.testing.assert_allclose(straight.width_m, LANE_WIDTH_M, atol=1e-6)
    # The left boundary lies to the left of the driving direction.
    d = straight.centerline_m[-1] - straight.centerline_m[0]
    off = straight.left_boundary_m[0] - straight.centerline_m[0]
    assert d[0] * off[1] - d[1] * off[0] > 0


def test_speed_limits_and_kinds(grid_map):
    assert grid_map.lane("A0A1_0").speed_limit_mps == pytest.approx(13.89)
    assert {lane.kind for lane in grid_map.lanes.values()} == {LaneKind.VEHICLE}


def test_drivable_area_covers_the_lanes_and_has_no_holes(grid_map):
    assert grid_map.drivable_areas
    assert all(not p.interiors for p in grid_map.drivable_areas)
    area = shapely.union_all(grid_map.drivable_areas)
    pts = np.vstack([lane.stations_xy_m for lane in grid_map.lanes.values()])
    assert shapely.contains_xy(area.buffer(1e-6), pts[:, 0], pts[:, 1]).mean() > 0.999
    # The blocks between the streets are not drivable.
    assert not area.contains(shapely.Point(50.0, 50.0))


def test_sidewalks_are_skipped_and_bike_lanes_are_bike_lanes(tmp_path):
    import sumolib

    path = _netgenerate(
        tmp_path / "ped.net.xml", "--grid", "--grid.number", "2", "--sidewalks.guess", "true",
        "--bikelanes.guess", "true",
    )  # fmt: skip
    lane_map = read_sumo_net(path)
    net = sumolib.net.readNet(str(path), withInternal=True)
    sidewalks = {
        lane.getID() for e in net.getEdges() for lane in e.getLanes()
        if lane.getPermissions() <= {"pedestrian"}
    }  # fmt: skip
    assert sidewalks and not sidewalks & set(lane_map.lane_ids)
    kinds = {lane.kind for lane in lane_map.lanes.values()}
    assert LaneKind.BIKE in kinds and LaneKind.VEHICLE in kinds


def test_round_trip_through_the_av2_map_layout(grid_map, tmp_path):
    path = tmp_path / "log_map_archive_grid.json"
    write_av2_map(grid_map, path)
    back = read_av2_map(path, strict=True)
    assert back.lane_ids == grid_map.lane_ids
    for lid, lane in grid_map.lanes.items():
        other = back.lane(lid)
        assert other.successors == lane.successors and other.predecessors == lane.predecessors
        assert (other.left_neighbor, other.right_neighbor) == (
            lane.left_neighbor,
            lane.right_neighbor,
        )
        assert other.is_intersection == lane.is_intersection and other.kind == lane.kind
        assert other.speed_limit_mps == pytest.approx(lane.speed_limit_mps, abs=1e-3)
        np.testing.assert_allclose(other.centerline_m, lane.centerline_m, atol=1e-3)
    assert len(back.drivable_areas) == len(grid_map.drivable_areas)


def test_lane_boundaries_are_offset_and_bounded_at_sharp_corners():
    straight = np.array([[0.0, 0.0], [10.0, 0.0]])
    left, right = lane_boundaries(straight, 3.0)
    np.testing.assert_allclose(left, [[0, 1.5], [10, 1.5]])
    np.testing.assert_allclose(right, [[0, -1.5], [10, -1.5]])
    corner = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])  # a left turn of 90 degrees
    left, right = lane_boundaries(corner, 2.0)
    np.testing.assert_allclose(left[1], [9.0, 1.0])
    np.testing.assert_allclose(right[1], [11.0, -1.0])
    hairpin = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 0.1]])
    left, right = lane_boundaries(hairpin, 2.0)
    assert np.all(np.linalg.norm(left - hairpin, axis=1) <= 2.0 + 1e-9)
    assert np.isfinite(left).all() and np.isfinite(right).all()


def test_hole_free_polygons_cut_holes_open():
    ring = shapely.box(0, 0, 10, 10).difference(shapely.box(3, 3, 7, 7))
    pieces = hole_free_polygons(ring)
    assert len(pieces) >= 2 and all(not p.interiors for p in pieces)
    assert shapely.union_all(pieces).area == pytest.approx(ring.area)
    sliver = shapely.box(0, 0, 10, 10).difference(shapely.box(5, 5, 5.001, 5.001))
    assert len(hole_free_polygons(sliver)) == 1


@pytest.mark.parametrize(
    "content", [None, "<net><edge id='x'", "not xml"], ids=["missing", "truncated", "text"]
)
def test_bad_files_raise_data_format_errors(tmp_path, content):
    path = tmp_path / "bad.net.xml"
    if content is not None:
        path.write_text(content)
    with pytest.raises(DataFormatError, match=r"bad\.net\.xml"):
        read_sumo_net(path)
