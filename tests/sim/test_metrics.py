import numpy as np
import pytest

from lonplan.cli import main
from lonplan.errors import ConfigError
from lonplan.sim.metrics import (
    COMPARE_METRICS,
    METRICS_FORMAT_VERSION,
    aggregate,
    compare,
    compare_markdown,
    compare_table,
    near_misses_both,
    paired_bootstrap,
)


def _episode(i, collisions, km, progress, ttc=3.0, handover_safe=True):
    return {
        "episode_id": f"e{i}", "steps": 201, "at_fault_collisions": collisions,
        "collisions": collisions, "distance_km": km, "progress_m": progress, "near_misses": 0,
        "near_miss_steps": 0, "min_ttc_s": ttc, "near_misses_lanes": int(ttc < 1.5),
        "near_miss_events": [], "near_miss_lanes_events": [],
        "near_miss_lanes_steps": int(ttc < 1.5), "min_ttc_lanes_s": ttc,
        "comfort_step_share": 1.0, "comfortable": True,
        "drivable_violation_steps": 0, "red_lights": i % 2,
        "plan_cycles": 100, "fallback_cycles": 1, "cycles_with_trajectory": 100,
        "solve_time_s": [0.001, 0.002], "cycle_time_s": [0.1], "timings_s": {"total": 10.0},
        "handover_wait_s": 0.0, "handover_safe": handover_safe,
        "format_version": METRICS_FORMAT_VERSION,
    }  # fmt: skip


def test_ratio_of_sums_and_paired_differences():
    a = {"x": np.array([1.0, 0.0, 2.0]), "y": np.array([1.0, 0.0, 2.0])}
    d = {"x": np.array([1.0, 1.0, 2.0]), "y": np.array([1.0, 1.0, 2.0])}
    values, diffs = paired_bootstrap(a, d, "x", num_resamples=200)
    assert values["x"].value == pytest.approx(3.0 / 4.0)
    assert diffs["y"].value == 0.0 and diffs["y"].low == 0.0 == diffs["y"].high  # paired


def test_aggregate_pools_over_episodes():
    agg = aggregate([_episode(0, 1, 0.2, 150.0), _episode(1, 0, 0.3, 250.0, 1.0, False)])
    assert agg["at_fault_collisions_per_km"] == pytest.approx(2.0)
    assert agg["progress_m_mean"] == 200.0 and agg["min_ttc_s_min"] == 1.0
    assert agg["near_misses_lanes_per_km"] == pytest.approx(2.0)
    assert agg["fallback_rate"] == 0.01 and agg["solve_time_s_p50"] == pytest.approx(0.0015)
    assert agg["unsafe_handovers"] == 1
    assert agg["red_lights"] == 1 and agg["red_lights_per_km"] == pytest.approx(2.0)


def _events(*pairs):
    return [{"actor_id": a, "time_s": t} for a, t in pairs]


def test_near_misses_both_are_the_constant_velocity_events_the_lane_model_confirms():
    e = _episode(0, 0, 0.5, 100.0)
    # "7": confirmed 0.8 s later; "9": the lane event is another actor's; "12": 1.5 s apart.
    e["near_miss_events"] = _events(("7", 3.0), ("9", 4.0), ("12", 10.0), ("7", 15.0))
    e["near_miss_lanes_events"] = _events(("7", 3.8), ("3", 4.0), ("12", 11.5), ("7", 16.0))
    e["near_misses"], e["near_misses_lanes"] = 4, 4
    assert near_misses_both(e) == 2  # ("7", 3.0) and ("7", 15.0)
    assert near_misses_both(e, window_s=2.0) == 3
    agg = aggregate([e, _episode(1, 0, 0.5, 100.0)])
    assert agg["near_misses_both"] == 2 and agg["near_misses_both_per_km"] == pytest.approx(2.0)
    other = _episode(0, 0, 0.5, 100.0)
    result = compare({"lon": [e], "cv": [other]}, baseline="cv", num_resamples=50)
    col = result["metrics"]["near misses/km, both models"]
    assert col["values"]["lon"]["value"] == pytest.approx(4.0)
    assert col["differences"]["lon"]["value"] == pytest.approx(4.0)


def test_compare_pairs_common_episodes_and_prints_a_table():
    runs = {
        "lon": [_episode(i, 0, 0.2, 200.0) for i in range(5)],
        "cv": [_episode(i, int(i < 2), 0.2, 190.0) for i in range(6)],
    }
    result = compare(runs, baseline="cv", num_resamples=300)
    assert result["episodes"] == [f"e{i}" for i in range(5)]
    col = result["metrics"]["at-fault coll./km"]
    assert col["values"]["cv"]["value"] == pytest.approx(2.0)
    assert col["differences"]["lon"]["value"] == pytest.approx(-2.0)
    table = compare_table(result)
    assert "lon" in table and "cv" in table
    assert all(m.name in table for m in COMPARE_METRICS)
    with pytest.raises(ConfigError, match=r"baseline 'lon:old' is none of .*'lon', 'cv'"):
        compare(runs, baseline="lon:old", num_resamples=10)


def test_compare_markdown_carries_the_intervals_event_counts_and_solve_times():
    lon = [_episode(i, 0, 0.2, 200.0) for i in range(4)]
    cv = [_episode(i, int(i == 0), 0.2, 190.0, ttc=1.0 if i < 3 else 3.0) for i in range(4)]
    for e in lon + cv:
        e["solve_cpu_s"] = [0.002, 0.004]
        e["timings_s"] = {"total": 10.0, "cpu": 8.0 if e in lon else 12.0}
    cv[1]["cycles_with_trajectory"] = 99
    result = compare({"lon": lon, "cv": cv}, baseline="lon", num_resamples=100)
    assert result["totals"]["cv"]["near_misses_lanes"] == 3
    lines = compare_markdown(result).splitlines()
    assert lines[0].startswith("4 paired episodes, baseline LON")
    header, rule, base, other = lines[2:6]
    assert header.count("|") == rule.count("|") == base.count("|") == other.count("|")
    assert base.startswith("| LON | 0.00 [0.00, 0.00] (0) |")
    assert "| 200.0 [200.0, 200.0] m |" in base and "| 3.0 / 4 ms | 1.5 / 2 ms |" in base
    cells = [c.strip() for c in other.strip("|").split("|")]
    assert cells[0] == "CV" and cells[1].startswith("0.25 (d +0.25 [") and cells[1].endswith(" (1)")
    assert cells[3].startswith("3.75 (d +3.75 [") and cells[3].endswith(" (3)")  # lanes, /km
    assert cells[6] == "190.0 (d -10.0 [-10.0, -10.0]) m"
    assert cells[-2:] == ["400 (99.75 %)", "12 s"]


def _started(e, sdv="7", wait=0.0, x=10.0, y=5.0, v=8.0):
    return {**e, "sdv_id": sdv, "handover_wait_s": wait,
            "trace": {"x_m": [x, x + 0.8], "y_m": [y, y], "speed_mps": [v, v]}}  # fmt: skip


def test_compare_leaves_out_episodes_that_the_runs_did_not_start_alike():
    # SUMO repeats a warm-up only nearly: centimetres apart the runs still pair; another SDV,
    # another handover moment or a start metres apart (another car ahead) do not.
    lon = [_started(_episode(i, 0, 0.2, 200.0)) for i in range(5)]
    progress = [100.0, 1000.0, 1000.0, 1000.0, 300.0]
    cv = [_started(_episode(i, int(i == 1), 0.2, progress[i])) for i in range(5)]
    cv[0] = _started(cv[0], y=5.0 + 0.11)
    cv[1] = _started(cv[1], sdv="8")
    cv[2] = _started(cv[2], wait=2.3)
    cv[3] = _started(cv[3], x=12.0, v=9.9)
    result = compare({"lon": lon, "cv": cv}, baseline="lon", num_resamples=50)
    assert result["episodes"] == ["e0", "e4"]
    assert sorted(result["unpaired"]) == ["e1", "e2", "e3"]
    assert result["unpaired"]["e3"]["cv"] == "SDV 7 after 0.0 s at (12.0, 5.0) m, 9.9 m/s"
    # the left-out episodes count nowhere: cv's collision (e1) and its progress there
    assert result["metrics"]["at-fault coll./km"]["values"]["cv"]["value"] == 0.0
    assert result["metrics"]["progress (m)"]["values"]["cv"]["value"] == pytest.approx(200.0)
    table = compare_table(result)
    assert table.startswith("2 paired episodes")
    assert "left out, not started alike in every run: e2 (lon: SDV 7 after 0.0 s" in table
    # results without a trace (older tests, hand-made files) pair by SDV and wait alone
    bare = compare({"a": [_episode(0, 0, 0.2, 1.0)], "b": [_episode(0, 0, 0.2, 2.0)]})
    assert bare["episodes"] == ["e0"] and bare["unpaired"] == {}


def test_cli_compare(tmp_path, capsys):
    import json

    for name, coll in (("lon", 0), ("cv", 1)):
        folder = tmp_path / name / "episodes"
        folder.mkdir(parents=True)
        (tmp_path / name / "run.json").write_text(json.dumps({"settings": {"predictor": name}}))
        for i in range(3):
            (folder / f"e{i}.json").write_text(json.dumps(_episode(i, coll, 0.2, 100.0)))
    assert main(["simulate", "--compare", str(tmp_path / "lon"), str(tmp_path / "cv")]) == 0
    out = capsys.readouterr().out
    assert "3 paired episodes" in out and "baseline lon" in out
    figure = tmp_path / "cmp.png"
    dirs = [str(tmp_path / "lon"), str(tmp_path / "cv")]
    assert main(["simulate", "--compare", *dirs, "--json", "--figure", str(figure)]) == 0
    printed = capsys.readouterr()
    assert json.loads(printed.out)["baseline"] == "lon"  # stdout: the JSON alone
    assert f"figure: {figure}" in printed.err and figure.stat().st_size > 0
    assert main(["simulate", "--compare", *dirs, "--markdown"]) == 0
    assert "| LON | 0.00 [0.00, 0.00] (0) |" in capsys.readouterr().out
    assert main(["simulate", "--compare", *dirs, "--markdown", "--json"]) == 2
    assert main(["simulate", "--episodes", "1"]) == 2  # no --out: a user error
    (tmp_path / "cv" / "run.json").write_text(
        json.dumps({"settings": {"predictor": "cv", "seed": 5}})
    )
    assert main(["simulate", "--compare", str(tmp_path / "lon"), str(tmp_path / "cv")]) == 2
    # runs from before regulate_junctions existed pair with unregulated runs only
    (tmp_path / "lon" / "run.json").write_text(json.dumps({"settings": {"predictor": "lon"}}))
    (tmp_path / "cv" / "run.json").write_text(
        json.dumps({"settings": {"predictor": "cv", "regulate_junctions": True}})
    )
    assert main(["simulate", "--compare", str(tmp_path / "lon"), str(tmp_path / "cv")]) == 2
    assert "regulate_junctions" in capsys.readouterr().err
    (tmp_path / "cv" / "run.json").write_text(
        json.dumps({"settings": {"predictor": "cv", "regulate_junctions": False}})
    )
    assert main(["simulate", "--compare", str(tmp_path / "lon"), str(tmp_path / "cv")]) == 0


def test_cli_compare_pools_the_runs_of_several_networks(tmp_path, capsys):
    import json

    def run(folder, name, network, episodes):
        (folder / "episodes").mkdir(parents=True)
        settings = {"predictor": name, "network": network, "regulate_junctions": True}
        (folder / "run.json").write_text(json.dumps({"settings": settings}))
        for e in episodes:
            (folder / "episodes" / f"{e['episode_id']}.json").write_text(json.dumps(e))

    def episodes(network, n, progress):
        out = [_episode(i, 0, 0.2, progress) for i in range(n)]
        for e in out:
            e["episode_id"] = f"{network}-{e['episode_id']}"
        return out

    run(tmp_path / "grid_lon", "lon", "grid", episodes("grid", 3, 100.0))
    run(tmp_path / "grid_cv", "cv", "grid", episodes("grid", 3, 110.0))
    run(tmp_path / "spider_lon", "lon", "spider", episodes("spider", 2, 100.0))
    run(tmp_path / "spider_cv", "cv", "spider", episodes("spider", 2, 90.0))
    dirs = [str(tmp_path / d) for d in ("grid_lon", "grid_cv", "spider_cv", "spider_lon")]
    assert main(["simulate", "--compare", *dirs]) == 2  # two traffics: not paired
    assert "--pool" in capsys.readouterr().err
    assert main(["simulate", "--compare", *dirs, "--pool", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert len(result["episodes"]) == 5 and result["baseline"] == "lon"
    progress = result["metrics"]["progress (m)"]["differences"]["cv"]["value"]
    assert progress == pytest.approx((3 * 10.0 - 2 * 10.0) / 5)
    # a traffic without one of the predictors, or with one of them twice, is refused
    assert main(["simulate", "--compare", *dirs[:3], "--pool"]) == 2
    assert "not ['cv', 'lon']" in capsys.readouterr().err
    assert main(["simulate", "--compare", *dirs, dirs[0], "--pool"]) == 2
    assert "both lon's" in capsys.readouterr().err


def test_cli_passes_unregulated_junctions_on(monkeypatch, tmp_path):
    from lonplan.sim import runner

    seen = []

    def fake(out, config, *args, **kwargs):
        seen.append(config.regulate_junctions)
        raise SystemExit(0)

    monkeypatch.setattr(runner, "simulate", fake)
    base = ["simulate", "--episodes", "1", "--out", str(tmp_path / "r")]
    for extra in ([], ["--unregulated-junctions"]):
        with pytest.raises(SystemExit):
            main([*base, *extra])
    assert seen == [True, False]


def test_comparison_figure_draws_every_predictor(tmp_path):
    from lonplan.errors import DataFormatError
    from lonplan.sim.compare_plot import (
        DIFFERENCES,
        NEAR_MISSES,
        plot_comparison,
        save_comparison_figure,
    )

    runs = {
        "lon": [_episode(i, 0, 0.2, 200.0 + i) for i in range(6)],
        "cv": [_episode(i, int(i < 2), 0.2, 190.0, ttc=1.0 + i) for i in range(6)],
        "ukf": [_episode(i, 0, 0.15, 150.0) for i in range(6)],
    }
    result = compare(runs, baseline="lon", num_resamples=200)
    fig = plot_comparison(result)
    axes = fig.get_axes()
    assert len(axes) == len(NEAR_MISSES) + len(DIFFERENCES)
    assert [ax.get_title() for ax in axes[: len(NEAR_MISSES)]] == list(NEAR_MISSES.values())
    legend = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert legend == ["LON (baseline)", "CV", "UKF"]
    # The differences are drawn against LON: one row per other predictor, zero marked.
    coll = axes[len(NEAR_MISSES)]
    assert [t.get_text() for t in coll.get_yticklabels()] == ["CV", "UKF"]
    d_cv = result["metrics"]["at-fault coll./ep"]["differences"]["cv"]["value"]
    assert coll.lines[0].get_xdata()[0] == pytest.approx(d_cv)
    path = save_comparison_figure(result, tmp_path / "cmp.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(plot_comparison(compare({"lon": runs["lon"]})).get_axes()) == len(axes)
    with pytest.raises(DataFormatError, match="no paired episode"):
        plot_comparison(compare({"lon": runs["lon"], "cv": []}, baseline="lon"))


def test_diff_runs_names_the_episodes_whose_outcome_moved():
    from lonplan.sim.rundiff import diff_runs, diff_table

    old = [_episode(i, 0, 0.2, 100.0) for i in range(4)]
    new = [dict(e) for e in old[1:]] + [_episode(9, 0, 0.2, 100.0)]
    new[0]["progress_m"] = 100.04  # within the tolerance: the same
    new[1]["progress_m"], new[1]["fallback_cycles"] = 120.0, 3
    new[2]["near_miss_events"] = [{"actor_id": "5", "time_s": 2.0}]
    new[2]["near_miss_lanes_events"] = [{"actor_id": "5", "time_s": 2.5}]
    new[2]["sdv_id"] = "12"
    diff = diff_runs(old, new)
    assert diff.common == 3 and diff.only_old == ("e0",) and diff.only_new == ("e9",)
    assert [c.episode_id for c in diff.changed] == ["e2", "e3"]
    assert diff.changed[0].changes == (
        ("progress_m", 100.0, 120.0),
        ("fallback_cycles", 1.0, 3.0),
    )
    # a derived value (both models) and another SDV are differences too
    assert [k for k, _, _ in diff.changed[1].changes] == ["sdv_id", "near_misses_both"]
    text = diff_table(diff)
    assert "e2  progress_m 100 -> 120; fallback_cycles 1 -> 3" in text
    assert "2 of 3 common episodes differ" in text and "in the old run only: e0" in text
    assert diff_runs(old, old).changed == ()
    # a value that the older results lack is left out, not an error
    newer = [{**e, "route_overrides": 2} for e in old]
    assert diff_runs(old, newer).changed == ()
    assert diff_runs(newer, [{**e, "route_overrides": 0} for e in old]).changed[0].changes == (
        ("route_overrides", 2.0, 0.0),
    )


def test_cli_diff(tmp_path, capsys):
    import json

    def run(name, progress, seed=7):
        folder = tmp_path / name
        (folder / "episodes").mkdir(parents=True)
        settings = {"predictor": "lon", "seed": seed}
        (folder / "run.json").write_text(json.dumps({"settings": settings}))
        for i, p in enumerate(progress):
            (folder / "episodes" / f"e{i}.json").write_text(json.dumps(_episode(i, 0, 0.2, p)))
        return str(folder)

    old, new = run("old", [100.0, 50.0]), run("new", [100.0, 80.0])
    assert main(["simulate", "--diff", old, new]) == 0
    assert "e1  progress_m 50 -> 80\n1 of 2 common episodes differ" in capsys.readouterr().out
    assert main(["simulate", "--diff", old, new, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["changed"] == {"e1": {"progress_m": {"old": 50.0, "new": 80.0}}}
    assert main(["simulate", "--diff", old, run("other", [100.0], seed=3)]) == 2  # not paired
    assert main(["simulate", "--diff", old, new, "--compare", old]) == 2
