import dataclasses

import numpy as np
import pytest

from lonplan.config import ReachLevels
from lonplan.errors import ConfigError
from lonplan.sim.episode import SimConfig
from lonplan.sim.metrics import EPISODE_KEYS, episode_metrics
from tests.sim.conftest import short_config


def test_config_checks():
    with pytest.raises(ConfigError, match="predictor"):
        SimConfig(predictor="nope")
    with pytest.raises(ConfigError, match="multiple"):
        SimConfig(duration_s=2.05)
    with pytest.raises(ConfigError, match="network"):
        SimConfig(network="ring")
    assert SimConfig().plan_every_steps == 2  # 5 Hz
    assert SimConfig(network="mixed").episode_id(4) == "spider-0-00004"


def test_the_reach_levels_go_to_the_settings_and_the_planner():
    from lonplan.sim.drivers import make_driver

    levels = ReachLevels.parse("0.3,0.85,0.05")
    config = SimConfig(predictor="lon", reach_levels=levels)
    assert config.to_json()["reach_levels"] == {"nominal": 0.3, "late": 0.85, "early": 0.05}
    assert config.traffic_key() == SimConfig().traffic_key()  # compared with the design's
    driver = make_driver("lon", reach_levels=levels)
    assert driver.reach_levels == levels  # type: ignore[attr-defined]


def test_sumo_reference_episode(sumo_trace):
    trace = sumo_trace
    assert len(trace.time_s) == 21  # 2 s at 0.1 s, both ends
    np.testing.assert_allclose(np.diff(trace.time_s), 0.1, atol=1e-6)
    assert len(trace.cycles) == 10  # 5 Hz
    assert all(c.has_trajectory for c in trace.cycles)
    assert trace.progress_m[-1] > 0 and np.all(np.diff(trace.progress_m) >= 0)
    assert trace.snapshots[0].ids[0] == trace.sdv_id
    assert trace.timings_s["total"] > 0


def test_sumo_hands_the_sdv_over_calm_and_outside_a_junction(sumo_trace, grid_inputs):
    _, lane_map = grid_inputs
    lane = lane_map.lanes[sumo_trace.snapshots[0].lane_ids[0]]
    assert not lane.is_intersection
    # SUMO drives the SDV within the planner's acceleration (2 m/s^2), without dawdling
    accel = np.diff(sumo_trace.sdv_speed_mps) / 0.1
    assert accel.max() <= 2.0 + 1e-6
    with pytest.raises(ConfigError, match="handover_lane_left_s"):
        SimConfig(handover_lane_left_s=0.0)


def test_cached_inputs_are_reused(inputs_cache, sumo_trace, monkeypatch):
    from lonplan.datagen.networks import NetworkKind
    from lonplan.sim import sumo

    def boom(*args, **kwargs):
        raise AssertionError("built again")

    (folder,) = [p for p in inputs_cache.iterdir() if not p.name.startswith(".")]
    assert folder.name.startswith("grid-3-00000-assertive")
    monkeypatch.setattr(sumo, "build_inputs", boom)
    inputs = sumo.cached_inputs(
        inputs_cache, folder.name, 3, 0, NetworkKind.GRID, 0.0, sumo.ASSERTIVE
    )
    assert inputs.net_path == folder / "sumo.net.xml" and inputs.routes_path.is_file()


def test_the_spiders_unregulated_centre_gets_the_drawn_control(tmp_path):
    # netgenerate builds a spider's centre A1 unregulated whatever control it is asked for;
    # the closed loop gives it the episode's drawn one and keeps the rest of the network.
    import warnings

    from lonplan.datagen.networks import NetworkKind
    from lonplan.errors import MapWarning
    from lonplan.io.sumo_net import read_sumo_net
    from lonplan.sim import sumo

    def junctions(net):
        import xml.etree.ElementTree as ET

        root = ET.parse(net).getroot()
        types = {j.get("id"): j.get("type") for j in root.iter("junction")}
        return types, len(root.findall("connection"))

    kept = sumo.build_inputs(
        7, 74, NetworkKind.SPIDER, 30.0, sumo.ASSERTIVE, tmp_path / "a", 1.0, False
    )
    fixed = sumo.build_inputs(7, 74, NetworkKind.SPIDER, 30.0, sumo.ASSERTIVE, tmp_path / "b")
    assert fixed.network == kept.network and fixed.network.junction_type == "right_before_left"
    (kept_types, kept_connections), (types, connections) = map(
        junctions, (kept.net_path, fixed.net_path)
    )
    assert sumo.unregulated_junctions(kept.net_path) == ["A1"]
    assert sumo.unregulated_junctions(fixed.net_path) == []
    assert types == {**kept_types, "A1": "right_before_left"} and connections == kept_connections
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        lanes = [read_sumo_net(i.net_path).lane_ids for i in (kept, fixed)]
    assert lanes[0] == lanes[1]


def test_the_planner_stops_at_a_red_light_that_a_blind_driver_runs(inputs_cache):
    # Grid episode 0 of seed 3 has traffic lights; its SDV meets a red at C2B2_2's end.
    from lonplan.sim.drivers import ConstantSpeedDriver
    from lonplan.sim.episode import run_episode

    config = short_config(predictor="cv", duration_s=10.0)
    blind = run_episode(
        config, 0, driver=ConstantSpeedDriver(8.0), inputs_cache=inputs_cache
    )  # fmt: skip
    assert [lane for lane, _ in blind.red_light_events] == ["C2B2_2"]
    trace = run_episode(config, 0, inputs_cache=inputs_cache)
    assert trace.red_light_events == ()
    assert {s.lane_ids[0] for s in trace.snapshots} == {"C2B2_2"}  # it waits on its lane
    assert trace.sdv_speed_mps[-1] < 0.5 and all(c.has_trajectory for c in trace.cycles)
    assert episode_metrics(trace, config)["red_lights"] == 0


def test_controlled_episode_moves_the_sdv_where_asked(constant_speed_trace, sumo_trace):
    trace = constant_speed_trace
    assert trace.sdv_id == sumo_trace.sdv_id  # same seed, same traffic, same SDV
    assert all(c.has_trajectory for c in trace.cycles)
    assert all(m is not None for m in trace.motions)
    # after the first step the SDV drives at the commanded 6 m/s, along its route
    np.testing.assert_allclose(trace.sdv_speed_mps[2:], 6.0, atol=1e-6)
    step = np.linalg.norm(np.diff(trace.sdv_xy_m, axis=0), axis=1)[2:]
    np.testing.assert_allclose(step, 0.6, atol=0.05)
    assert trace.progress_m[-1] == pytest.approx(np.sum(step) + 0.6 * 2, abs=1.5)
    assert trace.on_drivable.all()


def test_the_sdv_keeps_its_commanded_speed_into_junctions(inputs_cache):
    # SUMO reports speed 0 for one step where a moveToXY-driven vehicle enters some
    # junctions (this one: junction C4 of the spider, at 12 m/s); the SDV's recorded (and
    # planned-from) speed is the one lonplan gave it.
    from lonplan.sim.drivers import ConstantSpeedDriver
    from lonplan.sim.episode import run_episode

    config = short_config(network="spider", predictor="constant_speed", duration_s=15.0)
    trace = run_episode(config, 2, driver=ConstantSpeedDriver(12.0), inputs_cache=inputs_cache)
    lanes = [snap.lane_ids[0] for snap in trace.snapshots]
    assert ":C4_2_0" in lanes[2:]  # the junction lane where SUMO reported 0
    np.testing.assert_allclose(trace.sdv_speed_mps[2:], 12.0, atol=1e-6)


def test_episode_metrics_keys_and_values(constant_speed_trace):
    config = short_config(predictor="constant_speed")
    m = episode_metrics(constant_speed_trace, config)
    assert set(m) == set(EPISODE_KEYS)
    assert m["steps"] == 21 and m["plan_cycles"] == 10
    assert m["cycles_with_trajectory"] == 10
    assert 0.0 <= m["comfort_step_share"] <= 1.0
    assert 0.0 <= m["min_ttc_s"] <= config.ttc_horizon_s
    assert m["distance_km"] > 0
    assert len(m["near_miss_events"]) == m["near_misses"]
    assert len(m["near_miss_lanes_events"]) == m["near_misses_lanes"]
    # each event names its actor and time, for tracing it
    traced = dataclasses.replace(
        constant_speed_trace,
        near_miss_events=(("7", 1.25), ("9", 1.5)),
        near_miss_lanes_events=(("9", 1.5),),
    )
    m = episode_metrics(traced, config)
    assert m["near_misses"] == 2 and m["near_misses_lanes"] == 1
    assert m["near_miss_events"] == [
        {"time_s": 1.25, "actor_id": "7"},
        {"time_s": 1.5, "actor_id": "9"},
    ]
    assert m["near_miss_lanes_events"] == [{"time_s": 1.5, "actor_id": "9"}]


def test_planner_episode_returns_a_trajectory_every_cycle(planner_trace, sumo_trace):
    trace = planner_trace
    assert trace.sdv_id == sumo_trace.sdv_id
    assert len(trace.cycles) == 10
    assert all(c.has_trajectory for c in trace.cycles), [c.reason for c in trace.cycles]
    assert not [c for c in trace.cycles if c.status == "error"]
    assert all(c.solve_time_s is not None and c.solve_time_s >= 0 for c in trace.cycles)
    # the solves' CPU time is recorded beside their wall time, and cannot exceed it by much
    cpu = np.array([c.solve_cpu_s for c in trace.cycles], dtype=float)
    wall = np.array([c.solve_time_s for c in trace.cycles], dtype=float)
    assert (cpu > 0).all() and (cpu <= wall + 2e-3).all()
    assert all(m is not None for m in trace.motions)
    # the SDV is where the plans put it: speeds are the plans' (finite, >= 0)
    assert np.isfinite(trace.sdv_speed_mps).all() and (trace.sdv_speed_mps >= 0).all()


@pytest.mark.slow
@pytest.mark.parametrize("predictor", ["lon", "oracle"])
def test_a_full_episode_with_the_planner(predictor):
    from lonplan.sim.episode import run_episode

    config = SimConfig(network="spider", predictor=predictor, seed=0)
    trace = run_episode(config, 0)
    m = episode_metrics(trace, config)
    assert m["plan_cycles"] == 100 and m["cycles_with_trajectory"] == 100
    assert m["steps"] == 201


@pytest.mark.slow
def test_the_oracle_fed_sdv_keeps_its_lane_rather_than_change_into_a_car(inputs_cache):
    # Grid episode 68 of the README's comparison (seed 7): the SDV's route needs the right
    # lane, where car 114 drives just ahead of it. Before 86bc156 the lane change's relaxed
    # plan, 15 m into 114's bound, won over the own lane's stop at its end: the SDV
    # changed lanes into the car at 4.1 s (14.5 against 12.5 m/s, at fault).
    from lonplan.sim.episode import run_episode

    config = SimConfig(network="grid", predictor="oracle", seed=7)
    m = episode_metrics(run_episode(config, 68, inputs_cache=inputs_cache), config)
    assert m["collisions"] == 0 and m["cycles_with_trajectory"] == m["plan_cycles"] == 100
    assert m["progress_m"] > 150.0  # it changes lanes behind the car, and drives on


@pytest.mark.slow
def test_the_sdv_does_not_turn_round_onto_a_later_pass_of_its_looping_route(inputs_cache):
    # Random episode 58 of the README's comparison (seed 7): the SDV's route comes back
    # through a junction that it crosses. Before 5e9e3af SUMO's moveToXY mapped the SDV
    # onto the later pass there, and the route lanes built from that led it back the way
    # it came: the heading turned by 2.4 rad within a step, 109.9 m of progress.
    from lonplan.sim.episode import run_episode

    config = SimConfig(network="random", predictor="cv", seed=7)
    m = episode_metrics(run_episode(config, 58, inputs_cache=inputs_cache), config)
    heading = np.asarray(m["trace"]["heading_rad"])
    turn = np.abs((np.diff(heading) + np.pi) % (2.0 * np.pi) - np.pi)
    assert m["route_overrides"] > 0 and turn.max() < 0.5
    assert m["progress_m"] > 150.0


def test_route_progress_arrives_at_the_route_end():
    from lonplan.sim.episode import RouteProgress
    from lonplan.sim.routes import LaneChain

    line = np.stack([np.linspace(0.0, 30.0, 31), np.zeros(31)], axis=1)
    chain = LaneChain(("A",), line, np.linspace(0.0, 30.0, 31), np.zeros(31, dtype=np.int64))
    progress = RouteProgress(chain, np.array([5.0, 0.3]))
    assert progress.update(np.array([20.0, -0.2])) == pytest.approx(15.0)
    assert not progress.arrived
    assert progress.update(np.array([10.0, 0.0])) == pytest.approx(15.0)  # never decreases
    progress.update(np.array([29.5, 0.0]))
    assert progress.arrived


def test_a_lane_change_is_due_where_the_route_leaves_the_lane_on_its_edge():
    from lonplan.sim.episode import _changes_lanes
    from lonplan.sim.routes import LaneChain

    none = np.zeros(0)
    chain = LaneChain(("B_1", ":K_1_0", "D_0"), np.zeros((0, 2)), none, none.astype(np.int64))
    assert _changes_lanes(chain, "B_0")
    assert not _changes_lanes(chain, "B_1")  # on the lane that leads on
    assert not _changes_lanes(chain, ":K_0_0")  # inside a junction: no lane change there
    assert not _changes_lanes(chain, ":K_1_1")  # not even beside the chain's internal lane
    assert not _changes_lanes(chain, "X_0")  # an edge the chain does not hold


def test_only_contacts_the_driver_made_are_collision_events():
    from lonplan.sim.episode import _collision_events

    ids = ("a", "b", "c")
    hits = np.array([True, True, True])
    # a: touching since the step before; b: new contact; c: appeared in contact (inserted)
    assert _collision_events(ids, hits, touching={"a"}, seen={"a", "b"}) == [1]
    # at the handover nothing was seen before: no contact there is the driver's
    assert _collision_events(ids, hits, touching=set(), seen=set()) == []
    assert _collision_events(ids, np.zeros(3, bool), touching=set(), seen=set(ids)) == []


def test_the_handover_waits_until_no_actor_is_within_the_ttc_threshold(inputs_cache):
    # Episode 8 of the spider comparison (seed 7): clear of junctions at once, but SUMO
    # hands over its SDV braking 1.49 s (TTC) behind a car; the wait lets the gap open.
    from lonplan.sim.episode import run_episode

    config = SimConfig(network="spider", seed=7, predictor="sumo", duration_s=0.5)
    trace = run_episode(config, 8, inputs_cache=inputs_cache)
    assert trace.handover_safe and 0.0 < trace.handover_wait_s < 2.0
    assert trace.min_ttc_s[0] >= 1.5 and trace.min_ttc_lanes_s[0] >= 1.5
    at_once = dataclasses.replace(config, handover_min_ttc_s=0.1)
    trace = run_episode(at_once, 8, inputs_cache=inputs_cache)
    assert trace.handover_safe and trace.handover_wait_s == 0.0
    assert trace.min_ttc_s[0] < 1.5
    with pytest.raises(ConfigError, match="handover_min_ttc_s"):
        SimConfig(handover_min_ttc_s=-1.0)
