"""``lonplan plan``: open-loop planning on recorded logs, checked against their futures.

``lonplan plan SOURCE --out DIR --predictor lon cv --stride-s 1.0`` plans every
``stride_s`` on each scene of SOURCE that has an SDV (:func:`lonplan.sim.open_loop.open_loop`),
writes ``DIR/open_loop.json`` (summary and steps per scene and predictor) and prints a table.
Registered into the main parser by :func:`register` (heavy imports happen when it runs).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

OUT_FILE = "open_loop.json"

COLUMNS: tuple[tuple[str, str], ...] = (
    ("steps", "steps"),
    ("ok_share", "ok"),
    ("overlap_events", "overlaps"),
    ("overlap_events_ahead", "ahead"),
    ("first_overlap_s_min", "first_s"),
    ("min_clearance_m", "clear_m"),
    ("min_ttc_s", "ttc_s"),
    ("near_miss_steps", "near_miss"),
    ("plan_progress_m", "plan_m"),
    ("log_progress_m", "log_m"),
    ("progress_ratio", "ratio"),
    ("comfort_step_share", "comfort"),
    ("solve_time_s_p50", "solve_p50_s"),
    ("solve_time_s_p99", "solve_p99_s"),
    ("cycle_time_s_p50", "cycle_s"),
)


def table(rows: list[dict[str, Any]]) -> str:
    """One line per scene and predictor: the summary columns and the status counts."""
    head = ["scene", "predictor", *(c for _, c in COLUMNS), "statuses"]
    body = [
        [
            str(r["scene_id"])[:12],
            r["predictor"],
            *("-" if r["summary"][k] is None else str(r["summary"][k]) for k, _ in COLUMNS),
            ",".join(f"{k}:{v}" for k, v in sorted(r["summary"]["status_counts"].items())),
        ]
        for r in rows
    ]
    widths = [max(len(x) for x in col) for col in zip(head, *body, strict=True)]
    return "\n".join(
        "  ".join(x.ljust(w) for x, w in zip(line, widths, strict=True)) for line in [head, *body]
    )


def _cmd_plan(args: argparse.Namespace) -> int:
    import warnings

    from tqdm import tqdm

    from lonplan.errors import ConfigError
    from lonplan.io import iter_scenes
    from lonplan.planning import PLAN_PRESETS
    from lonplan.predictors.registry import get_predictor
    from lonplan.sim.open_loop import default_steps, open_loop

    if args.plan_preset not in PLAN_PRESETS:
        raise ConfigError(
            f"unknown plan preset {args.plan_preset!r}; choose from {sorted(PLAN_PRESETS)}"
        )
    config = PLAN_PRESETS[args.plan_preset]
    predictors = {name: get_predictor(name) for name in args.predictor}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        scenes = [s for s in iter_scenes(args.source) if s.sdv_id is not None]
    if not scenes:
        raise ConfigError(f"{args.source}: no scene with an SDV")
    jobs = [(sc, name) for sc in scenes for name in predictors]
    for sc, name in tqdm(jobs, desc="plan", disable=args.json):
        steps = default_steps(sc, stride_s=args.stride_s)
        rows.append(open_loop(sc, steps, predictor=predictors[name], config=config).to_json())
    (out / OUT_FILE).write_text(json.dumps({"settings": vars_json(args), "runs": rows}, indent=1))
    if args.json:
        print(
            json.dumps(
                [{k: r[k] for k in ("scene_id", "predictor", "summary")} for r in rows], indent=1
            )
        )
    else:
        print(table(rows))
        print(f"results: {out / OUT_FILE}")
    return 0


def vars_json(args: argparse.Namespace) -> dict[str, Any]:
    """The command's settings, JSON-ready."""
    return {
        k: v
        for k, v in vars(args).items()
        if k != "func" and isinstance(v, (str, int, float, list, type(None)))
    }


def register(sub: Any) -> None:
    """Add the ``plan`` subcommand to the main parser's subparsers."""
    p = sub.add_parser(
        "plan",
        help="open-loop planning on logs, checked against the recorded futures",
        description="Plan from the SDV's recorded state every --stride-s on each scene of "
        "SOURCE (route from its recorded future), check each plan against the other actors' "
        "recorded boxes; write OUT/open_loop.json and print a table.",
    )
    p.add_argument("source", help="scenes (AV2 logs or scenarios, lonplan data)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--predictor",
        nargs="+",
        choices=["lon", "mtp", "ukf", "cv"],
        default=["lon"],
        help="cost-map predictor(s), one run each",
    )
    p.add_argument("--stride-s", type=float, default=1.0, help="seconds between planning steps")
    p.add_argument("--plan-preset", default="default", help="planner preset")
    p.add_argument("--json", action="store_true", help="print JSON instead of the table")
    p.set_defaults(func=_cmd_plan)
