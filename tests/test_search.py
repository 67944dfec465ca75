"""Most likely paths: branch tree, shares, running minimum, reaches (lonplan.search)."""

from __future__ import annotations

import math
from contextlib import nullcontext as does_not_raise
from dataclasses import replace

import numpy as np
import pytest
import shapely

from lonplan.config import ReachLevels
from lonplan.errors import ConfigError, SceneError
from lonplan.map import LaneMap
from lonplan.paths import candidate_paths
from lonplan.predictors.path_occupancy import ActorState, PathOccupancy, actor_state
from lonplan.scene import ActorKind
from lonplan.search import (
    SOURCE,
    ActorPath,
    branch_tree,
    most_likely_paths,
)
from tests.synthetic import (
    fork_map,
    lane_from_centerline,
    scene_with,
    straight,
    track_along,
    two_lane_road,
)


def _occupancy(scene, actor_id, t, p_of, state=True) -> PathOccupancy:
    """A hand-made PathOccupancy over the actor's candidate paths; p_of(path, shared) -> (K,)."""
    paths = candidate_paths(scene, actor_id, t)
    keys = np.stack([p.cell_keys for p in paths])
    valid = np.stack([p.cell_valid for p in paths])
    counts = np.zeros(keys.shape, dtype=int)
    for i in range(len(paths)):
        counts[i] = (keys == keys[i][None, :]).sum(axis=0)
    shared = counts > 1
    p = np.stack([p_of(path, shared[i]) for i, path in enumerate(paths)])
    p = np.where(valid, p, 0.0)
    return PathOccupancy(
        actor_id=actor_id,
        t_index=t,
        horizon_s=9.0,
        paths=tuple(paths),
        p=p,
        p_by_horizon=p[:, None, :],
        horizons_s=(9.0,),
        cell_keys=keys,
        cell_valid=valid,
        state=actor_state(scene, actor_id, t) if state else None,
    )


def _one_lane_scene():
    """One straight lane (x 0..300) and a car at x = 10 heading east at 10 m/s."""
    lane_map = LaneMap([lane_from_centerline("R", straight(0, 300, n=31))], map_id="one")
    xy = np.stack([np.linspace(0, 10, 11), np.zeros(11)], axis=1)
    return scene_with(lane_map, [track_along("car", xy)])


@pytest.fixture(scope="module")
def fork_scene():
    """A car on lane A at x = 10, heading east at 10 m/s, before the fork into B and C."""
    xy = np.stack([np.linspace(0, 10, 11), np.zeros(11)], axis=1)
    return scene_with(fork_map(), [track_along("car", xy)])


def _fork_p(b: float, c: float, tail: float = 1.0):
    """Shared cells 1, then B's cells b and C's cells c (times a falling tail)."""

    def p_of(path, shared):
        value = b if path.lane_ids[-1] == "B" else c
        p = np.where(shared, 1.0, value)
        fall = np.linspace(1.0, tail, int((~shared).sum()))
        p[~shared] *= fall
        return p

    return p_of


def test_fork_branch_probabilities_follow_the_branch_cells(fork_scene) -> None:
    occ = _occupancy(fork_scene, "car", 10, _fork_p(0.7, 0.3))
    paths = most_likely_paths(occ, k=3)
    assert [p.lane_ids[-1] for p in paths] == ["B", "C"]
    assert paths[0].probability == pytest.approx(0.7, abs=1e-9)
    assert paths[1].probability == pytest.approx(0.3, abs=1e-9)
    assert sum(p.probability for p in paths) <= 1.0 + 1e-12
    # The shared cells are one node; the fork is where the lanes part.
    tree = branch_tree(occ)
    assert tree.roots == (int(occ.cell_keys[0, 0]),)
    assert len(tree.leaves) == 2
    assert sorted(tree.leaf_probabilities().values()) == pytest.approx([0.3, 0.7])
    shared = int((occ.cell_keys[0] == occ.cell_keys[1]).sum())
    assert tree.num_cells == 2 * occ.cell_valid.shape[1] - shared
    # The first cells after the split overlap the other branch: the share is read later.
    first_b = int(occ.cell_keys[0, shared])
    assert tree.branch_depth[first_b] > shared
    for path in paths:
        assert path.path_indices == (
            next(i for i, lp in enumerate(occ.paths) if lp.lane_ids == path.lane_ids),
        )
        np.testing.assert_array_equal(path.cell_keys, occ.cell_keys[path.path_indices[0]])


def _first_depths(occ: PathOccupancy, margin_m: float) -> dict[str, tuple[int, int]]:
    """Per branch: its first cell under 10 % overlap and its first cell ``margin_m`` apart."""
    out = {}
    for i, path in enumerate(occ.paths):
        other = shapely.union_all(list(occ.paths[1 - i].cell_polygons))
        cells = path.cell_polygons
        free = [shapely.area(shapely.intersection(c, other)) < 0.1 * c.area for c in cells]
        clear = [shapely.distance(c, other) >= margin_m for c in cells]
        out[path.lane_ids[-1]] = (free.index(True), clear.index(True))
    return out


def test_fork_shares_come_from_the_first_clear_cell(fork_scene) -> None:
    """Cells a car on the other branch can touch carry the trunk's p; they do not decide.

    Right after the split the cells overlap the other branch; a few cells on they no longer
    overlap it but lie within the car's half diagonal of it, where its swept footprint
    touches them (labels count any touch). The share is read at the first cell beyond.
    """
    state = actor_state(fork_scene, "car", 10)
    half_diagonal = 0.5 * math.hypot(state.length_m, state.width_m)
    occ = _occupancy(fork_scene, "car", 10, lambda path, shared: np.ones(len(shared)))
    depths = _first_depths(occ, half_diagonal)
    assert all(free < clear for free, clear in depths.values())  # the case exists here

    def p_of(path, shared):
        p = np.ones(len(shared))
        p[depths[path.lane_ids[-1]][1] :] = 0.8 if path.lane_ids[-1] == "B" else 0.2
        return p

    occ = _occupancy(fork_scene, "car", 10, p_of)
    tree = branch_tree(occ)
    shared = int((occ.cell_keys[0] == occ.cell_keys[1]).sum())
    for i, path in enumerate(occ.paths):
        assert tree.branch_depth[int(occ.cell_keys[i, shared])] == depths[path.lane_ids[-1]][1]
    probs = {p.lane_ids[-1]: p.probability for p in most_likely_paths(occ)}
    assert probs == pytest.approx({"B": 0.8, "C": 0.2})


def test_running_minimum_is_applied_and_counted() -> None:
    scene = _one_lane_scene()
    bump = np.linspace(1.0, 0.0, 40)
    bump[10:13] = [0.9, 0.95, 0.99]  # higher than the cells before them

    occ = _occupancy(scene, "car", 10, lambda path, shared: bump.copy())
    (path,) = most_likely_paths(occ)
    assert (np.diff(path.p) <= 0).all()
    raw = occ.p[path.path_indices[0]]
    assert path.running_min_changed == int((raw - path.p > 1e-12).sum()) == 3
    tree = branch_tree(occ)
    assert tree.running_min_changed == 3
    assert tree.running_min_changed_share == pytest.approx(3 / 40)
    assert path.probability == 1.0


def test_a_lane_change_enters_as_a_further_root() -> None:
    """Between two lanes both are start lanes: two roots, shared out by their first cells."""
    xy = np.stack([np.linspace(0, 10, 11), np.full(11, 1.8)], axis=1)
    scene = scene_with(two_lane_road(), [track_along("car", xy)])

    def p_of(path, shared):
        return np.full(len(shared), 0.8 if path.lane_ids[0] == "R" else 0.2)

    occ = _occupancy(scene, "car", 10, p_of)
    assert len(occ.paths) == 2
    tree = branch_tree(occ)
    assert len(tree.roots) == 2
    assert set(tree.graph.successors(SOURCE)) == set(tree.roots)
    assert all(tree.branch_depth[r] == 0 for r in tree.roots)  # side by side: no overlap
    paths = most_likely_paths(occ)
    assert [p.lane_ids for p in paths] == [("R",), ("L",)]
    assert [p.probability for p in paths] == pytest.approx([0.8, 0.2])
    # Given its root, each path is surely reached all along: reach = last cell.
    assert all(p.reach_cell == 39 for p in paths)


@pytest.mark.parametrize(
    ("k", "expected", "expectation"),
    [
        (1, 1, does_not_raise()),
        (2, 2, does_not_raise()),
        (10, 2, does_not_raise()),
        (0, 0, pytest.raises(ConfigError, match="k must be")),
    ],
    ids=["one", "all", "more-than-leaves", "zero"],
)
def test_k(fork_scene, k, expected, expectation) -> None:
    occ = _occupancy(fork_scene, "car", 10, _fork_p(0.6, 0.4))
    with expectation:
        paths = most_likely_paths(occ, k=k)
        assert len(paths) == expected
        assert paths[0].lane_ids[-1] == "B"
        probs = [p.probability for p in paths]
        assert probs == sorted(probs, reverse=True)
        assert sum(probs) <= 1.0 + 1e-12


def test_a_branch_of_probability_zero_is_left_out(fork_scene) -> None:
    occ = _occupancy(fork_scene, "car", 10, _fork_p(0.5, 0.0))
    paths = most_likely_paths(occ, k=5)
    assert [p.lane_ids[-1] for p in paths] == ["B"]
    assert paths[0].probability == pytest.approx(1.0)


def test_siblings_without_probability_share_equally(fork_scene) -> None:
    occ = _occupancy(fork_scene, "car", 10, _fork_p(0.0, 0.0))
    tree = branch_tree(occ)
    assert sorted(tree.leaf_probabilities().values()) == pytest.approx([0.5, 0.5])
    # A fork that is never reached is no choice: its leaves are one path.
    (path,) = most_likely_paths(occ)
    assert path.probability == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("b", "c", "merged"),
    [(0.15, 0.1, True), (0.19, 0.01, True), (0.25, 0.05, False), (0.7, 0.3, False)],
    ids=["both-unlikely", "larger-just-below", "larger-above", "reached"],
)
def test_leaves_below_a_fork_beyond_the_reach_are_one_path(fork_scene, b, c, merged) -> None:
    """A fork whose branches are reached with p < 0.2 is merged: one path, summed probability."""
    occ = _occupancy(fork_scene, "car", 10, _fork_p(b, c))
    tree = branch_tree(occ)
    shared = int((occ.cell_keys[0] == occ.cell_keys[1]).sum())
    fork = int(occ.cell_keys[0, shared - 1])
    assert (fork in tree.forks_beyond_reach) is merged
    paths = most_likely_paths(occ, k=3)
    if merged:
        (path,) = paths
        assert path.probability == pytest.approx(1.0)
        assert path.lane_ids[-1] == "B"  # the more probable leaf gives the geometry
        assert sorted(path.path_indices) == [0, 1]
        # Its shares stop at the fork: reach given the path is p itself, before the fork.
        np.testing.assert_allclose(path.p_given_path, path.p)
        assert path.reach_early_cell < tree.branch_depth[int(occ.cell_keys[0, shared])]
    else:
        assert [p.lane_ids[-1] for p in paths] == ["B", "C"]
        assert [p.probability for p in paths] == pytest.approx([b / (b + c), c / (b + c)])


def test_reaches_at_the_three_levels_with_the_front_bumper_correction() -> None:
    scene = _one_lane_scene()
    p = np.concatenate([np.ones(10), np.full(5, 0.6), np.full(5, 0.3), np.full(20, 0.1)])
    occ = _occupancy(scene, "car", 10, lambda path, shared: p.copy())
    (path,) = most_likely_paths(occ)
    assert (path.reach_late_cell, path.reach_cell, path.reach_early_cell) == (9, 14, 19)
    half = 4.5 / 2
    assert path.reach_s_m == pytest.approx(4.8 * 14.5 - half)
    assert path.reach_late_s_m == pytest.approx(4.8 * 9.5 - half)
    assert path.reach_early_s_m == pytest.approx(4.8 * 19.5 - half)
    # A reach in the actor's own cell never puts its center behind it.
    low = np.full(40, 0.05)
    (stopped,) = most_likely_paths(_occupancy(scene, "car", 10, lambda path, shared: low.copy()))
    assert stopped.reach_cell == 0 and stopped.reach_s_m == pytest.approx(0.15)
    bus_state = ActorState(ActorKind.BUS, np.array([10.0, 0.0]), 0.0, 0.0, 0.0, 12.0, 2.5)
    bus = replace(occ, state=bus_state, p=low[None, :])
    (bus_path,) = most_likely_paths(bus)
    assert bus_path.reach_s_m == 0.0


def test_reaches_at_other_levels_and_read_at_any_level() -> None:
    scene = _one_lane_scene()
    p = np.concatenate([np.ones(10), np.full(5, 0.6), np.full(5, 0.3), np.full(20, 0.1)])
    occ = _occupancy(scene, "car", 10, lambda path, shared: p.copy())
    (path,) = most_likely_paths(occ, levels=ReachLevels(nominal=0.3, late=0.6, early=0.1))
    assert (path.reach_late_cell, path.reach_cell, path.reach_early_cell) == (14, 19, 39)
    assert path.reach_s_m == pytest.approx(4.8 * 19.5 - 4.5 / 2)
    (default,) = most_likely_paths(occ)
    levels = np.array([0.8, 0.5, 0.2, 0.05])
    expected = [default.reach_late_s_m, default.reach_s_m, default.reach_early_s_m]
    assert default.reach_at(levels) == pytest.approx([*expected, 4.8 * 39.5 - 4.5 / 2])


def test_the_probability_given_the_path_is_capped_at_one() -> None:
    """Side by side lanes both touched (p_b summing to 1.6): p / Q would reach 1.6."""
    xy = np.stack([np.linspace(0, 10, 11), np.full(11, 1.8)], axis=1)
    scene = scene_with(two_lane_road(), [track_along("car", xy)])
    occ = _occupancy(scene, "car", 10, lambda path, shared: np.full(len(shared), 0.8))
    paths = most_likely_paths(occ)
    assert [p.probability for p in paths] == pytest.approx([0.5, 0.5])
    assert all(p.p_given_path.max() == 1.0 and p.reach_cell == 39 for p in paths)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("0.5,0.8", "NOMINAL,LATE,EARLY"),
        ("a,b,c", "NOMINAL,LATE,EARLY"),
        ("0.5,0.4,0.2", "early <= nominal <= late"),
        ("0.5,0.8,0", r"early must be in \(0, 1\]"),
        ("0.5,nan,0.2", r"late must be in \(0, 1\]"),
    ],
)
def test_bad_reach_levels(text, match) -> None:
    with pytest.raises(ConfigError, match=match):
        ReachLevels.parse(text)


def test_a_far_fork_does_not_push_the_reach_past_it(fork_scene) -> None:
    """Reach is conditioned on the branch shares, not on reaching the fork."""

    def p_of(path, shared):
        n = len(shared)
        p = np.linspace(1.0, 0.0, n) ** 0.5
        first = int(np.argmin(shared))
        p[:first] = np.linspace(1.0, 0.12, first)  # the fork is hardly reached within H
        p[first:] = (
            0.1 * (0.6 if path.lane_ids[-1] == "B" else 0.4) * np.linspace(1, 0.5, n - first)
        )
        return p

    occ = _occupancy(fork_scene, "car", 10, p_of)
    fork_cell = int((occ.cell_keys[0] == occ.cell_keys[1]).sum())
    for path in most_likely_paths(occ):
        assert path.reach_cell < fork_cell
        assert path.reach_early_cell < fork_cell


def test_timed_paths_order_early_nominal_late(fork_scene) -> None:
    occ = _occupancy(fork_scene, "car", 10, _fork_p(0.7, 0.3, tail=0.05))
    best = most_likely_paths(occ)[0]
    timed = best.timed()
    assert timed.probability == best.probability
    assert timed.early is not None and timed.late is not None
    assert timed.t_s[-1] == pytest.approx(occ.horizon_s)
    assert (timed.early.s_m >= timed.s_m - 1e-6).all()
    assert (timed.s_m >= timed.late.s_m - 1e-6).all()
    if not timed.reach_clamped:
        assert timed.s_m[-1] == pytest.approx(best.reach_s_m, abs=0.05)
    shorter = best.timed(horizon_s=3.0)
    assert shorter.t_s[-1] == pytest.approx(3.0)
    np.testing.assert_allclose(shorter.s_m, timed.s_m[:31], atol=1e-9)


def test_paths_and_their_timing_carry_where_each_lane_begins(fork_scene) -> None:
    """The car is 10 m along lane A (50 m long): A begins 10 m behind it, B and C 40 m on."""
    occ = _occupancy(fork_scene, "car", 10, _fork_p(0.7, 0.3))
    for path in most_likely_paths(occ, k=2):
        assert path.lane_ids[0] == "A" and path.lane_ids[1] in ("B", "C")
        np.testing.assert_allclose(path.lane_start_s_m[:2], [-10.0, 40.0], atol=1.01)
        timed = path.timed()
        assert timed.lane_ids == path.lane_ids
        np.testing.assert_array_equal(timed.lane_start_s_m, path.lane_start_s_m)
    with pytest.raises(ValueError, match="lane_start_s_m"):
        replace(timed, lane_start_s_m=np.zeros(len(timed.lane_ids) + 1))


def test_bad_inputs() -> None:
    scene = _one_lane_scene()
    occ = _occupancy(scene, "car", 10, lambda path, shared: np.ones(40), state=False)
    (path,) = most_likely_paths(occ)
    assert isinstance(path, ActorPath) and path.state is None
    with pytest.raises(SceneError, match="no ActorState"):
        path.timed()
    holes = occ.cell_valid.copy()
    holes[0, 5] = False
    broken = replace(occ, cell_valid=holes)
    with pytest.raises(SceneError, match="prefix"):
        most_likely_paths(broken)
    empty = PathOccupancy(
        "car", 10, 9.0, (), np.zeros((0, 40)), np.zeros((0, 1, 40)), (9.0,),
        np.zeros((0, 40), np.int64), np.zeros((0, 40), bool),
    )  # fmt: skip
    assert most_likely_paths(empty) == []


def test_actor_state_from_a_track() -> None:
    t = np.arange(31) * 0.1
    x = 5.0 * t + 0.5 * 1.5 * t**2  # 5 m/s, accelerating at 1.5 m/s^2
    track = track_along("car", np.stack([x, np.zeros_like(x)], axis=1))
    scene = scene_with(two_lane_road(), [track])
    state = actor_state(scene, "car", 30)
    assert state.kind is ActorKind.VEHICLE
    assert state.speed_mps == pytest.approx(5.0 + 1.5 * 3.0, abs=0.1)
    assert state.accel_mps2 == pytest.approx(1.5, abs=0.05)
    assert (state.length_m, state.width_m) == (4.5, 1.9)
    np.testing.assert_allclose(state.xy_m, track.xy_m[30])
    assert actor_state(scene, "car", 0).accel_mps2 == 0.0  # one valid step
    with pytest.raises(SceneError, match="finite"):
        ActorState(ActorKind.VEHICLE, np.zeros(2), 0.0, math.nan, 0.0, 4.5, 1.9)


def test_speed_limits_per_station() -> None:
    lanes = [
        lane_from_centerline("A", straight(0, 50), successors=("B",), speed_limit_mps=8.0),
        lane_from_centerline("B", straight(50, 300, n=26), predecessors=("A",)),
    ]
    xy = np.stack([np.linspace(0, 10, 11), np.zeros(11)], axis=1)
    scene = scene_with(LaneMap(lanes), [track_along("car", xy)])
    (path,) = candidate_paths(scene, "car", 10)
    limits = path.station_speed_limit_mps
    on_a = path.station_lane_index == 0
    assert (limits[on_a] == 8.0).all() and np.isnan(limits[~on_a]).all()


def test_predict_all_fills_the_state() -> None:
    pytest.importorskip("torch")
    from lonplan.models.inference import predict_all

    xy = np.stack([np.linspace(0, 10, 11), np.zeros(11)], axis=1)
    scene = scene_with(fork_map(), [track_along("car", xy)])
    occ = predict_all(scene, 10)["car"]
    assert occ.state is not None
    assert occ.state.speed_mps == pytest.approx(10.0)
    paths = most_likely_paths(occ)
    assert 1 <= len(paths) <= 2 and sum(p.probability for p in paths) <= 1 + 1e-12
    assert paths[0].timed().t_s[-1] == pytest.approx(9.0)
