"""The LON model report: loss against the base rate, reliability, Brier score and ECE.

``lonplan model report --model M --train-data D --data NAME=DIR ... --out OUT`` fits the base
rate on ``D``'s training split, runs the model over every labelled cell of each ``DIR``
(samples built from held-out scenes, or from real data), and writes ``OUT/report.json``,
``OUT/reliability.png`` and a text table. This is what the model card quotes.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from lonplan.errors import ConfigError
from lonplan.evaluation.cells import BaseRate, CellPredictions, predict_cells
from lonplan.evaluation.metrics import Calibration, calibration
from lonplan.io.atomic import write_png_atomic, write_text_atomic
from lonplan.models.inference import LoadedModel
from lonplan.training.samples import shard_paths


def _calibration_json(cal: Calibration) -> dict[str, Any]:
    return {
        "brier": cal.brier,
        "ece": cal.ece,
        "brier_p_ge_min": cal.brier_above,
        "ece_p_ge_min": cal.ece_above,
        "min_p": cal.min_p,
        "cells_p_ge_min": cal.count_above,
        "curve": {
            "mean_predicted": cal.mean_predicted.tolist(),
            "observed_frequency": cal.observed_frequency.tolist(),
            "count": cal.count.tolist(),
        },
    }


def evaluate_set(cells: CellPredictions) -> dict[str, Any]:
    """Loss table and calibration (per horizon) of one evaluation set."""
    out: dict[str, Any] = {"loss": cells.loss_table(), "calibration": {}}
    for r, h in enumerate(cells.horizons_s):
        sel = cells.horizon == r
        out["calibration"][f"{h:g}"] = _calibration_json(
            calibration(cells.p_model[sel], cells.label[sel])
        )
    return out


def model_report(
    model: LoadedModel,
    train_data: str | os.PathLike[str],
    eval_sets: dict[str, tuple[Path, str | None]],
    out_dir: str | os.PathLike[str],
    max_samples: int | None = 20_000,
) -> dict[str, Any]:
    """Evaluate ``model`` on each ``name -> (samples dir, split or None)``; write the report."""
    base = BaseRate.fit(list(shard_paths(train_data, "train")))
    report: dict[str, Any] = {"model": model.source, "card": model.card, "sets": {}}
    curves: dict[str, CellPredictions] = {}
    for name, (data_dir, split) in eval_sets.items():
        cells = predict_cells(model, data_dir, base, split=split, max_samples=max_samples)
        report["sets"][name] = {
            "data": str(data_dir),
            "split": split or "all",
            **evaluate_set(cells),
        }
        curves[name] = cells
    out = Path(out_dir)
    write_text_atomic(out / "report.json", json.dumps(report, indent=1))
    _plot_reliability(curves, out / "reliability.png")
    write_text_atomic(out / "report.txt", report_table(report) + "\n")
    return report


def report_table(report: dict[str, Any]) -> str:
    """A text table of the loss and calibration per set and horizon."""
    head = (
        f"{'set':<22}{'H (s)':>6}{'cells':>9}{'pos':>7}{'BCE LON':>9}{'BCE base':>9}"
        f"{'reduct.':>8}{'Brier':>8}{'ECE':>8}{'ECE p>=.05':>11}"
    )
    lines = [head, "-" * len(head)]
    for name, entry in report["sets"].items():
        for row in entry["loss"]:
            cal = entry["calibration"][f"{row['horizon_s']:g}"]
            lines.append(
                f"{name:<22}{row['horizon_s']:>6g}{row['cells']:>9}{row['positive_share']:>7.3f}"
                f"{row['bce_lon']:>9.4f}{row['bce_base_rate']:>9.4f}{row['reduction']:>8.1%}"
                f"{cal['brier']:>8.4f}{cal['ece']:>8.4f}{cal['ece_p_ge_min']:>11.4f}"
            )
    return "\n".join(lines)


def _plot_reliability(curves: dict[str, CellPredictions], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    horizons = next(iter(curves.values())).horizons_s if curves else ()
    fig = Figure(figsize=(4.2 * max(len(horizons), 1), 4.2))
    FigureCanvasAgg(fig)
    for r, h in enumerate(horizons):
        ax = fig.add_subplot(1, len(horizons), r + 1)
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfect")
        for name, cells in curves.items():
            sel = cells.horizon == r
            cal = calibration(cells.p_model[sel], cells.label[sel])
            ok = cal.count > 0
            ax.plot(cal.mean_predicted[ok], cal.observed_frequency[ok], "o-", ms=3, label=name)
        ax.set_title(f"reliability, {h:g} s horizon")
        ax.set_xlabel("predicted p")
        ax.set_ylabel("observed frequency")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    write_png_atomic(fig, path, dpi=110)


def parse_eval_sets(values: list[str]) -> dict[str, tuple[Path, str | None]]:
    """``NAME=DIR`` or ``NAME=DIR:SPLIT`` command-line values -> the eval-set mapping."""
    sets: dict[str, tuple[Path, str | None]] = {}
    for value in values:
        name, _, rest = value.partition("=")
        if not name or not rest:
            raise ConfigError(f"expected NAME=DIR[:SPLIT], got {value!r}")
        folder, _, split = rest.partition(":")
        sets[name] = (Path(folder), split or None)
    return sets
