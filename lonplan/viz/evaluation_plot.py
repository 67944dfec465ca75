"""Figures of an evaluation run (paper Figures 5 and 6) and a reliability diagram.

From the files of :func:`lonplan.evaluation.runner.evaluate` (``DIR/metrics.json`` and the
grids kept in ``DIR/parts``), :func:`save_evaluation_figures` writes:

- ``figure5_heatmaps.png``: ground truth and each method's occupancy grid (columns truth,
  UKF, MTP, LON, then any other method) for a few actor-frames (rows; in-intersection frames
  of different scenes first). Grids are in the actor's frame with the actor at the origin
  facing +x, cropped to x in [-15, 75] m and y in [-45, 45] m, so the actor starts on the
  left and moves to the right, as in the paper.
- ``figure6_likelihood_and_modes.png``: (a) positive likelihood against the horizon second,
  median with the 25th-75th percentile band per method; (b) mean number of modes against
  the arc range with its 95 % scene-bootstrap interval.
- ``reliability.png``: observed frequency against mean predicted probability of the pooled
  cells, per method, with the ECE in the legend.

Figures use :class:`matplotlib.figure.Figure` on the Agg canvas (no pyplot state) and are
saved atomically.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lonplan.errors import DataFormatError
from lonplan.evaluation.runner import METRICS, ScenePart, load_parts
from lonplan.viz.scene_plot import save_figure

METHOD_ORDER = ("ukf", "mtp", "lon", "cv", "truth")
"""Column and legend order (the paper's: UKF, MTP, LON)."""
METHOD_COLORS = {
    "ukf": "tab:orange",
    "mtp": "tab:green",
    "lon": "tab:blue",
    "cv": "tab:purple",
    "truth": "tab:gray",
}
SHORT_LABELS = {"ukf": "UKF", "mtp": "MTP", "lon": "LON", "cv": "CV", "truth": "truth"}
VIEW_M = (-15.0, 75.0, -45.0, 45.0)
"""Heatmap view in the actor frame: x_min, x_max, y_min, y_max."""
FIGURE5 = "figure5_heatmaps.png"
FIGURE6 = "figure6_likelihood_and_modes.png"
RELIABILITY = "reliability.png"


def _ordered(methods: Sequence[str]) -> list[str]:
    known = [m for m in METHOD_ORDER if m in methods]
    return known + [m for m in methods if m not in METHOD_ORDER]


def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _color(name: str) -> str:
    return METHOD_COLORS.get(name, "black")


def choose_heatmap_frames(parts: Sequence[ScenePart], rows: int = 3) -> list[tuple[int, int]]:
    """(part index, kept-grid index) of up to ``rows`` actor-frames for the heatmap figure.

    In-intersection frames first, then the others; within each group one frame per scene
    in turn (round robin over the scenes' order), so the rows show different scenes.
    """
    chosen: list[tuple[int, int]] = []
    for want_inside in (True, False):
        queues = []
        for pi, part in enumerate(parts):
            flags = part.scores.in_intersection[part.heat_index]
            queues.append([(pi, g) for g in range(len(part.heat_index)) if flags[g] == want_inside])
        while len(chosen) < rows and any(queues):
            for q in queues:
                if q and len(chosen) < rows:
                    chosen.append(q.pop(0))
    return chosen


def plot_heatmaps(parts: Sequence[ScenePart], rows: int = 3) -> Figure:
    """Ground truth and every method's grid for a few actor-frames (paper Figure 5)."""
    picks = choose_heatmap_frames(parts, rows)
    if not picks:
        raise DataFormatError("no stored grids to draw: the run kept no heatmap frames")
    methods = list(parts[0].scores.methods)
    columns = ["truth_grid", *_ordered(methods)]
    fig = _figure(2.6 * len(columns), 2.6 * len(picks) + 0.4)
    axes = fig.subplots(len(picks), len(columns), squeeze=False)
    image = None
    for r, (pi, g) in enumerate(picks):
        part = parts[pi]
        n = part.heat_truth.shape[-1]
        res = float(part.config.get("grid_resolution_m", 1.0))
        half = 0.5 * n * res
        extent = (-half, half, -half, half)
        frame = int(part.heat_index[g])
        for c, col in enumerate(columns):
            ax: Axes = axes[r, c]
            if col == "truth_grid":
                grid = part.heat_truth[g].astype(np.float64)
                label = "Ground truth"
            else:
                grid = part.heat_grids[methods.index(col), g].astype(np.float64)
                label = SHORT_LABELS.get(col, col)
            image = ax.imshow(
                grid,
                origin="lower",
                extent=extent,
                cmap="magma",
                vmin=0.0,
                vmax=1.0,
                interpolation="nearest",
            )
            ax.set_xlim(VIEW_M[0], VIEW_M[1])
            ax.set_ylim(VIEW_M[2], VIEW_M[3])
            ax.plot([0.0], [0.0], marker=">", color="cyan", markersize=5)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(label)
            if c == 0:
                actor = part.scores.actor_ids[frame]
                t = int(part.scores.t_index[frame])
                ax.set_ylabel(f"{part.scene_id}\nactor {actor} @ {t}", fontsize=7)
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.6, label="occupancy probability")
    return fig


def plot_likelihood_and_modes(metrics: dict[str, Any]) -> Figure:
    """(a) positive likelihood per horizon second, (b) modes per range (paper Figure 6)."""
    fig = _figure(11.0, 4.2)
    ax_a, ax_b = fig.subplots(1, 2)
    for name in _ordered(list(metrics["methods"])):
        entry = metrics["methods"][name]
        color, label = _color(name), SHORT_LABELS.get(name, name)
        pbt = entry["positive_by_time"]
        t = np.asarray(pbt["times_s"], dtype=float)
        med = np.asarray([np.nan if v is None else v for v in pbt["median"]], dtype=float)
        lo = np.asarray([np.nan if v is None else v for v in pbt["p25"]], dtype=float)
        hi = np.asarray([np.nan if v is None else v for v in pbt["p75"]], dtype=float)
        ax_a.plot(t, med, color=color, label=label, marker="o", markersize=3)
        ax_a.fill_between(t, lo, hi, color=color, alpha=0.18, linewidth=0)
        modes = entry["modes_by_range"]
        if modes.get("mean"):
            r = np.asarray(modes["ranges_m"], dtype=float)
            mean = np.asarray(modes["mean"], dtype=float)
            err = np.abs(
                np.stack([mean - np.asarray(modes["low"]), np.asarray(modes["high"]) - mean])
            )
            ax_b.errorbar(
                r, mean, yerr=err, color=color, label=label, marker="o", markersize=3, capsize=3
            )
    ax_a.set_xlabel("horizon (s)")
    ax_a.set_ylabel("positive likelihood (median, 25th-75th pct.)")
    ax_a.set_ylim(0.0, 1.02)
    ax_a.set_title("(a) positive likelihood against the footprint at t")
    ax_a.legend()
    ax_a.grid(alpha=0.3)
    ax_b.set_xlabel("arc range (m)")
    ax_b.set_ylabel("modes (mean, 95 % interval)")
    ax_b.set_title("(b) spatial modes on forward arcs")
    ax_b.legend()
    ax_b.grid(alpha=0.3)
    horizon = metrics.get("horizon_s")
    n = metrics.get("n_actor_frames")
    if horizon is not None:
        fig.suptitle(f"{horizon:g} s horizon, {n} actor-frames")
    return fig


def calibration_axes(ax: Axes, xlabel: str, ylabel: str) -> None:
    """The unit square of a reliability diagram: the diagonal, the labels, limits and grid."""
    ax.plot([0, 1], [0, 1], color="black", linewidth=0.8, linestyle="--", label="calibrated")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)


def plot_reliability(metrics: dict[str, Any]) -> Figure:
    """Reliability diagram of the pooled cells per method, ECE in the legend."""
    fig = _figure(5.5, 5.0)
    ax = fig.subplots()
    calibration_axes(ax, "mean predicted probability", "observed frequency")
    for name in _ordered(list(metrics["methods"])):
        entry = metrics["methods"][name]
        rel = entry["reliability"]
        count = np.asarray(rel["count"])
        keep = count > 0
        x = np.asarray(rel["mean_predicted"])[keep]
        y = np.asarray(rel["observed_frequency"])[keep]
        ece = (entry.get("ece") or {}).get("mean")
        label = SHORT_LABELS.get(name, name) + (f" (ECE {ece:.4f})" if ece is not None else "")
        ax.plot(x, y, color=_color(name), marker="o", markersize=3, label=label)
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    return fig


def save_evaluation_figures(
    out_dir: str | os.PathLike[str], metrics: dict[str, Any] | None = None, rows: int = 3
) -> list[Path]:
    """Write the run's figures into ``out_dir`` (see the module docstring); their paths.

    Args:
        out_dir: the evaluation's folder (with ``metrics.json`` and ``parts/``).
        metrics: the aggregated metrics (None: read ``metrics.json``).
        rows: actor-frames in the heatmap figure.
    """
    out = Path(out_dir)
    if metrics is None:
        try:
            metrics = dict(json.loads((out / METRICS).read_text()))
        except (OSError, ValueError) as exc:
            raise DataFormatError(f"{out / METRICS}: no readable metrics ({exc})") from exc
    written = [
        save_figure(plot_likelihood_and_modes(metrics), out / FIGURE6),
        save_figure(plot_reliability(metrics), out / RELIABILITY),
    ]
    parts = load_parts(out)
    if any(len(p.heat_index) for p in parts):
        written.insert(0, save_figure(plot_heatmaps(parts, rows), out / FIGURE5))
    return written


__all__ = [
    "FIGURE5",
    "FIGURE6",
    "RELIABILITY",
    "calibration_axes",
    "choose_heatmap_frames",
    "plot_heatmaps",
    "plot_likelihood_and_modes",
    "plot_reliability",
    "save_evaluation_figures",
]
