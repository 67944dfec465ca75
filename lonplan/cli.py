"""The ``lonplan`` command line (also ``python -m lonplan``).

Subcommands: ``demo``, ``data generate|info|coverage|samples``, ``train``, ``evaluate``,
``evaluate-trajectories``, ``plot scene|raster``.
Each long command shows a progress bar and ends with a summary table; ``--json`` prints
machine-readable results instead where offered.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

from lonplan.errors import LonplanError


def _cmd_demo(args: argparse.Namespace) -> int:
    from lonplan.pipeline import run_demo

    run_demo(Path(args.out), simulate=not args.no_sim, horizon_s=args.horizon_s)
    return 0


def _cmd_data_generate(args: argparse.Namespace) -> int:
    from lonplan.datagen.generate import generate_dataset

    out = generate_dataset(
        Path(args.out),
        args.scenes,
        duration_s=args.duration_s,
        warmup_s=args.warmup_s,
        seed=args.seed,
        workers=args.workers,
        network=args.network,
    )
    from lonplan.datagen.info import dataset_summary

    print(dataset_summary(out).table())
    return 0


def _cmd_data_info(args: argparse.Namespace) -> int:
    from lonplan.datagen.info import dataset_summary

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        summary = dataset_summary(Path(args.path))
    print(json.dumps(summary.to_json(), indent=2) if args.json else summary.table())
    return 0


def _cmd_data_coverage(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from lonplan.io import find_sources
    from lonplan.path_stats import path_coverage

    sources = find_sources(Path(args.path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        scenes = (s.read() for s in tqdm(sources, desc="scenes", unit="scene", disable=args.json))
        coverage = path_coverage(scenes, horizon_s=args.horizon_s)
    print(json.dumps(coverage.to_json(), indent=2) if args.json else coverage.table())
    return 0


def _cmd_plot_scene(args: argparse.Namespace) -> int:
    from lonplan.viz.scene_plot import plot_scene_to_file

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        plot_scene_to_file(
            Path(args.source), args.actor, args.t, Path(args.out), horizon_s=args.horizon_s
        )
    print(args.out)
    return 0


def _cmd_data_samples(args: argparse.Namespace) -> int:
    from lonplan.training.samples import SampleConfig, build_samples, load_manifest

    config = SampleConfig(raster=args.preset, max_frames_per_step=args.max_frames_per_step)
    out = build_samples(Path(args.source), Path(args.out), config, workers=args.workers)
    shards = load_manifest(out)["shards"]
    for split in ("train", "val"):
        rows = [s for s in shards if s["split"] == split]
        print(
            f"{split:>5}: {len(rows)} scenes, {sum(s['frames'] for s in rows)} actor-frames, "
            f"{sum(s['samples'] for s in rows)} samples"
        )
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from lonplan.training.trainer import train

    result = train(
        Path(args.data),
        Path(args.out),
        preset=args.preset,
        steps=args.steps,
        resume=args.resume,
        workers=args.workers,
        seed=args.seed,
        model=args.model,
    )
    print(
        f"trained {result.steps} steps in {result.elapsed_s:.0f} s "
        f"({result.samples_per_s:.0f} samples/s); validation loss {result.final_val_loss:.4f}; "
        f"model: {result.run_dir / 'model.pt'}"
    )
    return 0


def _cmd_plot_raster(args: argparse.Namespace) -> int:
    from lonplan.raster import plot_raster_to_file

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        plot_raster_to_file(
            Path(args.source), args.actor, args.t, Path(args.out), preset=args.preset
        )
    print(args.out)
    return 0


def _cmd_model_report(args: argparse.Namespace) -> int:
    from lonplan.evaluation.model_report import model_report, parse_eval_sets, report_table
    from lonplan.models.inference import load_model

    model = load_model(args.model)
    report = model_report(
        model, Path(args.train_data), parse_eval_sets(args.data), Path(args.out), args.max_samples
    )
    print(report_table(report))
    print(f"report: {Path(args.out) / 'report.json'}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from lonplan.errors import ConfigError
    from lonplan.evaluation.runner import (
        METRICS,
        EvaluationConfig,
        aggregate,
        evaluate,
        parse_shard,
    )
    from lonplan.evaluation.summary import summary_table
    from lonplan.viz.evaluation_plot import save_evaluation_figures

    if args.aggregate is not None:
        out = Path(args.aggregate)
        metrics = aggregate(out, num_resamples=args.bootstrap)
    else:
        if args.source is None or args.out is None:
            raise ConfigError("evaluate needs SOURCE and --out DIR (or --aggregate DIR)")
        out = Path(args.out)
        config = EvaluationConfig(
            horizon_s=args.horizon_s,
            methods=tuple(m.strip() for m in args.methods.split(",") if m.strip()),
            mc_samples=args.mc_samples,
            frame_stride_s=args.frame_stride_s,
            max_frames_per_scene=args.max_frames,
            model_path=args.model,
            mtp_model_path=args.mtp_model,
        )
        run = evaluate(
            args.source,
            out,
            config,
            workers=args.workers,
            shard=parse_shard(args.shard),
            num_resamples=args.bootstrap,
        )
        print(f"scenes: {len(run.computed)} evaluated, {len(run.existing)} already done")
        if run.metrics is None:
            print(
                f"{len(run.missing)} scenes of other shards are still missing; once their "
                f"parts are in {out / 'parts'}: lonplan evaluate --aggregate {out}"
            )
            return 0
        metrics = run.metrics
    figures = save_evaluation_figures(out, metrics)
    print(summary_table(metrics, metrics.get("horizon_s")))
    print(f"metrics: {out / METRICS}")
    for path in figures:
        print(f"figure: {path}")
    return 0


def _cmd_evaluate_trajectories(args: argparse.Namespace) -> int:
    from lonplan.config import ReachLevels
    from lonplan.errors import ConfigError
    from lonplan.evaluation.runner import parse_shard
    from lonplan.evaluation.trajectories import (
        RESULTS,
        TrajectoryEvalConfig,
        aggregate,
        evaluate_trajectories,
        trajectory_table,
    )
    from lonplan.viz.trajectory_plot import save_trajectory_figures

    if args.aggregate is not None:
        out = Path(args.aggregate)
        results = aggregate(out, num_resamples=args.bootstrap)
    else:
        if args.source is None or args.out is None:
            raise ConfigError(
                "evaluate-trajectories needs SOURCE and --out DIR (or --aggregate DIR)"
            )
        out = Path(args.out)
        config = TrajectoryEvalConfig(
            horizon_s=args.horizon_s,
            methods=tuple(m.strip() for m in args.methods.split(",") if m.strip()),
            max_modes=args.k,
            frame_stride_s=args.frame_stride_s,
            max_frames_per_scene=args.max_frames,
            model_path=args.model,
            mtp_model_path=args.mtp_model,
            reach_levels=ReachLevels.parse(args.reach_levels),
        )
        run = evaluate_trajectories(
            args.source,
            out,
            config,
            workers=args.workers,
            shard=parse_shard(args.shard),
            num_resamples=args.bootstrap,
        )
        print(f"scenes: {len(run.computed)} evaluated, {len(run.existing)} already done")
        if run.results is None:
            print(
                f"{len(run.missing)} scenes of other shards are still missing; once their "
                f"parts are in {out}: lonplan evaluate-trajectories --aggregate {out}"
            )
            return 0
        results = run.results
    figures = save_trajectory_figures(out, results)
    print(trajectory_table(results))
    print(f"results: {out / RESULTS}")
    for path in figures:
        print(f"figure: {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="lonplan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser(
        "demo", help="run the main pipeline on a bundled real and a simulated scene"
    )
    demo.add_argument("--out", default="lonplan_demo", help="output folder (default: lonplan_demo)")
    demo.add_argument("--horizon-s", type=float, default=6.0)
    demo.add_argument("--no-sim", action="store_true", help="skip the simulated scene")
    demo.set_defaults(func=_cmd_demo)

    data = sub.add_parser("data", help="generate and inspect scene data").add_subparsers(
        dest="data_command", required=True
    )
    gen = data.add_parser("generate", help="simulate scenes with SUMO (resumable)")
    gen.add_argument("--out", required=True)
    gen.add_argument("--scenes", type=int, required=True)
    gen.add_argument("--duration-s", type=float, default=30.0)
    gen.add_argument("--warmup-s", type=float, default=120.0)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--workers", type=int, default=1)
    gen.add_argument("--network", choices=["random", "spider", "grid", "mixed"], default="mixed")
    gen.set_defaults(func=_cmd_data_generate)

    info = data.add_parser("info", help="summary table of any source")
    info.add_argument("path")
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=_cmd_data_info)

    cov = data.add_parser("coverage", help="candidate-path coverage and label statistics")
    cov.add_argument("path")
    cov.add_argument("--horizon-s", type=float, default=6.0)
    cov.add_argument("--json", action="store_true")
    cov.set_defaults(func=_cmd_data_coverage)

    samples = data.add_parser(
        "samples", help="training samples (rasters, features, labels) in shards"
    )
    samples.add_argument("source")
    samples.add_argument("--out", required=True)
    samples.add_argument("--preset", choices=["lite", "paper"], default="lite")
    samples.add_argument("--max-frames-per-step", type=int, default=16)
    samples.add_argument("--workers", type=int, default=1)
    samples.set_defaults(func=_cmd_data_samples)

    tr = sub.add_parser("train", help="train LaneOccupancyNet or MTP (resumable; torchrun for DDP)")
    tr.add_argument("--data", required=True, help="folder made by `lonplan data samples`")
    tr.add_argument("--model", choices=["lon", "mtp"], default="lon")
    tr.add_argument("--out", required=True, help="run folder")
    tr.add_argument("--preset", choices=["lite", "paper"], default="lite")
    tr.add_argument("--steps", type=int, default=None)
    tr.add_argument("--resume", action="store_true")
    tr.add_argument("--workers", type=int, default=0, help="DataLoader workers")
    tr.add_argument("--seed", type=int, default=0)
    tr.set_defaults(func=_cmd_train)

    model = sub.add_parser("model", help="model reports").add_subparsers(
        dest="model_command", required=True
    )
    rep = model.add_parser("report", help="loss vs base rate, reliability, Brier, ECE")
    rep.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    rep.add_argument(
        "--train-data", required=True, help="samples whose train split fits the base rate"
    )
    rep.add_argument("--data", action="append", required=True, help="NAME=SAMPLES_DIR[:SPLIT]")
    rep.add_argument("--max-samples", type=int, default=20000)
    rep.add_argument("--out", required=True)
    rep.set_defaults(func=_cmd_model_report)

    ev = sub.add_parser(
        "evaluate",
        help="the paper's evaluation (Table I, Figures 5-6): resumable, sharded",
        description="Score predictors on 2D occupancy grids of moving vehicles near the SDV; "
        "writes OUT/metrics.json, per-scene parts (a killed run resumes) and figures.",
    )
    ev.add_argument("source", nargs="?", help="scenes (any source lonplan reads)")
    ev.add_argument("--out", default=None, help="output folder")
    ev.add_argument("--horizon-s", type=float, default=9.0)
    ev.add_argument("--methods", default="lon,mtp,ukf", help="comma list of lon,mtp,ukf,cv,truth")
    ev.add_argument(
        "--max-frames", type=int, default=None, help="actor-frames per scene (default: all at 1 Hz)"
    )
    ev.add_argument("--frame-stride-s", type=float, default=1.0, help="step between frames")
    ev.add_argument("--mc-samples", type=int, default=1000, help="Monte Carlo samples N")
    ev.add_argument("--workers", type=int, default=1, help="processes")
    ev.add_argument(
        "--shard", default="0/1", help="I/N: this run takes scenes I, I+N, ... (0-based)"
    )
    ev.add_argument("--model", default=None, help="LON checkpoint (default: shipped)")
    ev.add_argument("--mtp-model", default=None, help="MTP checkpoint (default: shipped)")
    ev.add_argument("--bootstrap", type=int, default=1000, help="scene-bootstrap resamples")
    ev.add_argument(
        "--aggregate", default=None, metavar="DIR", help="only merge the parts in DIR (shards)"
    )
    ev.set_defaults(func=_cmd_evaluate)

    evt = sub.add_parser(
        "evaluate-trajectories",
        help="LON's timed most likely paths vs MTP's modes: minADE/minFDE, miss, calibration",
        description="Score timed most likely paths (LON), modes (MTP) and one-mode baselines "
        "against recorded futures on the evaluation's actor-frames; writes "
        "OUT/trajectories.json, per-scene parts (a killed run resumes) and figures.",
    )
    evt.add_argument("source", nargs="?", help="scenes (any source lonplan reads)")
    evt.add_argument("--out", default=None, help="output folder (may be an evaluate folder)")
    evt.add_argument("--horizon-s", type=float, default=9.0)
    evt.add_argument(
        "--methods", default="lon,mtp,ukf,cv", help="comma list of lon,mtp,ukf,cv,truth"
    )
    evt.add_argument("--k", type=int, default=3, help="forecasts scored per method (k = 1..K)")
    evt.add_argument(
        "--max-frames", type=int, default=None, help="actor-frames per scene (default: all at 1 Hz)"
    )
    evt.add_argument("--frame-stride-s", type=float, default=1.0, help="step between frames")
    evt.add_argument("--workers", type=int, default=1, help="processes")
    evt.add_argument("--shard", default="0/1", help="I/N: this run takes scenes I, I+N, ...")
    evt.add_argument("--model", default=None, help="LON checkpoint (default: shipped)")
    evt.add_argument("--mtp-model", default=None, help="MTP checkpoint (default: shipped)")
    evt.add_argument("--bootstrap", type=int, default=1000, help="scene-bootstrap resamples")
    evt.add_argument(
        "--reach-levels",
        default="0.5,0.8,0.2",
        metavar="NOMINAL,LATE,EARLY",
        help="levels of p given the path at which LON's reaches are read",
    )
    evt.add_argument(
        "--aggregate", default=None, metavar="DIR", help="only merge the parts in DIR (shards)"
    )
    evt.set_defaults(func=_cmd_evaluate_trajectories)

    from lonplan.sim.cli import register as register_simulate  # lonplan simulate

    register_simulate(sub)
    from lonplan.sim.open_loop_cli import register as register_plan  # lonplan plan

    register_plan(sub)

    plot = sub.add_parser("plot", help="figures").add_subparsers(dest="plot_command", required=True)
    scene = plot.add_parser("scene", help="map, actors, candidate paths and labelled cells")
    scene.add_argument("source")
    scene.add_argument("--actor", default=None, help="track id (default: a moving vehicle)")
    scene.add_argument("--t", type=float, default=0.0, help="time in seconds from the scene start")
    scene.add_argument("--horizon-s", type=float, default=6.0)
    scene.add_argument("--out", required=True)
    scene.set_defaults(func=_cmd_plot_scene)
    raster = plot.add_parser("raster", help="the model's BEV raster of an actor and its paths")
    raster.add_argument("source")
    raster.add_argument("--actor", default=None)
    raster.add_argument("--t", type=float, default=0.0)
    raster.add_argument("--preset", choices=["lite", "paper"], default="lite")
    raster.add_argument("--out", required=True)
    raster.set_defaults(func=_cmd_plot_raster)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: run a subcommand; user errors print one line and exit with status 2."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except LonplanError as exc:
        print(f"lonplan: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
