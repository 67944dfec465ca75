"""The ``lonplan`` command line (also ``python -m lonplan``).

Subcommands: ``demo``, ``data generate``, ``data info``, ``data coverage``, ``plot scene``.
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

    plot = sub.add_parser("plot", help="figures").add_subparsers(dest="plot_command", required=True)
    scene = plot.add_parser("scene", help="map, actors, candidate paths and labelled cells")
    scene.add_argument("source")
    scene.add_argument("--actor", default=None, help="track id (default: a moving vehicle)")
    scene.add_argument("--t", type=float, default=0.0, help="time in seconds from the scene start")
    scene.add_argument("--horizon-s", type=float, default=6.0)
    scene.add_argument("--out", required=True)
    scene.set_defaults(func=_cmd_plot_scene)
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
