"""Figures of a trajectory evaluation (:mod:`lonplan.evaluation.trajectories`).

From ``DIR/trajectories.json`` and the examples kept in ``DIR/trajectory_parts``,
:func:`save_trajectory_figures` writes:

- ``trajectory_reliability.png``: reliability of LON's branch probabilities (observed share
  of followed paths against the mean predicted path probability, per bin), per path and
  with a frame's followed paths merged into one exclusive event, ECE in the legend; the
  number of paths per bin below.
- ``trajectory_reach_levels.png``: calibration of LON's reach (share of recorded positions
  beyond the reach read at each level of the probability given the path, against the
  level), with the run's levels and the calibrated ones marked.
- ``trajectory_examples.png``: a few actor-frames in the actor's frame (the actor at the
  origin facing +x): LON's candidate path centerlines (grey), the recorded history (dashed)
  and future (black), LON's timed most likely paths, MTP's modes and the one-mode
  baselines, line width and opacity by probability, dots every second.

Figures use :class:`matplotlib.figure.Figure` on the Agg canvas and are saved atomically.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lonplan.config import REACH_LEVELS_DEFAULT
from lonplan.errors import DataFormatError
from lonplan.evaluation.trajectories import RESULTS, TrajectoryPart, load_parts
from lonplan.viz.evaluation_plot import METHOD_COLORS, SHORT_LABELS, calibration_axes
from lonplan.viz.scene_plot import save_figure

RELIABILITY = "trajectory_reliability.png"
EXAMPLES = "trajectory_examples.png"
REACH_LEVELS = "trajectory_reach_levels.png"


def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_branch_reliability(results: dict[str, Any]) -> Figure:
    """Reliability of LON's branch probabilities (per path and as exclusive events)."""
    fig = _figure(5.5, 6.5)
    ax, bars = fig.subplots(2, 1, height_ratios=(3, 1), sharex=True)
    calibration_axes(ax, "", "share of paths followed")
    cal = results.get("branch_calibration") or {}
    styles = (
        ("per path", cal, "tab:blue", "o"),
        ("followed paths merged", cal.get("exclusive") or {}, "tab:cyan", "s"),
    )
    width = 0.0
    for label, block, color, marker in styles:
        rel = block.get("reliability")
        if not rel:
            continue
        count = np.asarray(rel["count"])
        keep = count > 0
        x = np.asarray(rel["mean_predicted"])[keep]
        y = np.asarray(rel["observed_frequency"])[keep]
        ece = (block.get("ece") or {}).get("mean")
        text = f"LON, {label}" + (f" (ECE {ece:.3f})" if ece is not None else "")
        ax.plot(x, y, color=color, marker=marker, markersize=4, label=text)
        edges = np.asarray(rel["bin_edges"])
        centers = 0.5 * (edges[:-1] + edges[1:])
        width = float(edges[1] - edges[0]) / 2.2
        offset = -width / 2 if marker == "o" else width / 2
        bars.bar(centers + offset, count, width=width, color=color, alpha=0.7)
    if width == 0.0:
        ax.text(0.5, 0.5, "no LON paths scored", ha="center", va="center")
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(f"Branch probabilities, {results.get('horizon_s', math.nan):g} s", fontsize=10)
    bars.set_xlabel("predicted path probability")
    bars.set_ylabel("paths")
    bars.set_yscale("log")
    bars.grid(alpha=0.3)
    return fig


def choose_examples(parts: Sequence[TrajectoryPart], count: int = 4) -> list[tuple[int, int]]:
    """(part, example) pairs: one per scene in turn, until ``count``."""
    chosen: list[tuple[int, int]] = []
    depth = 0
    while len(chosen) < count:
        added = False
        for p, part in enumerate(parts):
            if depth < len(part.examples.frame) and len(chosen) < count:
                chosen.append((p, depth))
                added = True
        if not added:
            break
        depth += 1
    return chosen


def _to_actor(xy: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = xy - pose[:2]
    return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], axis=-1)


_ORDER = ("lon", "mtp", "ukf", "cv", "truth")


def _draw_example(ax: Axes, part: TrajectoryPart, g: int) -> None:
    ex = part.examples
    last = float(ex.times_s[-1]) if len(ex.times_s) else 0.0
    seconds = np.arange(1, math.floor(last + 1e-6) + 1)
    whole = np.unique(
        np.array([np.argmin(np.abs(ex.times_s - sec)) for sec in seconds], dtype=np.int64)
    )
    pose = ex.pose[g]
    for lane, ok in zip(ex.lane_xy_m[g], ex.lane_valid[g], strict=True):
        if ok:
            xy = _to_actor(lane, pose)
            ax.plot(xy[:, 0], xy[:, 1], color="0.75", linewidth=3, solid_capstyle="round")
    hist = _to_actor(ex.history_xy_m[g], pose)
    ax.plot(hist[:, 0], hist[:, 1], color="black", linestyle="--", linewidth=1)
    methods = list(part.scores.methods)
    for name in sorted(methods, key=lambda m: _ORDER.index(m) if m in _ORDER else len(_ORDER)):
        if name == "truth":
            continue
        i = methods.index(name)
        color = METHOD_COLORS.get(name, "black")
        for k in range(ex.forecast_xy_m.shape[2]):
            if not ex.forecast_valid[i, g, k]:
                continue
            p = float(ex.forecast_probability[i, g, k])
            xy = _to_actor(ex.forecast_xy_m[i, g, k], pose)
            label = f"{SHORT_LABELS.get(name, name)} {k + 1}: p {p:.2f}"
            ax.plot(
                xy[:, 0],
                xy[:, 1],
                color=color,
                linewidth=0.8 + 2.2 * p,
                alpha=0.35 + 0.65 * p,
                label=label,
            )
            ax.plot(xy[whole, 0], xy[whole, 1], ".", color=color, markersize=3)
    truth = _to_actor(ex.truth_xy_m[g], pose)
    ax.plot(truth[:, 0], truth[:, 1], color="black", linewidth=1.5, label="recorded")
    ax.plot(truth[whole, 0], truth[whole, 1], ".", color="black", markersize=4)
    ax.plot([0], [0], marker=(3, 0, -90), color="black", markersize=9)
    pts = np.concatenate(
        [truth, hist]
        + [
            _to_actor(ex.forecast_xy_m[i, g, k], pose)
            for i in range(len(methods))
            for k in range(ex.forecast_xy_m.shape[2])
            if ex.forecast_valid[i, g, k]
        ]
    )
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = 0.5 * (lo + hi)
    half = max(15.0, 0.55 * float((hi - lo).max()))
    ax.set_xlim(center[0] - half, center[0] + half)
    ax.set_ylim(center[1] - half, center[1] + half)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    frame = int(ex.frame[g])
    ax.set_title(
        f"{part.scene_id[:18]} actor {part.scores.actor_ids[frame]} t={part.scores.t_index[frame]}",
        fontsize=8,
    )
    ax.legend(fontsize=6, loc="best")


def plot_examples(parts: Sequence[TrajectoryPart], count: int = 4) -> Figure:
    """LON timed paths, MTP modes and baselines against the recorded future (module docstring).

    Args:
        parts: the run's parts (their kept examples are drawn).
        count: examples at most.
    """
    chosen = choose_examples(parts, count)
    cols = max(1, min(2, len(chosen)))
    rows = max(1, math.ceil(len(chosen) / cols))
    fig = _figure(5.0 * cols, 5.0 * rows)
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    for ax, (p, g) in zip(axes, chosen, strict=False):
        _draw_example(ax, parts[p], g)
        ax.set_xlabel("x along heading (m)")
        ax.set_ylabel("y left (m)")
    for ax in axes[len(chosen) :]:
        ax.set_axis_off()
    if not chosen:
        axes[0].text(0.5, 0.5, "no examples kept", ha="center", va="center")
    return fig


def plot_reach_levels(results: dict[str, Any]) -> Figure | None:
    """Share of recorded positions beyond the reach read at each level (None: no reach)."""
    reach = results.get("reach")
    if not reach or "level_curve" not in reach:
        return None
    fig = _figure(5.0, 4.5)
    ax = fig.subplots()
    calibration_axes(
        ax,
        "level of p given the path at which the reach is read",
        "share of recorded positions beyond it",
    )
    curve = reach["level_curve"]
    ax.plot(curve["levels"], curve["share_beyond"], color="tab:blue", marker="o", markersize=3)
    used = (results.get("config") or {}).get("reach_levels") or {}
    cal = reach["calibrated_levels"]
    for name, marker in (("early", "<"), ("nominal", "o"), ("late", ">")):
        # calibrated: the share beyond equals the design's level (evaluation.trajectories)
        target = getattr(REACH_LEVELS_DEFAULT, name)
        ax.plot([cal[name]], [target], marker=marker, color="tab:red", linestyle="none")
        if name in used:
            ax.axvline(used[name], color="tab:gray", linewidth=0.8, linestyle=":")
    ax.plot([], [], color="tab:red", marker="o", linestyle="none", label="calibrated levels")
    ax.plot([], [], color="tab:gray", linestyle=":", label="this run's levels")
    ax.legend(fontsize=8, loc="upper left")
    ax.set_title(
        f"Reach levels, {results.get('horizon_s', math.nan):g} s, "
        f"{reach['n_actor_frames']} actor-frames",
        fontsize=10,
    )
    return fig


def save_trajectory_figures(
    out_dir: str | os.PathLike[str], results: dict[str, Any] | None = None, count: int = 4
) -> list[Path]:
    """Write the run's figures into ``out_dir`` (module docstring); their paths.

    Args:
        out_dir: the run's folder (``trajectories.json``, ``trajectory_parts/``).
        results: the aggregated results (None: read ``trajectories.json``).
        count: examples in the example figure.
    """
    out = Path(out_dir)
    if results is None:
        try:
            results = dict(json.loads((out / RESULTS).read_text()))
        except (OSError, ValueError) as exc:
            raise DataFormatError(f"{out / RESULTS}: no readable results ({exc})") from exc
    written = [save_figure(plot_branch_reliability(results), out / RELIABILITY)]
    levels = plot_reach_levels(results)
    if levels is not None:
        written.append(save_figure(levels, out / REACH_LEVELS))
    parts = load_parts(out)
    if any(len(p.examples.frame) for p in parts):
        written.append(save_figure(plot_examples(parts, count), out / EXAMPLES))
    return written


__all__ = [
    "EXAMPLES",
    "REACH_LEVELS",
    "RELIABILITY",
    "choose_examples",
    "plot_branch_reliability",
    "plot_examples",
    "plot_reach_levels",
    "save_trajectory_figures",
]
