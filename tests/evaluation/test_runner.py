"""The evaluation runner on the tiny SUMO scenes: metrics.json, resume, shards, the CLI."""

from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import pytest

from lonplan.errors import ConfigError, DataFormatError
from lonplan.evaluation.runner import (
    METRICS,
    PARTS,
    EvaluationConfig,
    aggregate,
    evaluate,
    parse_shard,
    read_part,
    select_actor_frames,
)
from lonplan.map.lane_map import LaneMap
from lonplan.scene import ActorKind, Scene
from tests.synthetic import lane_from_centerline, straight, track_along

# 3 s horizon (the tiny scenes last 8 s), no SDV-distance cut (their SDV is far from most
# vehicles), 4 actor-frames per scene, few Monte Carlo samples: seconds, not minutes.
CFG = EvaluationConfig(
    horizon_s=3.0,
    methods=("lon", "ukf", "cv"),
    mc_samples=40,
    max_frames_per_scene=4,
    max_sdv_distance_m=1e6,
)
# Resume, kill and shard tests rerun the evaluation: without LON (torch) they take a second.
QUICK = EvaluationConfig(**{**CFG.to_json(), "methods": ("ukf", "cv"), "mc_samples": 20})
RESAMPLES = 100
METHOD_KEYS = {
    "overall",
    "positive",
    "negative",
    "positive_by_time",
    "modes_by_range",
    "pr_auc",
    "soft_iou",
    "ece",
    "ece_above",
    "brier",
    "n_actor_frames",
    "n_missing",
    "reliability",
}


def _run(source, out, config=CFG, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return evaluate(source, out, config, progress=False, num_resamples=RESAMPLES, **kwargs)


@pytest.fixture(scope="module")
def base(tiny_scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_base")
    run = _run(tiny_scenes, out)
    return run, out


@pytest.fixture(scope="module")
def quick(tiny_scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("eval_quick")
    run = _run(tiny_scenes, out, config=QUICK)
    return run, out


def test_metrics_json_has_every_key(base):
    run, out = base
    assert run.metrics is not None and not run.missing
    assert len(run.computed) == 3 and not run.existing
    metrics = json.loads((out / METRICS).read_text())
    assert metrics == run.metrics
    assert set(metrics["methods"]) == {"lon", "ukf", "cv"}
    assert metrics["n_actor_frames"] == 12 and metrics["n_scenes"] == 3
    for name, entry in metrics["methods"].items():
        assert METHOD_KEYS <= set(entry), name
        assert entry["n_actor_frames"] == 12
        for key in ("overall", "positive", "negative", "pr_auc", "soft_iou", "ece", "brier"):
            iv = entry[key]
            assert iv["low"] - 1e-9 <= iv["mean"] <= iv["high"] + 1e-9, (name, key)
            assert 0.0 <= iv["mean"] <= 1.0
        assert entry["positive_by_time"]["times_s"] == [1.0, 2.0, 3.0]
        assert len(entry["modes_by_range"]["mean"]) == 7
    # Each frame's overall likelihood is f positive + (1 - f) negative (f ~ 1 % here).
    lon = metrics["methods"]["lon"]
    assert lon["overall"]["mean"] > lon["negative"]["mean"] - 0.02
    assert set(metrics["differences"]) == {"lon - ukf", "lon - cv"}
    assert set(metrics["differences"]["lon - ukf"]) >= {"overall", "positive", "ece"}
    splits = metrics["splits"]
    assert (
        splits["intersection"]["n_actor_frames"] + splits["not_intersection"]["n_actor_frames"]
        == 12
    )
    assert metrics["config"]["horizon_s"] == 3.0


def test_lon_mtp_and_ukf_side_by_side(tiny_scenes, tiny_mtp, tmp_path):
    settings = {"methods": ("lon", "mtp", "ukf"), "max_frames_per_scene": 1, "mc_samples": 20}
    config = EvaluationConfig(**{**CFG.to_json(), **settings, "mtp_model_path": str(tiny_mtp[0])})
    run = _run(tiny_scenes, tmp_path, config=config)
    assert run.metrics is not None
    assert list(run.metrics["methods"]) == ["lon", "mtp", "ukf"]
    assert set(run.metrics["differences"]) == {"lon - mtp", "lon - ukf"}
    mtp = run.metrics["methods"]["mtp"]
    assert METHOD_KEYS <= set(mtp) and mtp["n_actor_frames"] == 3 and mtp["n_missing"] == 0


def test_parts_hold_scores_and_heatmap_grids(base):
    _, out = base
    parts = sorted((out / PARTS).glob("*.npz"))
    assert [p.stem for p in parts] == ["grid-3-00000", "grid-3-00001", "grid-3-00002"]
    part = read_part(parts[0])
    assert part.scores.num_frames == 4
    assert part.heat_grids.shape == (3, 2, 150, 150) and part.heat_truth.shape == (2, 150, 150)
    # The kept truth grids are what was scored: the actor's own cells are occupied.
    assert part.heat_truth[:, 74:76, 74:76].all()
    assert ((part.heat_grids >= 0) & (part.heat_grids <= 1)).all()


def test_resume_recomputes_only_the_missing_part_and_gives_identical_metrics(quick, tmp_path):
    _, out = quick
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    (copy / METRICS).unlink()
    (copy / PARTS / "grid-3-00001.npz").unlink()
    # A killed writer leaves at most a temporary file, never a truncated part.
    (copy / PARTS / ".grid-3-00001.npz.abc.tmp").write_bytes(b"partial")
    run = _run(_source(quick), copy, config=QUICK)
    assert run.computed == ("grid-3-00001",)
    assert run.existing == ("grid-3-00000", "grid-3-00002")
    assert (copy / METRICS).read_text() == (out / METRICS).read_text()


def _source(run_and_out):
    _, out = run_and_out
    return json.loads((out / "evaluation.json").read_text())["source"]


def test_a_run_killed_after_its_first_part_resumes(quick, tmp_path):
    source = _source(quick)

    def kill(name, count):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run(source, tmp_path, config=QUICK, on_part=kill)
    assert len(list((tmp_path / PARTS).glob("*.npz"))) == 1
    assert not (tmp_path / METRICS).exists()
    run = _run(source, tmp_path, config=QUICK)
    assert len(run.computed) == 2 and len(run.existing) == 1
    assert (tmp_path / METRICS).read_text() == (quick[1] / METRICS).read_text()


def test_shards_partition_the_scenes_and_merge_to_the_same_metrics(quick, tmp_path):
    source = _source(quick)
    a = _run(source, tmp_path / "a", config=QUICK, shard=(0, 2))
    b = _run(source, tmp_path / "b", config=QUICK, shard=(1, 2))
    assert a.computed == ("grid-3-00000", "grid-3-00002") and a.missing == ("grid-3-00001",)
    assert b.computed == ("grid-3-00001",) and b.metrics is None
    with pytest.raises(DataFormatError, match="1 of 3 parts are missing"):
        aggregate(tmp_path / "a")
    shutil.copy(tmp_path / "b" / PARTS / "grid-3-00001.npz", tmp_path / "a" / PARTS)
    merged = aggregate(tmp_path / "a", num_resamples=RESAMPLES)
    assert merged == quick[0].metrics


def test_other_settings_in_the_same_folder_are_refused(quick):
    _, out = quick
    other = EvaluationConfig(**{**QUICK.to_json(), "mc_samples": 10})
    with pytest.raises(ConfigError, match="other settings"):
        _run(_source(quick), out, config=other)


def test_config_and_shard_checks():
    with pytest.raises(ConfigError, match="unknown"):
        EvaluationConfig(methods=("lon", "nope"))
    with pytest.raises(ConfigError, match="duplicates"):
        EvaluationConfig(methods=("ukf", "ukf"))
    with pytest.raises(ConfigError, match="mc_samples"):
        EvaluationConfig(mc_samples=0)
    assert parse_shard("1/4") == (1, 4)
    for bad in ("4/4", "1", "a/b", "0/0"):
        with pytest.raises(ConfigError):
            parse_shard(bad)
    cfg = EvaluationConfig(model_path="x.pt")
    assert EvaluationConfig.from_json(cfg.to_json()) == cfg
    with pytest.raises(ConfigError, match="does not exist"):
        evaluate("nowhere", "nowhere_out", cfg, progress=False)
    np.testing.assert_array_equal(EvaluationConfig(horizon_s=6.0).times_s, [1, 2, 3, 4, 5, 6])


# --- actor-frame selection on a hand-made scene -----------------------------------------------


def _selection_scene() -> Scene:
    """Road along x; lane J (x 62..90) is a junction. 12 s at 10 Hz; the SDV at x = 0..12."""
    lanes = [
        lane_from_centerline("A", straight(-20, 62, n=17), successors=("J",)),
        lane_from_centerline(
            "J", straight(62, 90, n=7), predecessors=("A",), successors=("B",), is_intersection=True
        ),
        lane_from_centerline("B", straight(90, 400, n=32), predecessors=("J",)),
    ]
    t = np.arange(121) * 0.1

    def moving(x0, speed):
        return np.stack([x0 + speed * t, np.zeros_like(t)], 1)

    gap = np.ones(121, bool)
    gap[80] = False
    tracks = [
        track_along("AV", moving(0.0, 1.0)),
        track_along("good", moving(10.0, 5.0)),  # reaches the junction (x 62) at 10.4 s
        track_along("slow", moving(20.0, 0.3)),
        track_along("far", moving(80.0, 5.0)),  # 80 m from the SDV at t = 0
        track_along("walker", moving(5.0, 1.5), kind=ActorKind.PEDESTRIAN),
        track_along("gap", moving(15.0, 5.0), valid=gap),
    ]
    return Scene(
        scene_id="selection",
        map=LaneMap(lanes, map_id="junction"),
        timestamps_s=t,
        tracks={tr.track_id: tr for tr in tracks},
        sdv_id="AV",
    )


def test_actor_frame_selection_follows_the_paper():
    scene = _selection_scene()
    cfg = EvaluationConfig(horizon_s=3.0, methods=("ukf",))
    frames = select_actor_frames(scene, cfg)
    # Steps 10, 20, ..., 90: 1 s of history before, 3 s of future within the 12 s.
    assert {f.actor_id for f in frames} == {"good", "gap"}
    assert sorted(f.t_index for f in frames if f.actor_id == "good") == list(range(10, 100, 10))
    # "gap" is not observed at step 80: frames whose history or horizon hold it are out.
    assert sorted(f.t_index for f in frames if f.actor_id == "gap") == [10, 20, 30, 40]
    # "good" is at x = 10 + 5 t: its centre enters J (x >= 62) within [t, t + 3 s] from
    # t = 8 s on (at 7 s it only reaches x = 60).
    inside = {f.t_index for f in frames if f.actor_id == "good" and f.in_intersection}
    assert inside == {80, 90}
    capped = select_actor_frames(scene, EvaluationConfig(horizon_s=3.0, max_frames_per_scene=3))
    assert len(capped) == 3
    assert capped[0] == frames[0] and capped[-1] == frames[-1]
    wide = EvaluationConfig(horizon_s=3.0, max_sdv_distance_m=1e6)
    assert "far" in {f.actor_id for f in select_actor_frames(scene, wide)}


# --- the command line ----------------------------------------------------------------------------


def test_cli_end_to_end(quick, tmp_path, capsys):
    from lonplan.cli import main

    source = _source(quick)
    out = tmp_path / "cli"
    args = ["evaluate", source, "--out", str(out), "--horizon-s", "3", "--methods", "ukf,cv"]
    args += ["--max-frames", "2", "--mc-samples", "20", "--bootstrap", "50"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(args) == 0
    printed = capsys.readouterr().out
    assert "Unscented Kalman Filter" in printed and "Soft-IoU" in printed
    metrics = json.loads((out / METRICS).read_text())
    assert set(metrics["methods"]) == {"ukf", "cv"}
    for name in ("figure5_heatmaps.png", "figure6_likelihood_and_modes.png", "reliability.png"):
        assert (out / name).stat().st_size > 1000, name
    assert main(["evaluate", "--aggregate", str(out), "--bootstrap", "50"]) == 0
    assert json.loads((out / METRICS).read_text()) == metrics
    assert main(["evaluate", "--out", str(out)]) == 2  # no SOURCE
    assert main(["evaluate", source, "--out", str(out), "--shard", "2/2"]) == 2
