"""Figures of predicted lane occupancy: every actor's cells coloured by LON's probability.

The map and the actors are drawn as in :mod:`lonplan.viz.scene_plot`; each unique cell
(shared cells once) is filled with a colour of ``p`` (a perceptually uniform map), with
transparency growing as ``p`` falls so that the map stays readable, highest ``p`` on top.
"""

from __future__ import annotations

import numpy as np
import shapely
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.collections import PolyCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure

from lonplan.errors import ConfigError
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.scene import Scene
from lonplan.viz.scene_plot import _draw_actors, _draw_map, figure_and_axes

_MIN_P = 0.02  # cells below this are not drawn (they would only tint the whole map)


def plot_predictions(
    scene: Scene,
    t_index: int,
    predictions: dict[str, PathOccupancy],
    extent_m: tuple[float, float, float, float] | None = None,
    ax: Axes | None = None,
    title: str | None = None,
) -> Figure:
    """Draw the map, the actors at ``t_index`` and each actor's predicted cell occupancy.

    Args:
        scene: the scene.
        t_index: the step shown (the step the predictions were made at).
        predictions: actor id -> its :class:`PathOccupancy` (from ``predict_all``).
        extent_m: the view (x_min, x_max, y_min, y_max); None: around the predicted cells.
        ax: axes to draw into; None makes a new figure.
        title: figure title; None names the scene, step and horizon.

    Returns:
        The figure.
    """
    t = scene.check_t_index(t_index)
    ring_sets, prob_sets = [], []
    for occ in predictions.values():
        if not occ.paths:
            continue
        vertices = np.stack([path.cell_vertices_m for path in occ.paths])  # (P, K, V, 2)
        keep = occ.cell_valid & (occ.p >= _MIN_P)
        _, first = np.unique(occ.cell_keys[keep], return_index=True)  # shared cells once
        ring_sets.append(vertices[keep][first])
        prob_sets.append(occ.p[keep][first])
    rings = list(np.concatenate(ring_sets)) if ring_sets else []
    probs = np.concatenate(prob_sets) if prob_sets else np.zeros(0)
    order = np.argsort(probs)
    fig, ax = figure_and_axes(ax)
    if extent_m is None:
        extent_m = _extent(scene, t, rings)
    x0, x1, y0, y1 = extent_m
    if not (x1 > x0 and y1 > y0):
        raise ConfigError(f"extent_m must be (x_min, x_max, y_min, y_max), got {extent_m}")
    _draw_map(ax, scene.map, shapely.box(x0, y0, x1, y1))
    cmap = colormaps["plasma"]
    p = np.asarray(probs)[order]
    colors = cmap(p)
    colors[:, 3] = 0.25 + 0.65 * p
    ax.add_collection(
        PolyCollection(
            [rings[i] for i in order],
            facecolors=colors,
            edgecolors="none",
            zorder=3.4,
            gid="cells_p",
        )
    )
    _draw_actors(ax, scene, t, None)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.tick_params(labelsize=8)
    horizons = {occ.horizon_s for occ in predictions.values()}
    horizon = f"{next(iter(horizons)):g} s" if len(horizons) == 1 else "mixed horizons"
    ax.set_title(
        title
        or (
            f"scene {scene.scene_id}: LaneOccupancyNet, {len(predictions)} actors, "
            f"t = {scene.timestamps_s[t] - scene.timestamps_s[0]:.1f} s, horizon {horizon}"
        ),
        fontsize=10,
    )
    fig.colorbar(
        ScalarMappable(Normalize(0, 1), cmap), ax=ax, shrink=0.7, label="P(cell occupied within H)"
    )
    return fig


def _extent(scene: Scene, t: int, rings: list[np.ndarray]) -> tuple[float, float, float, float]:
    if rings:
        pts = np.concatenate(rings)
    else:
        pts = np.array([tr.xy_m[t] for tr in scene.tracks.values() if tr.valid[t]])
    lo, hi = pts.min(axis=0) - 10.0, pts.max(axis=0) + 10.0
    side = max(float((hi - lo).max()), 60.0)
    mid = (lo + hi) / 2.0
    return (mid[0] - side / 2, mid[0] + side / 2, mid[1] - side / 2, mid[1] + side / 2)
