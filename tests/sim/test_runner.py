import importlib.metadata
import json
from pathlib import Path

import pytest

from lonplan.errors import ConfigError
from lonplan.sim import runner
from lonplan.sim.metrics import AGGREGATE_KEYS, EPISODE_KEYS, METRICS_FORMAT_VERSION
from lonplan.sim.runner import METRICS_FILE, parse_shard, simulate
from tests.sim.conftest import short_config


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, inputs_cache):
    out = tmp_path_factory.mktemp("run") / "oracle"
    config = short_config(predictor="oracle")
    summary = simulate(out, config, 1, progress=False, inputs_cache=inputs_cache)
    assert len(summary.ran) == 1 and not summary.failed
    return out


def test_metrics_json_has_every_key(run_dir):
    metrics = json.loads((run_dir / METRICS_FILE).read_text())
    assert metrics["format"] == "lonplan_closed_loop"
    assert set(metrics["aggregate"]) == set(AGGREGATE_KEYS)
    assert metrics["aggregate"]["episodes"] == 1
    assert len(metrics["episodes"]) == 1
    for e in metrics["episodes"]:
        assert set(EPISODE_KEYS) <= set(e)
        assert e["plan_cycles"] == e["cycles_with_trajectory"] == 10  # the oracle-fed planner
    assert metrics["aggregate"]["solve_time_s_p50"] is not None
    assert (run_dir / "strip_grid-3-00000.png").stat().st_size > 1000
    # the SUMO that simulated, which pip's libsumo may give another version than the binary's
    run = json.loads((run_dir / runner.RUN_FILE).read_text())
    assert run["sumo_api"] == metrics["sumo_api"]
    if run["sumo_api"] == "libsumo":
        assert run["sumo_api_version"] == importlib.metadata.version("libsumo")
    else:
        assert run["sumo_api_version"] == run["sumo_version"]


def test_rerun_skips_finished_episodes(run_dir, monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("a finished episode was run again")

    monkeypatch.setattr(runner, "run_episode", boom)
    summary = simulate(run_dir, short_config(predictor="oracle"), 1, progress=False)
    assert summary.ran == () and len(summary.skipped) == 1


def test_other_settings_are_refused(run_dir):
    with pytest.raises(ConfigError, match="other settings"):
        simulate(run_dir, short_config(predictor="oracle", seed=4), 1, progress=False)


def test_a_run_from_before_regulate_junctions_resumes_unregulated_only(run_dir, tmp_path):
    # Runs written before the setting existed had the unregulated centre.
    old = tmp_path / "old"
    old.mkdir()
    record = json.loads((run_dir / runner.RUN_FILE).read_text())
    del record["settings"]["regulate_junctions"]
    (old / runner.RUN_FILE).write_text(json.dumps(record))
    unregulated = short_config(predictor="oracle", regulate_junctions=False)
    runner._check_run(old, unregulated)
    with pytest.raises(ConfigError, match="regulate_junctions: False there, True now"):
        runner._check_run(old, short_config(predictor="oracle"))


def test_a_failed_episode_is_recorded_and_retried(tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("sumo exploded")

    monkeypatch.setattr(runner, "run_episode", boom)
    config = short_config(predictor="sumo")
    summary = simulate(tmp_path, config, 3, shard=(1, 2), progress=False)
    assert (
        list(summary.failed) == ["grid-3-00001"]
        and "sumo exploded" in summary.failed["grid-3-00001"]
    )
    assert (tmp_path / "episodes" / "grid-3-00001.error.txt").is_file()
    metrics = json.loads((tmp_path / METRICS_FILE).read_text())
    assert metrics["failed"] == ["grid-3-00001"] and metrics["episodes"] == []


def test_parse_shard():
    assert parse_shard("1/4") == (1, 4)
    for bad in ("4/4", "a/b", "1"):
        with pytest.raises(ConfigError):
            parse_shard(bad)


@pytest.mark.slow
def test_workers_and_shards_fill_one_run(tmp_path):
    config = short_config(predictor="sumo")
    a = simulate(tmp_path, config, 4, shard=(0, 2), workers=2, progress=False)
    b = simulate(tmp_path, config, 4, shard=(1, 2), workers=2, progress=False)
    assert sorted(a.ran + b.ran) == [config.episode_id(i) for i in range(4)]
    assert b.metrics["aggregate"]["episodes"] == 4


@pytest.mark.parametrize("older", ["format_1", "format_2"])
def test_results_of_an_older_format_are_refused(run_dir, tmp_path, older):
    (tmp_path / "episodes").mkdir()
    result = json.loads(next((run_dir / "episodes").glob("*.json")).read_text())
    assert result["format_version"] == METRICS_FORMAT_VERSION
    del result["format_version"]  # formats 1 and 2 did not record it
    if older == "format_1":
        del result["near_misses_lanes"]
    (tmp_path / "episodes" / "old.json").write_text(json.dumps(result))
    with pytest.raises(ConfigError, match=f"metrics format {older[-1]}, "):
        runner.load_episodes(tmp_path)


def test_episodes_run_on_one_torch_thread_and_the_callers_count_is_restored(monkeypatch):
    import torch

    seen = []
    monkeypatch.setattr(runner, "_episode_job", lambda job: seen.append(torch.get_num_threads()))
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        list(runner._jobs(short_config(), Path("unused"), [0], 1, None, None))
        assert seen == [1]  # a lone episode, in this process
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_each_episode_of_a_run_gets_a_fresh_process(monkeypatch):
    # libsumo carries state between the simulations of one process (grid episode 27 started
    # otherwise after a dozen episodes): every episode of a run has a process of its own,
    # with one worker too.
    made = []

    class Pool:
        def __init__(self, processes, initializer=None, maxtasksperchild=None):
            made.append((processes, initializer, maxtasksperchild))

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def imap_unordered(self, func, jobs):
            return [(job[1], "", 0.0) for job in jobs]

    class Spawn:
        pass

    Spawn.Pool = Pool
    monkeypatch.setattr(runner.multiprocessing, "get_context", lambda method: Spawn)
    for workers in (1, 2):
        ran = list(runner._jobs(short_config(), Path("unused"), [0, 1, 2], workers, None, None))
        assert [r[0] for r in ran] == [0, 1, 2]
    assert made == [(1, runner._init_worker, 1), (2, runner._init_worker, 1)]
