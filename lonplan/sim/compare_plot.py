"""The figure of a closed-loop comparison (:func:`lonplan.sim.metrics.compare`'s result).

Top row, the trade-off the planner's goals are about: each predictor's mean progress
against its near misses per km, by the constant-velocity count (left), with the actors
along their lanes (middle) and the events both models see (right), with 95 % bootstrap
intervals as error bars. Bottom row, the paired differences to the baseline predictor, one
panel per metric, each with its interval and zero marked: an interval clear of zero is a
difference the episodes resolve.

Drawn on matplotlib's Agg canvas (no pyplot state) and written atomically.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lonplan.errors import DataFormatError
from lonplan.io.atomic import write_png_atomic
from lonplan.sim.metrics import predictor_label

PROGRESS = "progress (m)"
NEAR_MISSES = {
    "near misses/km": "constant-velocity TTC",
    "near misses/km, lanes": "TTC along lanes",
    "near misses/km, both models": "seen by both TTC models",
}
"""Metrics of the top row, with their panel titles."""
DIFFERENCES = (
    "at-fault coll./ep",
    "near misses/km",
    "near misses/km, lanes",
    "progress (m)",
    "comfort steps",
    "fallback rate",
)
"""Metrics of the bottom row (names of :data:`lonplan.sim.metrics.COMPARE_METRICS`)."""
COLORS = {
    "lon": "tab:blue",
    "mtp": "tab:green",
    "ukf": "tab:orange",
    "cv": "tab:purple",
    "oracle": "tab:red",
    "sumo": "tab:brown",
}


def _kind(name: str) -> str:
    """The predictor of a compared run's name (``lon`` or ``lon:<folder>``)."""
    return name.split(":", 1)[0]


def _half_widths(interval: Mapping[str, float]) -> tuple[float, float]:
    """(below, above) of an interval around its value; 0 where a bound is undefined."""
    value, low, high = interval["value"], interval["low"], interval["high"]
    below = value - low if math.isfinite(low) else 0.0
    above = high - value if math.isfinite(high) else 0.0
    return max(below, 0.0), max(above, 0.0)


def plot_comparison(result: Mapping[str, Any]) -> Figure:
    """The comparison figure (see the module docstring) of ``compare``'s ``result``.

    Raises:
        DataFormatError: no paired episode, or a metric the figure draws is missing.
    """
    metrics = result.get("metrics", {})
    needed = {PROGRESS, *NEAR_MISSES, *DIFFERENCES}
    missing = sorted(needed - set(metrics))
    if not result.get("episodes") or missing:
        raise DataFormatError(
            "nothing to draw: "
            + (f"the comparison lacks {missing}" if missing else "no paired episode")
        )
    base = str(result["baseline"])
    names = list(metrics[PROGRESS]["values"])
    others = [n for n in names if n != base]
    fig = Figure(figsize=(2.4 * len(DIFFERENCES), 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    top, bottom = np.asarray(fig.subfigures(2, 1, height_ratios=(1.15, 1.0))).ravel()
    for ax, column in zip(top.subplots(1, len(NEAR_MISSES)), NEAR_MISSES, strict=True):
        _trade_off(ax, metrics, names, base, column)
    axes = bottom.subplots(1, len(DIFFERENCES), sharey=True)
    for ax, column in zip(axes, DIFFERENCES, strict=True):
        _differences(ax, metrics[column], others, column)
    # The y axis is shared: its ticks are set once, labelled on the first panel.
    axes[0].set_yticks(range(len(others)), [predictor_label(n) for n in others])
    axes[0].set_ylim(max(len(others), 1) - 0.5, -0.5)  # a lone baseline: an empty row
    fig.suptitle(
        f"closed loop: {len(result['episodes'])} paired episodes, 95 % bootstrap intervals; "
        f"bottom: difference to {predictor_label(base)}"
    )
    return fig


def _trade_off(
    ax: Axes, metrics: Mapping[str, Any], names: list[str], base: str, column: str
) -> None:
    for name in names:
        x, y = metrics[PROGRESS]["values"][name], metrics[column]["values"][name]
        if not (math.isfinite(x["value"]) and math.isfinite(y["value"])):
            continue
        xerr, yerr = _half_widths(x), _half_widths(y)
        ax.errorbar(
            x["value"],
            y["value"],
            xerr=[[xerr[0]], [xerr[1]]],
            yerr=[[yerr[0]], [yerr[1]]],
            fmt="s" if name == base else "o",
            markersize=8 if name == base else 6,
            capsize=3,
            color=COLORS.get(_kind(name), "black"),
            label=predictor_label(name) + (" (baseline)" if name == base else ""),
        )
    ax.set_xlabel("mean progress per episode (m), higher is better")
    ax.set_ylabel(f"{column}, lower is better")
    ax.set_title(NEAR_MISSES[column])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def _differences(ax: Axes, metric: Mapping[str, Any], others: list[str], column: str) -> None:
    for row, name in enumerate(others):
        d = metric["differences"][name]
        if not math.isfinite(d["value"]):
            continue
        below, above = _half_widths(d)
        ax.errorbar(
            d["value"],
            row,
            xerr=[[below], [above]],
            fmt="o",
            capsize=3,
            color=COLORS.get(_kind(name), "black"),
        )
    ax.axvline(0.0, color="black", linewidth=0.8)
    ax.tick_params(labelsize=8)
    ax.set_title(f"{column}\n({metric['better']} is better)", fontsize=9)
    ax.grid(axis="x", alpha=0.3)


def save_comparison_figure(result: Mapping[str, Any], path: str | os.PathLike[str]) -> Path:
    """Write :func:`plot_comparison` of ``result`` as a PNG at ``path`` (atomically)."""
    return write_png_atomic(plot_comparison(result), path, dpi=110, facecolor="white")
