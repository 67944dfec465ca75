"""The history buffer's scenes: which vehicles the planner sees, with which history."""

from __future__ import annotations

import numpy as np

from lonplan.scene import ActorKind
from lonplan.sim.episode import SimConfig
from lonplan.sim.world import HistoryBuffer, Snapshot
from tests.synthetic import two_lane_road


def _snapshot(time_s: float, xs: list[float], ids: tuple[str, ...]) -> Snapshot:
    """The SDV (first) and cars along y = 0 at ``xs``; all at 10 m/s along x."""
    a = len(ids)
    return Snapshot(
        time_s=time_s,
        ids=ids,
        type_ids=("car",) * a,
        center_m=np.stack([np.asarray(xs), np.zeros(a)], axis=1),
        heading_rad=np.zeros(a),
        speed_mps=np.full(a, 10.0),
        velocity_mps=np.tile([10.0, 0.0], (a, 1)),
        length_m=np.full(a, 4.5),
        width_m=np.full(a, 1.8),
        lane_ids=("a",) * a,
        route_index=np.zeros(a, dtype=np.int64),
    )


def test_a_scene_holds_the_vehicles_within_its_radius_now_with_their_history():
    buffer = HistoryBuffer(history_s=0.2)
    # Car "far" comes from 95 m to 75 m; car "gone" leaves from 70 m to 90 m.
    buffer.push(_snapshot(0.0, [0.0, 95.0, 70.0], ("sdv", "far", "gone")))
    buffer.push(_snapshot(0.1, [0.0, 85.0, 80.5], ("sdv", "far", "gone")))
    buffer.push(_snapshot(0.2, [0.0, 75.0, 90.0], ("sdv", "far", "gone")))
    scene = buffer.scene("s", two_lane_road(), {"car": ActorKind.VEHICLE}, radius_m=80.0)
    assert scene.sdv_id == "sdv"
    assert set(scene.tracks) == {"sdv", "far"}  # within 80 m of the SDV at the last step
    np.testing.assert_array_equal(scene.tracks["far"].valid, [True, True, True])
    np.testing.assert_allclose(scene.tracks["far"].xy_m[:, 0], [95.0, 85.0, 75.0])
    np.testing.assert_allclose(scene.timestamps_s, [0.0, 0.1, 0.2])
    everyone = buffer.scene("s", two_lane_road(), {"car": ActorKind.VEHICLE})
    assert set(everyone.tracks) == {"sdv", "far", "gone"}


def test_a_vehicle_enters_the_scene_with_its_full_history():
    # Read 50 m before it is predicted: at 60 km/h the history buffer's 3 s (LON was trained
    # on full histories).
    config = SimConfig()
    assert config.radius_m - config.scene_radius_m >= config.history_s * 60.0 / 3.6


def test_the_sdv_drives_calm_on_a_type_of_its_own_not_on_vehicle_parameters(grid_inputs, tmp_path):
    # A vehicle's own parameters (vehicle.setAccel...) give it a type "<type>@<vehicle>",
    # and libsumo then does not always repeat the simulation once the process has run
    # others: the SDV's calm limits sit on a copied type.
    from lonplan.sim.sumo import sumo_api, sumo_command
    from lonplan.sim.world import SumoWorld, base_type_id

    inputs, lane_map = grid_inputs
    api, _ = sumo_api()
    command = sumo_command(inputs, 40.0, tmp_path / "collisions.xml")
    with SumoWorld(api, command, lane_map, inputs.types, 100.0) as world:
        world.step(200)
        sdv = world.choose_sdv(50.0)
        assert sdv is not None
        base = api.vehicle.getTypeID(sdv)
        world.set_sdv(sdv, controlled=False, calm=(2.0, 3.5))
        world.step()
        calm = api.vehicle.getTypeID(sdv)
        assert calm == f"{base}@calm" and base_type_id(calm) == base
        assert api.vehicletype.getAccel(calm) == 2.0 and api.vehicletype.getDecel(calm) == 3.5
        assert api.vehicletype.getImperfection(calm) == 0.0
        assert api.vehicle.getSpeedFactor(sdv) == 1.0
        assert not [t for t in api.vehicletype.getIDList() if t.endswith(f"@{sdv}")]
