import numpy as np
import pytest

from lonplan.datagen.traffic import (
    FcdColumns,
    count_collisions,
    fcd_to_tracks,
    read_fcd,
    vehicle_types,
    write_vehicle_types,
)
from lonplan.errors import SimulationError
from lonplan.scene import ActorKind


def _types():
    return {t.type_id: t for t in vehicle_types(np.random.default_rng(0))}


def _fcd(rows):
    """rows: (time, id, type, x, y, angle, speed)."""
    t, vid, typ, x, y, angle, speed = zip(*rows, strict=True)
    return FcdColumns(
        time_s=np.array(t, float), vehicle_id=np.array(vid), type_id=np.array(typ),
        front_xy_m=np.stack([x, y], axis=1).astype(float), angle_deg=np.array(angle, float),
        speed_mps=np.array(speed, float),
    )  # fmt: skip


def test_front_bumper_and_compass_angle_become_center_and_math_heading():
    types = _types()
    length = types["car_sedan"].length_m
    rows = [(10.0 + 0.1 * k, "v", "car_sedan", 100.0 + k, 50.0, 90.0, 10.0) for k in range(5)]
    rows += [(10.0 + 0.1 * k, "w", "car_sedan", 0.0, 20.0 + k, 0.0, 10.0) for k in range(5)]
    tracks, vclass = fcd_to_tracks(_fcd(rows), types, start_s=10.0, num_steps=5)
    by_id = {t.track_id: t for t in tracks}
    east, north = by_id["v"], by_id["w"]
    np.testing.assert_allclose(east.heading_rad, 0.0, atol=1e-12)
    np.testing.assert_allclose(east.xy_m[:, 0], 100.0 + np.arange(5) - length / 2)
    np.testing.assert_allclose(north.heading_rad, np.pi / 2)
    np.testing.assert_allclose(north.xy_m[:, 1], 20.0 + np.arange(5) - length / 2)
    np.testing.assert_allclose(east.velocity_mps, [[10.0, 0.0]] * 5, atol=1e-9)
    assert east.length_m == length and vclass == {"v": "passenger", "w": "passenger"}


def test_lateral_motion_enters_the_velocity():
    rows = [(0.1 * k, "v", "car_sedan", 1.0 * k, 0.1 * k, 90.0, 10.0) for k in range(6)]
    (track,), _ = fcd_to_tracks(_fcd(rows), _types(), start_s=0.0, num_steps=6)
    np.testing.assert_allclose(track.velocity_mps[:, 1], 1.0, atol=1e-9)  # 0.1 m per 0.1 s
    np.testing.assert_allclose(track.velocity_mps[:, 0], 10.0)


def test_gaps_and_jumps_split_a_track():
    steps = [0, 1, 2, 4, 5, 6, 7]  # a gap after step 2
    xs = [0.0, 1.0, 2.0, 4.0, 5.0, 40.0, 41.0]  # a jump of 35 m after step 5
    rows = [(0.1 * k, "v", "bus", x, 0.0, 90.0, 10.0) for k, x in zip(steps, xs, strict=True)]
    tracks, vclass = fcd_to_tracks(_fcd(rows), _types(), start_s=0.0, num_steps=8)
    assert [t.track_id for t in tracks] == ["v#1", "v#2", "v#3"]
    assert [t.valid_indices().tolist() for t in tracks] == [[0, 1, 2], [4, 5], [6, 7]]
    assert all(t.kind is ActorKind.BUS for t in tracks) and set(vclass.values()) == {"bus"}


def test_rows_outside_the_window_are_dropped_and_unknown_types_raise():
    rows = [(0.1 * k, "v", "motorcycle", k, 0.0, 90.0, 10.0) for k in range(10)]
    (track,), _ = fcd_to_tracks(_fcd(rows), _types(), start_s=0.3, num_steps=4)
    assert track.valid.all() and track.kind is ActorKind.MOTORCYCLIST
    with pytest.raises(SimulationError, match="'spaceship'"):
        fcd_to_tracks(_fcd([(0.0, "v", "spaceship", 0, 0, 0, 0)]), _types(), 0.0, 1)


def test_vehicle_types_cover_the_classes_and_vary_by_seed(tmp_path):
    a, b = vehicle_types(np.random.default_rng(1)), vehicle_types(np.random.default_rng(2))
    assert {t.vclass for t in a} >= {"passenger", "truck", "delivery", "bus", "motorcycle"}
    assert sum(t.probability for t in a) == pytest.approx(1.0)
    assert [t.length_m for t in a] != [t.length_m for t in b]
    write_vehicle_types(a, tmp_path / "types.add.xml")
    text = (tmp_path / "types.add.xml").read_text()
    assert text.count("<vType ") == len(a) and "vTypeDistribution" in text


def test_fcd_xml_is_read_like_parquet(tmp_path):
    path = tmp_path / "fcd.xml"
    path.write_text(
        '<fcd-export><timestep time="1.00">'
        '<vehicle id="a" x="1.5" y="2.5" angle="90.00" type="car_sedan" speed="3.00"/>'
        '<vehicle id="b" x="4.0" y="5.0" angle="0.00" type="bus" speed="0.00"/>'
        '</timestep><timestep time="1.10"/></fcd-export>'
    )
    fcd = read_fcd(path)
    assert fcd.vehicle_id.tolist() == ["a", "b"] and fcd.type_id.tolist() == ["car_sedan", "bus"]
    np.testing.assert_allclose(fcd.front_xy_m, [[1.5, 2.5], [4.0, 5.0]])
    np.testing.assert_allclose(fcd.time_s, [1.0, 1.0])
    with pytest.raises(SimulationError, match="no FCD"):
        read_fcd(tmp_path / "missing.parquet")


def test_collisions_are_counted_by_time_and_type(tmp_path):
    path = tmp_path / "collisions.xml"
    path.write_text(
        '<collisions><collision time="5.0" type="collision"/>'
        '<collision time="25.0" type="junction"/><collision time="26.0" type="collision"/>'
        "</collisions>"
    )
    counts = count_collisions(path, since_s=20.0)
    assert (counts.total, counts.recorded, counts.recorded_junction) == (3, 2, 1)
    assert count_collisions(tmp_path / "none.xml", 0.0).total == 0
