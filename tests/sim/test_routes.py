import numpy as np
import pytest

from lonplan.map import Lane, LaneMap
from lonplan.sim.routes import (
    RouteLanes,
    RoutePositionCheck,
    chain_route_indices,
    edge_of,
    lane_index_of,
    pass_through_lanes,
    project_on_polyline,
)
from tests.synthetic import lane_from_centerline, straight


def _lane(lid: str, y: float, x0: float, x1: float, succ: tuple[str, ...], internal=False) -> Lane:
    """A straight 3 m lane along x at ``y`` (an internal one where ``internal``)."""
    return lane_from_centerline(
        lid, straight(x0, x1, y), width_m=3.0, successors=succ, is_intersection=internal
    )


def test_lane_id_parts():
    assert edge_of("A0B0_1") == "A0B0" and lane_index_of("A0B0_1") == 1
    assert edge_of(":B0_3_0") == ":B0_3" and lane_index_of(":B0_3_0") == 0


def test_chain_follows_successors_along_a_route(grid_inputs):
    import sumolib

    inputs, lane_map = grid_inputs
    routes = RouteLanes(lane_map)
    net = sumolib.net.readNet(str(inputs.net_path))
    # a route of three straight or turning edges found by sumolib's router
    edges = [e for e in net.getEdges() if not e.getID().startswith(":")]
    found = 0
    for a in edges[:20]:
        for b in edges[-20:]:
            path, _ = net.getShortestPath(a, b)
            if path is None or len(path) < 3:
                continue
            ids = [e.getID() for e in path]
            lane = routes.edge_lanes(ids[0])[0]
            chain = routes.chain(ids, 0, lane, back_m=0.0)
            assert edge_of(chain.lane_ids[0]) == ids[0], ids  # maybe another lane (a lane change)
            back = routes.chain(ids, 0, lane)  # reaches back over predecessors
            assert back.lane_ids[-len(chain.lane_ids) :] == chain.lane_ids
            assert back.length_m >= chain.length_m
            for x, y in zip(chain.lane_ids, chain.lane_ids[1:], strict=False):
                assert y in lane_map.lanes[x].successors
            normal = [edge_of(lid) for lid in chain.lane_ids if not lid.startswith(":")]
            assert normal == ids[: len(normal)]  # the route's edges, in order, a prefix
            assert (
                len(chain.stations_s_m) == len(chain.centerline_m) == len(chain.station_lane_index)
            )
            assert np.all(np.diff(chain.stations_s_m) > 0)
            found += 1
    assert found > 5


def test_chain_is_cut_by_length(grid_inputs):
    import sumolib

    inputs, lane_map = grid_inputs
    routes = RouteLanes(lane_map)
    net = sumolib.net.readNet(str(inputs.net_path))
    edges = [e for e in net.getEdges() if not e.getID().startswith(":")]
    paths = (net.getShortestPath(a, b)[0] for a in edges for b in edges[::-1])
    ids = [e.getID() for e in next(p for p in paths if p is not None and len(p) >= 4)]
    lane = routes.edge_lanes(ids[0])[0]
    full = routes.chain(ids, 0, lane, back_m=0.0)
    short = routes.chain(ids, 0, lane, max_length_m=1.0, back_m=0.0)
    assert 0 < short.length_m < full.length_m
    assert {edge_of(lid) for lid in short.lane_ids} == {ids[0]}


def test_projection_on_a_polyline():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    st = np.array([0.0, 10.0, 20.0])
    s, off = project_on_polyline(line, st, np.array([4.0, 1.0]))
    assert (s, off) == (4.0, 1.0)
    s, off = project_on_polyline(line, st, np.array([11.0, 5.0]))
    assert (s, off) == (15.0, -1.0)


def test_a_car_chain_never_runs_along_a_bike_lane():
    # E0 has a bike lane (0) and two car lanes; the route goes on to E1. The car is on E0_1,
    # which leads elsewhere; both its neighbours lead to E1, the bike lane at the same
    # index distance as the car lane E0_2: a car's chain changes to E0_2.
    from lonplan.map import LaneMap
    from lonplan.map.lane_map import LaneKind
    from tests.synthetic import lane_from_centerline, straight

    def lane(lid, y, x0, x1, succ, kind=LaneKind.VEHICLE, internal=False):
        return lane_from_centerline(
            lid, straight(x0, x1, y), width_m=3.0, successors=succ, kind=kind,
            is_intersection=internal,
        )  # fmt: skip

    bike = LaneKind.BIKE
    lane_map = LaneMap(
        [
            lane("E0_0", 0.0, 0.0, 50.0, (":J_0_0",), bike),
            lane("E0_1", 3.0, 0.0, 50.0, ("E2_0",)),
            lane("E0_2", 6.0, 0.0, 50.0, (":J_2_0",)),
            lane(":J_0_0", 0.0, 50.0, 60.0, ("E1_0",), bike, internal=True),
            lane(":J_2_0", 6.0, 50.0, 60.0, ("E1_1",), internal=True),
            lane("E1_0", 0.0, 60.0, 120.0, (), bike),
            lane("E1_1", 6.0, 60.0, 120.0, ()),
            lane("E2_0", 3.0, 50.0, 100.0, ()),
        ],
        map_id="bikes",
    )
    car = RouteLanes(lane_map).chain(["E0", "E1"], 0, "E0_1", back_m=0.0)
    assert car.lane_ids == ("E0_2", ":J_2_0", "E1_1")
    cyclist = RouteLanes(lane_map, frozenset({LaneKind.BIKE})).chain(["E0", "E1"], 0, "E0_0")
    assert cyclist.lane_ids == ("E0_0", ":J_0_0", "E1_0")


def test_the_chain_behind_follows_the_route_through_a_split_turn():
    # Two approaches A and B meet before C. A's turn is one internal lane, B's turn two in
    # a row (SUMO splits a turn at an internal junction). A car on C at its start that came
    # from B: the chain behind it runs back through B's two internal lanes, not A's.
    from lonplan.map import LaneMap
    from tests.synthetic import lane_from_centerline, straight

    def lane(lid, y, x0, x1, succ, pred, internal=False):
        return lane_from_centerline(
            lid, straight(x0, x1, y), width_m=3.0, successors=succ, predecessors=pred,
            is_intersection=internal,
        )  # fmt: skip

    lane_map = LaneMap(
        [
            lane("A_0", 0.0, 0.0, 50.0, (":J_0_0",), ()),
            lane(":J_0_0", 0.0, 50.0, 60.0, ("C_0",), ("A_0",), internal=True),
            lane("B_0", 0.0, 0.0, 50.0, (":J_1_0",), ()),
            lane(":J_1_0", 0.0, 50.0, 55.0, (":J_2_0",), ("B_0",), internal=True),
            lane(":J_2_0", 0.0, 55.0, 60.0, ("C_0",), (":J_1_0",), internal=True),
            lane("C_0", 0.0, 60.0, 120.0, (), (":J_0_0", ":J_2_0")),
        ],
        map_id="split",
    )
    chain = RouteLanes(lane_map).chain(["B", "C"], 1, "C_0", back_m=15.0)
    assert chain.lane_ids == ("B_0", ":J_1_0", ":J_2_0", "C_0")


def test_the_chain_goes_on_through_a_turn_before_a_lane_change_it_cannot_make():
    # A turns at J onto B's right lane; the route goes on from B's left lane only (a lane
    # change on B). The chain still runs through the turn to B's end: a chain cut before J
    # would hide the turn from the planner.
    lane_map = LaneMap(
        [
            _lane("A_0", 0.0, 0.0, 50.0, (":J_0_0",)),
            _lane(":J_0_0", 0.0, 50.0, 60.0, ("B_0",), internal=True),
            _lane("B_0", 0.0, 60.0, 120.0, (":K_0_0",)),
            _lane("B_1", 3.0, 60.0, 120.0, (":K_1_0",)),
            _lane(":K_0_0", 0.0, 120.0, 130.0, ("E_0",), internal=True),
            _lane(":K_1_0", 3.0, 120.0, 130.0, ("D_0",), internal=True),
            _lane("D_0", 3.0, 130.0, 200.0, ()),
            _lane("E_0", 0.0, 130.0, 200.0, ()),
        ],
        map_id="late_change",
    )
    routes = RouteLanes(lane_map)
    assert routes.chain(["A", "B", "D"], 0, "A_0", back_m=0.0).lane_ids == (
        "A_0", ":J_0_0", "B_0",
    )  # fmt: skip
    # on B's right lane, the chain changes to the left one at once and goes on to D
    on_b = routes.chain(["A", "B", "D"], 1, "B_0", back_m=0.0)
    assert on_b.lane_ids == ("B_1", ":K_1_0", "D_0")
    # keeping the lane (waiting for a gap): the chain ends where B_0 leaves the route
    kept = routes.chain(["A", "B", "D"], 1, "B_0", back_m=0.0, keep_lane=True)
    assert kept.lane_ids == ("B_0",)
    on_b1 = routes.chain(["A", "B", "D"], 1, "B_1", back_m=0.0, keep_lane=True)
    assert on_b1.lane_ids == on_b.lane_ids  # already on the lane that leads on


def test_on_a_multi_lane_internal_edge_the_chain_follows_the_vehicle_s_internal_lane():
    # A split node: A's two lanes run through the internal edge :S_0 (lanes side by side)
    # onto B; only B_0 goes on to C. An SDV that drifted onto :S_0_1 (nudging past a car)
    # stays on it through the node: the lane change comes on B. Changing lanes inside the
    # node cost every planner progress in the closed loop (episode 1 of the spider runs).
    lane_map = LaneMap(
        [
            _lane("A_0", 0.0, 0.0, 60.0, (":S_0_0",)),
            _lane("A_1", 3.0, 0.0, 60.0, (":S_0_1",)),
            _lane(":S_0_0", 0.0, 60.0, 68.0, ("B_0",), internal=True),
            _lane(":S_0_1", 3.0, 60.0, 68.0, ("B_1",), internal=True),
            _lane("B_0", 0.0, 68.0, 77.0, (":K_0_0",)),
            _lane("B_1", 3.0, 68.0, 77.0, (":K_1_0",)),
            _lane(":K_0_0", 0.0, 77.0, 87.0, ("C_0",), internal=True),
            _lane(":K_1_0", 3.0, 77.0, 87.0, ("E_0",), internal=True),
            _lane("C_0", 0.0, 87.0, 150.0, ()),
            _lane("E_0", 3.0, 87.0, 150.0, ()),
        ],
        map_id="split_node",
    )
    routes = RouteLanes(lane_map)
    drifted = routes.chain(["A", "B", "C"], 0, ":S_0_1", back_m=0.0)
    assert drifted.lane_ids == (":S_0_1", "B_1")
    on_b = routes.chain(["A", "B", "C"], 1, "B_1", back_m=0.0)
    assert on_b.lane_ids == ("B_0", ":K_0_0", "C_0")  # the lane change, after the node
    on_lane = routes.chain(["A", "B", "C"], 0, ":S_0_0", back_m=0.0)
    assert on_lane.lane_ids == (":S_0_0", "B_0", ":K_0_0", "C_0")


def test_a_node_that_joins_two_edges_is_open_road_and_a_junction_is_not():
    # E0 -> node N (SUMO's split at a lane-count change: one edge in, one out) -> E1 ->
    # junction J (F joins there) -> E2; and a dead end D whose turnaround joins E2 to its
    # reverse edge R. Open road runs from E0 through N to J, and stops at the turnaround.
    def lane(lid, line, succ, pred, internal=False):
        return lane_from_centerline(
            lid, line, width_m=3.0, successors=succ, predecessors=pred, is_intersection=internal
        )

    uturn = np.array([[150.0, 0.0], [154.0, 2.0], [154.0, 4.0], [150.0, 6.0]])
    lane_map = LaneMap(
        [
            lane("E0_0", straight(0.0, 30.0), (":N_0_0",), ()),
            lane(":N_0_0", straight(30.0, 38.0), ("E1_0",), ("E0_0",), internal=True),
            lane("E1_0", straight(38.0, 58.0), (":J_0_0",), (":N_0_0",)),
            lane("F_0", np.array([[58.0, 30.0], [58.0, 8.0]]), (":J_1_0",), ()),
            lane(":J_0_0", straight(58.0, 70.0), ("E2_0",), ("E1_0",), internal=True),
            lane(
                ":J_1_0",
                np.array([[58.0, 8.0], [64.0, 0.5], [70.0, 0.0]]),
                ("E2_0",),
                ("F_0",),
                internal=True,
            ),
            lane("E2_0", straight(70.0, 150.0), (":D_0_0",), (":J_0_0", ":J_1_0")),
            lane(":D_0_0", uturn, ("R_0",), ("E2_0",), internal=True),
            lane("R_0", straight(150.0, 70.0, 6.0), (), (":D_0_0",)),
        ],
        map_id="open-road",
    )
    assert pass_through_lanes(lane_map) == frozenset({":N_0_0"})
    routes = RouteLanes(lane_map)
    route = ["E0", "E1", "E2", "R"]
    # From 10 m into E0: 20 m of E0, N's 8 m and E1's 20 m, then J.
    behind, ahead = routes.open_road_m(route, 0, "E0_0", 10.0, 100.0)
    assert (behind, ahead) == pytest.approx((10.0, 48.0))
    # 2 m into E1: behind over N onto E0 (capped); ahead 18 m to J.
    assert routes.open_road_m(route, 1, "E1_0", 2.0, 30.0) == pytest.approx((30.0, 18.0))
    # Behind E2's start is junction J; ahead it ends at the turnaround.
    assert routes.open_road_m(route, 2, "E2_0", 3.0, 100.0) == pytest.approx((3.0, 77.0))
    assert routes.open_road_m(route, 2, ":J_0_0", 3.0, 100.0) == (0.0, 0.0)


def _looping_route_map() -> LaneMap:
    """Route A, B, C, A, D: after C it comes back onto A (every lane 50 m, junctions 10 m)."""
    return LaneMap(
        [
            _lane("A_0", 0.0, 0.0, 50.0, (":J_0_0", ":J_2_0")),
            _lane(":J_0_0", 0.0, 50.0, 60.0, ("B_0",), internal=True),
            _lane("B_0", 0.0, 60.0, 110.0, (":K_0_0",)),
            _lane(":K_0_0", 0.0, 110.0, 120.0, ("C_0",), internal=True),
            _lane("C_0", 0.0, 120.0, 170.0, (":L_0_0",)),
            _lane(":L_0_0", 0.0, 170.0, 180.0, ("A_0",), internal=True),
            _lane(":J_2_0", 0.0, 50.0, 60.0, ("D_0",), internal=True),
            _lane("D_0", 0.0, 60.0, 110.0, ()),
        ],
        map_id="loop",
    )


def test_chain_route_indices_count_a_looping_route_in_order():
    route = ["A", "B", "C", "A", "D"]
    chain = RouteLanes(_looping_route_map()).chain(route, 0, "A_0")
    assert chain.lane_ids == (
        "A_0", ":J_0_0", "B_0", ":K_0_0", "C_0", ":L_0_0", "A_0", ":J_2_0", "D_0"
    )  # fmt: skip
    # internal lanes count as the edge before; the second A is index 3, not 0
    assert chain_route_indices(chain, route, 0).tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4]


def test_chain_route_indices_of_a_reach_behind_through_another_approach():
    # A route round a block, [W, B, C, A]: the vehicle is on B (index 1), and the chain
    # reaches back through the junction lane from A, the route's last edge (grid episode
    # 25: no junction lane onto the chain's first lane comes from W). The lanes behind
    # count as the edge before, not as the route's A.
    from lonplan.sim.routes import LaneChain

    lanes = ("A_0", ":J_1_0", "B_0", ":K_0_0", "C_0", ":L_0_0", "A_0")
    s = np.arange(len(lanes) + 1, dtype=np.float64) * 10.0
    line = np.stack([s, np.zeros_like(s)], axis=1)
    index = np.minimum(np.arange(len(s)), len(lanes) - 1).astype(np.int64)
    chain = LaneChain(lanes, line, s, index)
    route = ["W", "B", "C", "A"]
    assert chain_route_indices(chain, route, 1).tolist() == [0, 0, 1, 1, 2, 2, 3]
    check = RoutePositionCheck(chain, route, "B_0", 1)
    assert check.check("B_0", 1, 25.0) == ("B_0", 1) and check.overrides == 0


def test_a_route_position_on_a_later_pass_of_the_route_is_not_taken():
    route = ["A", "B", "C", "A", "D"]
    chain = RouteLanes(_looping_route_map()).chain(route, 0, "A_0")
    check = RoutePositionCheck(chain, route, "A_0", 0)
    assert check.check("A_0", 0, 30.0) == ("A_0", 0)
    # at 55 m the vehicle crosses junction J the first time: SUMO's moveToXY mapped it onto
    # the later pass's turn (index 3): the last plausible position stands
    assert check.check(":J_2_0", 3, 55.0) == ("A_0", 0) and check.overrides == 1
    # one edge on (the front is on B while the center is still in the junction): taken
    assert check.check("B_0", 1, 58.0) == ("B_0", 1)
    assert check.check("B_0", 1, 80.0) == ("B_0", 1) and check.overrides == 1
    # the second pass of A, where it is due, is taken
    assert check.check("A_0", 3, 200.0) == ("A_0", 3)
