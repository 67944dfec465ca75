"""Trajectory scoring of timed most likely paths (lonplan.evaluation.trajectories)."""

from __future__ import annotations

import json
import shutil
import warnings
from dataclasses import replace

import numpy as np
import pytest
import shapely

from lonplan.config import ReachLevels
from lonplan.errors import ConfigError, DataFormatError
from lonplan.evaluation.trajectories import (
    MANIFEST,
    PARTS,
    REACH_CURVE_LEVELS,
    RESULTS,
    TrajectoryEvalConfig,
    TrajectoryScores,
    _level_calibration,
    aggregate,
    displacement_errors,
    evaluate_scene,
    evaluate_trajectories,
    final_error_lon_lat,
    latlon_thresholds,
    min_at_k,
    path_followed,
    project_arc_length,
    read_part,
    running_min_lowered,
    summarize,
    trajectory_table,
)
from lonplan.paths import candidate_paths
from lonplan.predictors.path_occupancy import PathOccupancy, actor_state
from lonplan.predictors.registry import (
    ConstantVelocityPredictor,
    Predictor,
    TruthPredictor,
)
from lonplan.search import branch_tree
from lonplan.viz.trajectory_plot import plot_reach_levels
from tests.synthetic import fork_map, scene_with, track_along

RESAMPLES = 100

# --- metric functions on hand-made trajectories ---------------------------------------------------


def _line(n: int = 10) -> np.ndarray:
    return np.stack([np.arange(1, n + 1, dtype=float), np.zeros(n)], axis=1)


def test_displacement_errors_of_offset_and_drifting_forecasts():
    truth = _line()
    offset = truth + np.array([0.0, 1.0])  # 1 m to the left all along
    drift = truth + np.stack([np.zeros(10), np.arange(1, 11.0)], 1)  # 1, 2, ..., 10 m
    ade, fde = displacement_errors(np.stack([offset, drift]), truth)
    np.testing.assert_allclose(ade, [1.0, 5.5])
    np.testing.assert_allclose(fde, [1.0, 10.0])
    with pytest.raises(ValueError, match="pred_xy_m"):
        displacement_errors(offset, truth)


def test_min_at_k_picks_the_endpoint_best_forecast_as_argoverse():
    # Frame 0: A (ADE 1, FDE 3, p 0.6), B (ADE 2, FDE 1, p 0.2), an invalid third entry.
    # Frame 1: no forecast at all.
    ade = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    fde = np.array([[3.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    prob = np.array([[0.6, 0.2, 0.2], [0.0, 0.0, 0.0]])
    valid = np.array([[True, True, False], [False, False, False]])
    one = min_at_k(ade, fde, prob, valid, k=1)
    np.testing.assert_allclose(one.min_fde_m, [3.0, 0.0])
    np.testing.assert_allclose(one.min_ade_m, [1.0, 0.0])
    np.testing.assert_array_equal(one.miss, [True, False])
    np.testing.assert_allclose(one.brier_min_fde_m[0], 3.0)  # p normalized over k=1: 1
    three = min_at_k(ade, fde, prob, valid, k=3)
    np.testing.assert_array_equal(three.has, [True, False])
    np.testing.assert_array_equal(three.best, [1, -1])
    # minADE is the ADE of the endpoint-best forecast (2), not the smallest ADE (1).
    np.testing.assert_allclose(three.min_ade_m, [2.0, 0.0])
    np.testing.assert_allclose(three.min_fde_m, [1.0, 0.0])
    np.testing.assert_array_equal(three.miss, [False, False])
    np.testing.assert_allclose(three.best_probability[0], 0.25)  # 0.2 / (0.6 + 0.2)
    np.testing.assert_allclose(three.brier_min_fde_m[0], 1.0 + 0.75**2)
    assert min_at_k(ade, fde, prob, valid, k=2).min_fde_m[0] == 1.0
    with pytest.raises(ValueError, match="k must be"):
        min_at_k(ade, fde, prob, valid, k=0)


def test_lateral_longitudinal_errors_and_thresholds():
    # Recorded heading north: +1 m east is 1 m to the right, +2 m north is 2 m ahead.
    err = final_error_lon_lat(np.array([[11.0, 22.0]]), np.array([10.0, 20.0]), np.pi / 2)
    np.testing.assert_allclose(err, [[2.0, -1.0]], atol=1e-12)
    np.testing.assert_allclose(latlon_thresholds(8.0, [20.0]), [[6.0, 3.0]])
    np.testing.assert_allclose(latlon_thresholds(9.0, [20.0]), [[6.0, 3.0]])  # held after 8 s
    np.testing.assert_allclose(latlon_thresholds(8.0, [0.0]), [[3.0, 1.5]])  # slow: half
    np.testing.assert_allclose(latlon_thresholds(6.0, [11.0]), [[4.4, 2.2]])
    # 5 m ahead (within 6 m) but 3.5 m aside (beyond 3 m): a miss; 1 m aside: a hit.
    lon_lat = np.array([[[5.0, 3.5], [5.0, 1.0]]])
    args = (np.ones((1, 2)), np.ones((1, 2)), np.full((1, 2), 0.5), np.ones((1, 2), bool))
    thr = latlon_thresholds(8.0, [20.0])
    assert min_at_k(*args, k=1, final_lon_lat_m=lon_lat, thresholds_m=thr).miss_latlon[0]
    assert not min_at_k(*args, k=2, final_lon_lat_m=lon_lat, thresholds_m=thr).miss_latlon[0]


def test_path_followed_within_the_cells_and_tolerance():
    cells = [shapely.box(0, -2, 5, 2), shapely.box(5, -2, 10, 2)]
    inside = np.array([[1.0, 0.0], [6.0, 1.5], [9.5, -1.9]])
    assert path_followed(inside, cells, 0.0)
    near = np.array([[1.0, 0.0], [6.0, 2.3]])  # 0.3 m outside the cells
    assert path_followed(near, cells, 0.5)
    assert not path_followed(near, cells, 0.1)
    assert not path_followed(np.array([[1.0, 0.0], [12.0, 0.0]]), cells, 0.5)
    assert not path_followed(inside, [], 0.5)


def test_project_arc_length_on_a_bent_polyline():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    stations = np.array([-2.0, 8.0, 18.0])  # arc length with 0 two metres along
    assert project_arc_length(line, stations, [4.0, 1.0]) == pytest.approx(2.0)
    assert project_arc_length(line, stations, [11.0, 5.0]) == pytest.approx(13.0)
    assert project_arc_length(line, stations, [30.0, 30.0]) == pytest.approx(18.0)


# --- branch calibration on a hand-made fork -------------------------------------------------------


def _fork_scene(x_end: float):
    """A car on lane A at x = 10 (t = 1 s) at 10 m/s straight on: lane B after the fork."""
    n = round(x_end) + 1
    xy = np.stack([np.linspace(0, x_end, n), np.zeros(n)], axis=1)
    return scene_with(fork_map(), [track_along("car", xy)])


def _occupancy(scene, t, horizon_s, p_b, p_c, rising=False) -> PathOccupancy:
    """Shared cells p = 1, then B's cells p_b and C's cells p_c (rising: from half of it)."""
    paths = candidate_paths(scene, "car", t)
    keys = np.stack([p.cell_keys for p in paths])
    valid = np.stack([p.cell_valid for p in paths])
    shared = np.stack([(keys == keys[i][None]).sum(axis=0) > 1 for i in range(len(paths))])
    p = np.ones(keys.shape)
    for i, path in enumerate(paths):
        value = p_b if path.lane_ids[-1] == "B" else p_c
        own = ~shared[i]
        p[i, own] = np.linspace(value / 2, value, own.sum()) if rising else value
    p = np.where(valid, p, 0.0)
    return PathOccupancy(
        actor_id="car",
        t_index=t,
        horizon_s=horizon_s,
        paths=tuple(paths),
        p=p,
        p_by_horizon=p[:, None, :],
        horizons_s=(horizon_s,),
        cell_keys=keys,
        cell_valid=valid,
        state=actor_state(scene, "car", t),
    )


class _Fixed(Predictor):
    """A LON stand-in that returns one hand-made prediction."""

    name = "lon"

    def __init__(self, prediction: PathOccupancy) -> None:
        self.prediction = prediction

    def predict_all(self, scene, t_index, actor_ids=None, horizon_s=9.0):
        return {"car": self.prediction} if t_index == self.prediction.t_index else {}


def _fork_part(x_end: float, horizon_s: float):
    scene = _fork_scene(x_end)
    config = TrajectoryEvalConfig(
        horizon_s=horizon_s, methods=("lon", "cv", "truth"), max_sdv_distance_m=1e6
    )
    occ = _occupancy(scene, 10, horizon_s, 0.75, 0.25)
    predictors = {"lon": _Fixed(occ), "cv": ConstantVelocityPredictor(), "truth": TruthPredictor()}
    return evaluate_scene(scene, config, predictors), config


def test_fork_passed_within_the_horizon_follows_one_branch():
    part, config = _fork_part(100.0, 9.0)  # x 10 -> 100 over 9 s: well past the fork at 50
    s = part.scores
    assert s.num_frames == 1 and s.served.all()
    np.testing.assert_allclose(s.path_probability, [0.75, 0.25], atol=1e-9)
    np.testing.assert_array_equal(s.path_followed, [True, False])
    np.testing.assert_array_equal(s.path_rank, [0, 1])
    # Constant velocity and the recorded future are exact on this straight drive.
    cv, truth = s.methods.index("cv"), s.methods.index("truth")
    assert s.ade_m[cv, 0, 0] < 1e-6 and s.ade_m[truth, 0, 0] == 0.0
    assert s.reach_valid[0] and s.reach_rank[0] == 0
    assert s.reach_true_s_m[0] == pytest.approx(90.0, abs=0.5)
    results = summarize(s, config, num_resamples=RESAMPLES)
    cal = results["branch_calibration"]
    assert (cal["n_followed_0"], cal["n_followed_1"], cal["n_followed_ge2"]) == (0, 1, 0)
    # Events (0.75, followed), (0.25, not): each off by 0.25.
    assert cal["ece"]["mean"] == pytest.approx(0.25)
    assert cal["exclusive"]["ece"]["mean"] == pytest.approx(0.25)
    assert cal["brier"] == pytest.approx(0.25**2)
    assert cal["by_rank"]["1"]["followed_share"] == 1.0
    assert cal["by_rank"]["2"]["followed_share"] == 0.0
    rel = cal["reliability"]
    assert rel["count"][2] == 1 and rel["count"][7] == 1 and sum(rel["count"]) == 2
    # LON's top path is the straight one: its miss and error follow its timing alone.
    lon = s.methods.index("lon")
    assert s.mode_valid[lon, 0].tolist() == [True, True, False]


def test_fork_not_reached_within_the_horizon_follows_both_branches():
    part, config = _fork_part(40.0, 3.0)  # x 10 -> 40: still on the shared lane A
    s = part.scores
    np.testing.assert_array_equal(s.path_followed, [True, True])
    cal = summarize(s, config, num_resamples=RESAMPLES)["branch_calibration"]
    assert cal["n_followed_ge2"] == 1 and cal["decided"] is None
    # Per path, both events happened (0.75 and 0.25 against 1); merged: one event of p 1.
    assert cal["ece"]["mean"] == pytest.approx(0.5)
    assert cal["exclusive"]["ece"]["mean"] == pytest.approx(0.0, abs=1e-9)


def test_a_merged_path_is_followed_where_any_of_its_candidate_paths_is():
    """A fork beyond the reach merges B and C into one path with C's geometry (the likelier
    leaf); the car drives on to B, so that path is followed, and the truth is read along B."""
    scene = _fork_scene(100.0)
    config = TrajectoryEvalConfig(horizon_s=9.0, methods=("lon",), max_sdv_distance_m=1e6)
    occ = _occupancy(scene, 10, 9.0, 0.05, 0.15)
    s = evaluate_scene(scene, config, {"lon": _Fixed(occ)}).scores
    np.testing.assert_allclose(s.path_probability, [1.0], atol=1e-9)
    np.testing.assert_array_equal(s.path_followed, [True])
    assert s.reach_valid[0] and s.reach_true_s_m[0] == pytest.approx(90.0, abs=0.5)


def test_running_minimum_count_matches_the_branch_tree():
    scene = _fork_scene(100.0)
    for rising in (False, True):
        occ = _occupancy(scene, 10, 9.0, 0.7, 0.3, rising=rising)
        lowered, cells = running_min_lowered(occ)
        tree = branch_tree(occ)
        assert (lowered, cells) == (tree.running_min_changed, tree.num_cells)
        assert (lowered > 0) == rising


# --- the runner on the tiny SUMO scenes -----------------------------------------------------------

CFG = TrajectoryEvalConfig(
    horizon_s=3.0,
    methods=("lon", "mtp", "ukf", "cv"),
    max_frames_per_scene=2,
    max_sdv_distance_m=1e6,
)
QUICK = replace(CFG, methods=("ukf", "cv", "truth"))
RESULT_KEYS = {
    "format",
    "config",
    "horizon_s",
    "miss_threshold_m",
    "n_actor_frames",
    "n_common",
    "n_scenes",
    "ks",
    "bootstrap",
    "methods",
    "differences",
    "branch_calibration",
    "running_minimum",
    "reach",
    "splits",
}
K_KEYS = {"min_ade_m", "min_fde_m", "miss_rate", "miss_rate_latlon", "brier_min_fde_m"}


def _run(source, out, config, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return evaluate_trajectories(
            source, out, config, progress=False, num_resamples=RESAMPLES, **kwargs
        )


@pytest.fixture(scope="module")
def quick(tiny_scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("traj_quick")
    return _run(tiny_scenes, out, QUICK), out


def test_runner_writes_every_key_with_lon_and_mtp(tiny_scenes, tiny_mtp, tmp_path):
    config = replace(CFG, mtp_model_path=str(tiny_mtp[0]))
    run = _run(tiny_scenes, tmp_path, config)
    assert run.results is not None and not run.missing and len(run.computed) == 3
    results = json.loads((tmp_path / RESULTS).read_text())
    assert results == run.results
    assert RESULT_KEYS <= set(results)
    assert results["ks"] == [1, 2, 3] and results["n_scenes"] == 3
    assert list(results["methods"]) == ["lon", "mtp", "ukf", "cv"]
    assert set(results["differences"]) == {"lon - mtp", "lon - ukf", "lon - cv"}
    assert results["n_common"] > 0
    for name, entry in results["methods"].items():
        assert entry["n_served"] + entry["n_missing"] == results["n_actor_frames"]
        for k in ("1", "3"):
            assert set(entry["k"][k]) == K_KEYS, name
            iv = entry["k"][k]["min_fde_m"]
            assert 0.0 <= iv["low"] - 1e-9 <= iv["mean"] <= iv["high"] + 1e-9
        # More forecasts never do worse (the k = 1 forecast is among the first 3).
        assert entry["k"]["3"]["min_fde_m"]["mean"] <= entry["k"]["1"]["min_fde_m"]["mean"] + 1e-9
    assert results["methods"]["mtp"]["mean_forecasts"] == 3.0
    assert results["methods"]["ukf"]["mean_forecasts"] == 1.0
    cal = results["branch_calibration"]
    assert cal["n_paths"] >= cal["n_actor_frames"] > 0
    assert 0.0 <= cal["ece"]["mean"] <= 1.0
    assert {"decided", "exclusive", "by_rank", "reliability"} <= set(cal)
    assert 0.0 <= results["running_minimum"]["share_frames_changed"] <= 1.0
    table = trajectory_table(results)
    for label in ("LON k=1", "LON k=3", "MTP k=1", "MTP k=3", "UKF k=1", "CV k=1", "LON - MTP"):
        assert label in table
    part = read_part(next((tmp_path / PARTS).glob("*.npz")))
    ex = part.examples
    assert len(ex.frame) == 1 and ex.forecast_xy_m.shape[:3] == (4, 1, 3)
    assert ex.truth_xy_m.shape == (1, 30, 2) and ex.lane_valid.any()


def test_resume_recomputes_only_the_missing_part(quick, tmp_path):
    run, out = quick
    assert run.results is not None and set(run.results["methods"]) == {"ukf", "cv", "truth"}
    assert run.results["branch_calibration"] is None
    truth = run.results["methods"]["truth"]["k"]["1"]
    assert truth["min_ade_m"]["mean"] == pytest.approx(0.0, abs=1e-9)
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    (copy / RESULTS).unlink()
    (copy / PARTS / "grid-3-00001.npz").unlink()
    source = json.loads((out / MANIFEST).read_text())["source"]
    again = _run(source, copy, QUICK)
    assert again.computed == ("grid-3-00001",)
    assert again.existing == ("grid-3-00000", "grid-3-00002")
    assert (copy / RESULTS).read_text() == (out / RESULTS).read_text()
    # Shards: the parts of two folders merge to the same results.
    a = _run(source, tmp_path / "a", QUICK, shard=(0, 2))
    assert a.results is None and a.missing == ("grid-3-00001",)
    with pytest.raises(DataFormatError, match="1 of 3 trajectory parts are missing"):
        aggregate(tmp_path / "a")
    shutil.copy(out / PARTS / "grid-3-00001.npz", tmp_path / "a" / PARTS)
    assert aggregate(tmp_path / "a", num_resamples=RESAMPLES) == run.results
    other = replace(QUICK, miss_threshold_m=1.0)
    with pytest.raises(ConfigError, match="other settings"):
        _run(source, out, other)


def test_scores_concatenate_and_select_keep_the_paths():
    part, _ = _fork_part(100.0, 9.0)
    both = TrajectoryScores.concatenate([part.scores, part.scores])
    assert both.num_frames == 2 and both.path_frame.tolist() == [0, 0, 1, 1]
    second = both.select([1])
    assert second.path_frame.tolist() == [0, 0]
    np.testing.assert_array_equal(second.path_followed, part.scores.path_followed)
    again = TrajectoryScores.from_arrays(both.to_arrays())
    np.testing.assert_array_equal(again.ade_m, both.ade_m)


@pytest.mark.parametrize(
    ("shift_m", "expected"),
    [(0.0, (0.5, 0.8, 0.2)), (20.0, (0.3, 0.6, REACH_CURVE_LEVELS[0]))],
    ids=["calibrated", "reach-20-m-short"],
)
def test_reach_levels_calibration_from_the_share_beyond(shift_m, expected):
    """Reach at level x = 100 (1 - x) m; recorded positions uniform on [shift, shift + 100]."""
    true_s = np.linspace(0.0, 100.0, 2001) + shift_m
    curve = np.broadcast_to(
        100.0 * (1.0 - REACH_CURVE_LEVELS), (len(true_s), len(REACH_CURVE_LEVELS))
    )
    block = _level_calibration(true_s, curve)
    beyond = np.asarray(block["level_curve"]["share_beyond"])
    np.testing.assert_allclose(
        beyond, np.minimum(REACH_CURVE_LEVELS + shift_m / 100.0, 1.0), atol=1e-3
    )
    cal = block["calibrated_levels"]
    assert (cal["nominal"], cal["late"], cal["early"]) == pytest.approx(expected, abs=2e-3)


def test_the_fork_part_reads_the_reach_at_every_curve_level():
    part, config = _fork_part(100.0, 9.0)
    s = part.scores
    assert s.reach_curve_s_m.shape == (1, len(REACH_CURVE_LEVELS))
    assert np.all(np.diff(s.reach_curve_s_m[0]) <= 1e-9)  # higher levels: nearer reaches
    at = {float(lvl): s.reach_curve_s_m[0, i] for i, lvl in enumerate(REACH_CURVE_LEVELS)}
    assert (at[0.5], at[0.8], at[0.2]) == pytest.approx(
        (s.reach_s_m[0], s.reach_late_s_m[0], s.reach_early_s_m[0])
    )
    results = summarize(s, config, num_resamples=RESAMPLES)
    assert set(results["reach"]["calibrated_levels"]) == {"nominal", "late", "early"}
    fig = plot_reach_levels(results)
    assert fig is not None and len(fig.axes[0].lines) >= 5  # diagonal, curve, 3 levels
    assert plot_reach_levels({"reach": None}) is None


def test_config_checks():
    with pytest.raises(ConfigError, match="unknown"):
        TrajectoryEvalConfig(methods=("lon", "nope"))
    with pytest.raises(ConfigError, match="max_modes"):
        TrajectoryEvalConfig(max_modes=0)
    cfg = TrajectoryEvalConfig(model_path="x.pt")
    assert TrajectoryEvalConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(ConfigError, match="does not exist"):
        evaluate_trajectories("nowhere", "nowhere_out", cfg, progress=False)
    levels = TrajectoryEvalConfig(reach_levels=ReachLevels(0.3, 0.6, 0.1))
    assert TrajectoryEvalConfig.from_json(json.loads(json.dumps(levels.to_json()))) == levels


def test_cli_end_to_end(quick, tmp_path, capsys):
    from lonplan.cli import main

    source = json.loads((quick[1] / MANIFEST).read_text())["source"]
    out = tmp_path / "cli"
    args = ["evaluate-trajectories", source, "--out", str(out), "--horizon-s", "3"]
    args += ["--methods", "ukf,cv", "--max-frames", "2", "--bootstrap", "50"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(args) == 0
    printed = capsys.readouterr().out
    assert "UKF k=1" in printed and "minFDE" in printed
    results = json.loads((out / RESULTS).read_text())
    assert set(results["methods"]) == {"ukf", "cv"}
    for name in ("trajectory_reliability.png", "trajectory_examples.png"):
        assert (out / name).stat().st_size > 1000, name
    assert main(["evaluate-trajectories", "--aggregate", str(out), "--bootstrap", "50"]) == 0
    assert json.loads((out / RESULTS).read_text()) == results
    assert main(["evaluate-trajectories", "--out", str(out)]) == 2
