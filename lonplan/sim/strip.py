"""An image strip of one episode: a few frames around the SDV, side by side, in one PNG.

Each frame: the lanes (grey), the other vehicles' boxes (blue; black where they touch the
SDV), the SDV (red), its path so far (red line) and the motion it follows from that step
(orange, the plan's next seconds), and a cross at each collision so far. Drawn with
matplotlib's Agg backend; no figure stays open.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import shapely

from lonplan.geometry import box_corners
from lonplan.map.lane_map import LaneMap
from lonplan.sim.episode import EpisodeTrace


def plot_strip(
    trace: EpisodeTrace,
    lane_map: LaneMap,
    path: str | os.PathLike[str],
    frames: int = 5,
    window_m: float = 60.0,
    title: str = "",
) -> Path:
    """Write the strip of ``trace`` to ``path`` (PNG); returns the path."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    from lonplan.io.atomic import write_png_atomic

    steps = len(trace.time_s)
    picks = np.unique(np.linspace(0, max(steps - 1, 0), frames).round().astype(int))
    fig, axes = plt.subplots(1, len(picks), figsize=(3.2 * len(picks), 3.6), squeeze=False)
    half = 0.5 * window_m
    for ax, k in zip(axes[0], picks, strict=True):
        snap = trace.snapshots[k]
        cx, cy = trace.sdv_xy_m[k]
        area = shapely.box(cx - half, cy - half, cx + half, cy + half)
        lanes = lane_map.tree.query(area, predicate="intersects")
        rings = [
            np.asarray(lane_map.lane_polygons[i].exterior.coords)
            for i in lanes
            if isinstance(lane_map.lane_polygons[i], shapely.Polygon)
        ]
        ax.add_collection(
            PolyCollection(rings, facecolors="#e3e3e3", edgecolors="#c4c4c4", linewidths=0.4)
        )
        boxes = box_corners(
            snap.center_m, snap.heading_rad, snap.length_m[:, None], snap.width_m[:, None]
        )
        touching = {e.actor_id for e in trace.collisions if abs(e.time_s - trace.time_s[k]) < 1.0}
        colors = ["#d62728"] + ["#222222" if vid in touching else "#4a78b5" for vid in snap.ids[1:]]
        ax.add_collection(PolyCollection(list(boxes), facecolors=colors, edgecolors="none"))
        ax.plot(trace.sdv_xy_m[: k + 1, 0], trace.sdv_xy_m[: k + 1, 1], color="#d62728", lw=1.0)
        motion = trace.motions[k]
        if motion is not None:
            ax.plot(motion.xy_m[:, 0], motion.xy_m[:, 1], color="#ff9f1c", lw=1.2, ls="--")
        for event in trace.collisions:
            if event.time_s <= trace.time_s[k] + 1e-9:
                j = int(np.argmin(np.abs(trace.time_s - event.time_s)))
                ax.plot(*trace.sdv_xy_m[j], marker="x", color="black", ms=8, mew=2)
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cy - half, cy + half)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ttc = trace.min_ttc_s[k]
        ax.set_title(
            f"t = {trace.time_s[k]:.1f} s, v = {trace.sdv_speed_mps[k]:.1f} m/s"
            + (f"\nTTC {ttc:.1f} s" if np.isfinite(ttc) else "\nno TTC conflict"),
            fontsize=8,
        )
    fig.suptitle(title or trace.episode_id, fontsize=9)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.93))
    out = write_png_atomic(fig, path, dpi=110)
    plt.close(fig)
    return out
