"""CommonRoad reader: the 2018b samples against their XML, a 2020a file, and the optional extra."""

from __future__ import annotations

import sys
import warnings
from xml.etree import ElementTree

import numpy as np
import pytest

from lonplan.errors import DataFormatError
from lonplan.io.commonroad import read_commonroad
from lonplan.map.lane_map import LaneKind
from lonplan.scene import ActorKind
from tests.io.commonroad_xml import scenario_2020a

pytest.importorskip("commonroad", reason="needs lonplan[commonroad]")

SAMPLES = [
    pytest.param("commonroad/USA_US101-23_1_T-1.xml", id="cr-us101"),
    pytest.param("commonroad/USA_Lanker-2_9_T-1.xml", id="cr-lanker"),
]


def _refs(node: ElementTree.Element, tag: str) -> set[str]:
    return {e.get("ref", "") for e in node.findall(tag)}


@pytest.mark.parametrize("sample", SAMPLES)
def test_lanelets_match_the_xml(real_scene, data_dir, sample):
    [scene], _ = real_scene(sample)
    root = ElementTree.parse(data_dir / sample).getroot()
    lanelets = root.findall("lanelet")
    assert len(scene.map) == len(lanelets)
    for node in lanelets:
        lane = scene.map.lane(node.get("id", ""))
        assert set(lane.successors) == _refs(node, "successor")
        assert set(lane.predecessors) == _refs(node, "predecessor")
        for side, neighbor in (("Left", lane.left_neighbor), ("Right", lane.right_neighbor)):
            adjacent = node.find(f"adjacent{side}")
            same = adjacent is not None and adjacent.get("drivingDir") == "same"
            assert neighbor == (adjacent.get("ref") if same else None)
        limit = node.findtext("speedLimit")
        assert lane.speed_limit_mps == (None if limit is None else pytest.approx(float(limit)))
        left = [
            [float(p.findtext("x", "")), float(p.findtext("y", ""))] for p in node.iter("point")
        ]
        assert np.allclose(lane.left_boundary_m[0], left[0])


@pytest.mark.parametrize("sample", SAMPLES)
def test_obstacles_match_the_xml(real_scene, data_dir, sample):
    [scene], _ = real_scene(sample)
    root = ElementTree.parse(data_dir / sample).getroot()
    obstacles = [o for o in root.findall("obstacle") if o.findtext("role") == "dynamic"]
    assert len(scene.tracks) == len(obstacles) > 50
    dt_s = float(root.get("timeStepSize", ""))
    for node in obstacles:
        track = scene.track(node.get("id", ""))
        assert track.kind is ActorKind.VEHICLE  # all cars in these samples
        assert track.length_m == pytest.approx(float(node.findtext("shape/rectangle/length", "")))
        assert track.width_m == pytest.approx(float(node.findtext("shape/rectangle/width", "")))
        initial = node.find("initialState")
        assert initial is not None
        t0 = int(initial.findtext("time/exact", ""))
        xy0 = [float(initial.findtext(f"position/point/{k}", "")) for k in "xy"]
        assert np.allclose(track.xy_m[t0], xy0)
        assert track.valid.sum() == 1 + len(node.findall("trajectory/state"))
        speed0 = float(initial.findtext("velocity/exact", ""))
        assert track.speed_mps[t0] == pytest.approx(abs(speed0))
    assert scene.dt_s == pytest.approx(dt_s)


def test_intersections_inferred_for_2018b(real_scene):
    """2018b has no intersection elements: lanelets crossing unrelated ones are flagged."""
    [lanker], _ = real_scene("commonroad/USA_Lanker-2_9_T-1.xml")
    [us101], _ = real_scene("commonroad/USA_US101-23_1_T-1.xml")
    flagged = [lane for lane in lanker.map.lanes.values() if lane.is_intersection]
    assert 10 <= len(flagged) <= 40
    assert not any(lane.is_intersection for lane in us101.map.lanes.values())
    # The flagged lanes lie around one junction: near their mean, far from the map's ends.
    centers = np.array([lane.centerline_m.mean(axis=0) for lane in flagged])
    assert np.median(np.linalg.norm(centers - np.median(centers, axis=0), axis=1)) < 30.0


def test_2020a_file(tmp_path):
    path = tmp_path / "ZAM_Lonplan-1_1_T-1.xml"
    path.write_text(scenario_2020a())
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no MapWarning: the pedestrian lanelets are not dangling
        scene = read_commonroad(path)
    lanes = scene.map.lanes
    assert set(lanes) == {"1", "2", "3", "4", "5"}  # no sidewalk 6, no crosswalk 7
    assert len(scene.map.crosswalks) == 1
    assert scene.map.crosswalks[0].area == pytest.approx(3.0 * 14.0)
    assert [lane_id for lane_id, lane in lanes.items() if lane.is_intersection] == ["2"]
    assert (lanes["1"].left_neighbor, lanes["1"].right_neighbor) == (None, "4")  # 3 is opposite
    assert (lanes["4"].left_neighbor, lanes["4"].right_neighbor) == ("1", "5")
    assert (lanes["5"].left_neighbor, lanes["5"].right_neighbor) == ("4", None)  # 6 is a sidewalk
    assert {k: v.kind for k, v in lanes.items() if v.kind is not LaneKind.VEHICLE} == {
        "4": LaneKind.BUS,
        "5": LaneKind.BIKE,
    }
    assert lanes["1"].speed_limit_mps == pytest.approx(13.89)
    assert lanes["2"].speed_limit_mps is None
    assert lanes["1"].successors == ("2",) and lanes["2"].predecessors == ("1",)

    np.testing.assert_allclose(scene.timestamps_s, np.arange(11) * 0.1)
    assert scene.sdv_id is None and "500" not in scene.tracks  # the planning problem
    assert set(scene.tracks) == {"300", "301", "302", "400"}  # no road boundary 401
    bike, walker, car, parked = (scene.track(i) for i in ("300", "301", "302", "400"))
    assert (bike.kind, walker.kind, car.kind, parked.kind) == (
        ActorKind.CYCLIST,
        ActorKind.PEDESTRIAN,
        ActorKind.VEHICLE,
        ActorKind.STATIC,
    )
    np.testing.assert_allclose(bike.velocity_mps, np.tile([4.0, 0.0], (11, 1)), atol=1e-9)
    assert (bike.length_m, bike.width_m) == (1.8, 0.6)
    # Point-mass states: (velocity, velocity_y) is the world velocity; heading from it.
    np.testing.assert_allclose(walker.velocity_mps[1:], np.tile([0.0, 1.2], (10, 1)), atol=1e-9)
    np.testing.assert_allclose(walker.heading_rad[1:], np.pi / 2, atol=1e-9)
    # Positions only: finite differences (1 m per 0.1 s), heading along the motion.
    np.testing.assert_allclose(car.velocity_mps[1:], np.tile([10.0, 0.0], (10, 1)), atol=1e-9)
    np.testing.assert_allclose(car.heading_rad, 0.0, atol=1e-9)
    assert parked.valid.all() and (parked.speed_mps == 0).all()
    np.testing.assert_allclose(parked.xy_m, np.tile([30.0, -1.75], (11, 1)))


def test_2020a_round_trip_matches_2018b(real_scene, data_dir, tmp_path):
    """commonroad-io's writer turns the 2018b sample into 2020a; both read the same."""
    from commonroad.common.file_reader import CommonRoadFileReader
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import FileFormat

    sample = "commonroad/USA_Lanker-2_9_T-1.xml"
    [scene_2018b], _ = real_scene(sample)
    scenario, problems = CommonRoadFileReader(str(data_dir / sample)).open()
    path = tmp_path / "USA_Lanker-2_9_T-1.xml"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "lanelet has no lanelet type"
        CommonRoadFileWriter(
            scenario, problems, "a", "b", "c", scenario.tags, file_format=FileFormat.XML
        ).write_to_file(str(path), OverwriteExistingFile.ALWAYS)
    assert 'commonRoadVersion="2020a"' in path.read_text()[:500]
    scene_2020a = read_commonroad(path)
    assert scene_2020a.scene_id == scene_2018b.scene_id
    for lane_id, lane in scene_2018b.map.lanes.items():
        other = scene_2020a.map.lane(lane_id)
        assert (other.successors, other.left_neighbor, other.right_neighbor) == (
            lane.successors,
            lane.left_neighbor,
            lane.right_neighbor,
        )
        assert (other.is_intersection, other.speed_limit_mps) == (
            lane.is_intersection,
            lane.speed_limit_mps,
        )
        np.testing.assert_allclose(other.centerline_m, lane.centerline_m, atol=1e-3)
    assert set(scene_2020a.tracks) == set(scene_2018b.tracks)
    for track_id, track in scene_2018b.tracks.items():
        other = scene_2020a.track(track_id)
        np.testing.assert_array_equal(other.valid, track.valid)
        np.testing.assert_allclose(other.xy_m, track.xy_m, atol=1e-3)
        np.testing.assert_allclose(other.velocity_mps, track.velocity_mps, atol=1e-3)


def test_missing_commonroad_io_names_the_extra(monkeypatch, data_dir):
    monkeypatch.setitem(sys.modules, "commonroad.common.file_reader", None)
    with pytest.raises(DataFormatError, match=r"pip install 'lonplan\[commonroad\]'"):
        read_commonroad(data_dir / "commonroad/USA_US101-23_1_T-1.xml")
