"""``lonplan simulate``: closed-loop episodes in SUMO, and the table across predictors.

``lonplan simulate --network spider --episodes 50 --predictor lon --seed 0 --out DIR``
runs (or resumes) a run folder; ``lonplan simulate --compare DIR1 DIR2 ...`` prints the
paired table of the runs' common episodes (``--markdown``: as a markdown table with the
event counts and the QP's time percentiles; ``--figure PNG``: and its figure,
:mod:`lonplan.sim.compare_plot`); with ``--pool`` the folders may be of several traffics
(networks, seeds), one run of each predictor per traffic, and each predictor's episodes are
pooled over them, every episode still paired with its own traffic's. ``lonplan simulate
--diff OLD NEW`` lists the episodes whose outcome differs between two runs of one traffic
(:mod:`lonplan.sim.rundiff`). Registered into the main parser by :func:`register` (heavy
imports happen when the command runs).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _cmd_simulate(args: argparse.Namespace) -> int:
    from lonplan.errors import ConfigError

    if args.compare and args.diff:
        raise ConfigError("simulate takes --compare DIR ... or --diff OLD NEW, not both")
    if args.compare:
        return _compare(args)
    if args.diff:
        return _diff(args)
    if args.out is None or args.episodes is None:
        raise ConfigError(
            "simulate needs --out DIR and --episodes N (or --compare DIR ..., --diff OLD NEW)"
        )
    from lonplan.config import ReachLevels
    from lonplan.sim.episode import SimConfig
    from lonplan.sim.runner import METRICS_FILE, parse_shard, simulate

    config = SimConfig(
        network=args.network,
        predictor=args.predictor,
        seed=args.seed,
        warmup_s=args.warmup_s,
        traffic_factor=args.traffic_factor,
        regulate_junctions=not args.unregulated_junctions,
        duration_s=args.duration_s,
        drivers=args.drivers,
        plan_preset=args.plan_preset,
        reach_levels=ReachLevels.parse(args.reach_levels),
    )
    run = simulate(
        args.out,
        config,
        args.episodes,
        shard=parse_shard(args.shard),
        workers=args.workers,
        progress=not args.json,
        strip_episode=None if args.no_strip else 0,
        inputs_cache=args.inputs_cache,
    )
    agg = run.metrics["aggregate"]
    if args.json:
        print(json.dumps(agg, indent=2))
    else:
        print(
            f"episodes: {len(run.ran)} run, {len(run.skipped)} already done, "
            f"{len(run.failed)} failed ({run.elapsed_s:.0f} s)"
        )
        for episode_id, message in run.failed.items():
            print(f"  failed {episode_id}: {message}")
        print(_aggregate_table(config.predictor, agg))
        print(f"metrics: {Path(args.out) / METRICS_FILE}")
    return 1 if run.failed else 0


def _compare(args: argparse.Namespace) -> int:
    from lonplan.errors import ConfigError
    from lonplan.sim.metrics import compare, compare_markdown, compare_table

    if args.json and args.markdown:
        raise ConfigError("--compare prints JSON (--json) or a markdown table (--markdown)")
    runs = _pooled_runs(args.compare) if args.pool else _paired_runs(args.compare)
    result = compare(runs, baseline=args.baseline, num_resamples=args.bootstrap)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print(compare_markdown(result) if args.markdown else compare_table(result))
    if args.figure is not None:
        from lonplan.sim.compare_plot import save_comparison_figure

        # On stderr: with --json, stdout holds the JSON alone.
        print(f"figure: {save_comparison_figure(result, args.figure)}", file=sys.stderr)
    return 0


def _diff(args: argparse.Namespace) -> int:
    from lonplan.sim.rundiff import diff_runs, diff_table

    old, new = _paired_runs(args.diff).values()
    diff = diff_runs(old, new)
    print(json.dumps(diff.to_json(), indent=1) if args.json else diff_table(diff))
    return 0


def _read_run(folder: str) -> tuple[Path, str, dict[str, Any]]:
    """(folder, predictor name, traffic settings) of a run folder."""
    from lonplan.errors import ConfigError
    from lonplan.sim.episode import SETTINGS_BEFORE, SimConfig
    from lonplan.sim.runner import RUN_FILE

    path = Path(folder)
    run_file = path / RUN_FILE
    if not run_file.is_file():
        raise ConfigError(f"{path}: not a closed-loop run folder (no {RUN_FILE})")
    settings = {**SETTINGS_BEFORE, **json.loads(run_file.read_text())["settings"]}
    traffic = {k: settings.get(k) for k in SimConfig().traffic_key()}
    return path, str(settings.get("predictor", path.name)), traffic


def _paired_runs(folders: list[str]) -> dict[str, list[dict[str, Any]]]:
    """Predictor -> episodes of runs of one traffic (a second run of a name: ``name:folder``)."""
    from lonplan.errors import ConfigError
    from lonplan.sim.runner import load_episodes

    runs: dict[str, list[dict[str, Any]]] = {}
    first: tuple[Path, dict[str, Any]] | None = None
    for folder in folders:
        path, name, traffic = _read_run(folder)
        if first is None:
            first = (path, traffic)
        elif traffic != first[1]:
            differ = sorted(k for k in traffic if traffic[k] != first[1][k])
            raise ConfigError(
                f"{path} and {first[0]} were run with other traffic settings ({differ}): "
                "their episodes are not paired (--pool pools runs of several traffics)"
            )
        if name in runs:
            name = f"{name}:{path.name}"
        runs[name] = load_episodes(path)
    return runs


def _pooled_runs(folders: list[str]) -> dict[str, list[dict[str, Any]]]:
    """Predictor -> its episodes over several traffics (networks), each paired within its own.

    The folders fall into traffics by their settings; each traffic needs one run of every
    predictor, the same predictors in all, and no episode id may occur in two traffics.
    """
    from lonplan.errors import ConfigError
    from lonplan.sim.runner import load_episodes

    traffics: list[tuple[dict[str, Any], dict[str, Path]]] = []
    for folder in folders:
        path, name, traffic = _read_run(folder)
        group = next((g for t, g in traffics if t == traffic), None)
        if group is None:
            group = {}
            traffics.append((traffic, group))
        if name in group:
            raise ConfigError(f"--pool: {path} and {group[name]} are both {name}'s, of one traffic")
        group[name] = path
    names = list(traffics[0][1])
    for traffic, group in traffics:
        if set(group) != set(names):
            where = ", ".join(f"{k}={traffic[k]}" for k in ("network", "seed"))
            raise ConfigError(
                f"--pool: the runs of traffic {where} are of {sorted(group)}, not {sorted(names)}"
            )
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    seen: set[str] = set()
    for _, group in traffics:
        ids: set[str] = set()
        for name in names:
            episodes = load_episodes(group[name])
            runs[name].extend(episodes)
            ids |= {e["episode_id"] for e in episodes}
        if ids & seen:
            raise ConfigError(f"--pool: episodes {sorted(ids & seen)[:3]} occur in two traffics")
        seen |= ids
    return runs


def _aggregate_table(predictor: str, agg: dict[str, Any]) -> str:
    keys = (
        "episodes",
        "distance_km",
        "at_fault_collisions",
        "at_fault_collisions_per_km",
        "near_misses_per_km",
        "min_ttc_s_median",
        "near_misses_lanes_per_km",
        "near_misses_both_per_km",
        "progress_m_mean",
        "comfort_step_share",
        "drivable_violation_step_share",
        "red_lights",
        "fallback_rate",
        "trajectory_share",
        "solve_time_s_p50",
        "solve_time_s_p99",
        "solve_cpu_s_p50",
        "solve_cpu_s_p99",
        "cycle_time_s_p50",
        "episode_wall_s_mean",
        "episode_cpu_s_mean",
    )
    width = max(len(k) for k in keys)
    lines = [f"predictor: {predictor}"]
    lines += [f"  {k:<{width}}  {agg.get(k)}" for k in keys]
    return "\n".join(lines)


def register(sub: Any) -> None:
    """Add the ``simulate`` subcommand to the main parser's subparsers."""
    from lonplan.datagen.networks import NETWORK_CHOICES

    sim = sub.add_parser(
        "simulate",
        help="closed loop in SUMO: the SDV driven by the planner (resumable, sharded)",
        description="Run closed-loop episodes (the SDV driven by lonplan's planner fed by a "
        "predictor, everyone else by SUMO's assertive drivers) into OUT/episodes/ and "
        "OUT/metrics.json; or compare run folders with --compare.",
    )
    sim.add_argument("--network", choices=list(NETWORK_CHOICES), default="spider")
    sim.add_argument("--episodes", type=int, default=None, help="episodes 0..N-1 of the run")
    sim.add_argument(
        "--predictor",
        choices=["lon", "mtp", "ukf", "cv", "oracle", "sumo"],
        default="lon",
        help="predictor feeding the planner; sumo: SUMO drives the SDV (reference)",
    )
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--out", default=None, help="run folder (one per predictor)")
    sim.add_argument("--shard", default="0/1", help="I/N: episodes I, I+N, ... (0-based)")
    sim.add_argument("--workers", type=int, default=1, help="episodes in parallel (processes)")
    sim.add_argument("--duration-s", type=float, default=20.0, help="driven seconds")
    sim.add_argument("--warmup-s", type=float, default=120.0, help="SUMO-only seconds first")
    sim.add_argument(
        "--traffic-factor", type=float, default=1.0, help="x the data's insertion density"
    )
    sim.add_argument(
        "--unregulated-junctions",
        action="store_true",
        help="keep the junctions netgenerate leaves unregulated (a spider's centre) so, "
        "as the training data and the runs up to sim75 have them",
    )
    sim.add_argument("--drivers", choices=["assertive", "datagen"], default="assertive")
    sim.add_argument("--plan-preset", default="default", help="planner preset")
    sim.add_argument(
        "--reach-levels",
        default="0.5,0.8,0.2",
        metavar="NOMINAL,LATE,EARLY",
        help="levels at which LON's most likely paths' reaches are read",
    )
    sim.add_argument("--no-strip", action="store_true", help="skip the image strip")
    sim.add_argument(
        "--inputs-cache",
        default=None,
        metavar="DIR",
        help="folder shared by the runs of a comparison: networks and routes built once",
    )
    sim.add_argument("--compare", nargs="+", default=None, metavar="DIR", help="runs to compare")
    sim.add_argument("--baseline", default=None, help="--compare: difference baseline")
    sim.add_argument("--bootstrap", type=int, default=2000, help="--compare: resamples")
    sim.add_argument(
        "--pool",
        action="store_true",
        help="--compare: pool each predictor's runs of several traffics (networks)",
    )
    sim.add_argument(
        "--diff",
        nargs=2,
        default=None,
        metavar=("OLD", "NEW"),
        help="the episodes whose outcome differs between two runs of the same traffic",
    )
    sim.add_argument("--json", action="store_true", help="print JSON instead of tables")
    sim.add_argument(
        "--markdown",
        action="store_true",
        help="--compare: print a markdown table, with event counts and QP time percentiles",
    )
    sim.add_argument(
        "--figure", default=None, metavar="PNG", help="--compare: also draw the comparison"
    )
    sim.set_defaults(func=_cmd_simulate)
