"""Scene figures as in the paper's Figure 3: the map, the actors, and one actor's labelled cells.

:func:`plot_scene` draws, in the world frame and with equal axes:

- the map: drivable areas, lane polygons (light grey, intersection lanes tinted), lane
  boundaries, crosswalks (hatched) and sparse lane-direction arrows (outside intersections);
- every actor observed at ``t_index`` as an oriented box with a heading tick, coloured by
  kind (the SDV red, the actor of interest dark blue), with a fading 2 s history trail;
- the actor of interest's future over the horizon as a dashed line, with its footprint at
  the horizon's end dashed;
- the actor's candidate paths (thin centerlines) and their valid cells, one polygon per
  valid cell of every path (shared cells are drawn once per path that holds them), coloured
  by label: 1 = occupied (green fill), 0 = free (light outline), -1 = unknown (grey hatch).

Each layer is one matplotlib collection whose ``gid`` names it (``"lanes"``,
``"cells_occupied"``, ...; see ``CELL_LAYERS``), so tests and callers can find it. Figures are
made with :class:`matplotlib.figure.Figure` on the Agg canvas, never through pyplot's global
state, so plotting is safe in scripts, servers and tests.

Choices where the paper is silent:

- ``actor_id=None`` picks the moving vehicle (vehicle, bus or motorcyclist other than the
  SDV, speed > 0.5 m/s) with the most candidate paths at ``t_index``, ties to the first in
  track order (:func:`choose_actor`); if no vehicle moves, any vehicle with paths; if none has
  paths, the scene is drawn without an actor of interest.
- ``t_index=None`` is the latest step from which the whole horizon is still in the scene
  (index 49 of a 110-step AV2 scenario with a 6 s horizon: AV2's "current" step).
- The default view is a square around the actor, its future and its valid cells, padded by
  8 m and at least 40 m wide; only map elements that intersect it are drawn.

Shapes: A actors, P paths, K cells per path, V vertices per cell ring. Metres, world frame.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt
import shapely
from matplotlib import patheffects
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from lonplan.config import PATHS_PAPER, PathConfig
from lonplan.errors import ConfigError, SceneError, SceneWarning
from lonplan.geometry import FloatArray, box_corners
from lonplan.io.atomic import write_png_atomic
from lonplan.io.sources import find_sources
from lonplan.labels import occupancy_labels
from lonplan.map.lane_map import Lane, LaneMap
from lonplan.paths import LanePath, candidate_paths
from lonplan.scene import ActorKind, Scene

Int8Array = npt.NDArray[np.int8]
Extent = tuple[float, float, float, float]
"""(x_min, x_max, y_min, y_max) in metres, world frame (matplotlib's ``extent`` order)."""

VEHICLE_KINDS = frozenset({ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST})
"""Kinds that :func:`choose_actor` considers (lane-following vehicles)."""
MOVING_SPEED_MPS = 0.5
"""An actor faster than this is moving (the paper's evaluation filter)."""
HISTORY_S = 2.0
"""Length of the history trails."""
CELL_LAYERS = ("cells_occupied", "cells_free", "cells_unknown")
"""``gid`` of the cell collections, for labels 1, 0 and -1."""

_VIEW_PAD_M = 8.0
_MIN_VIEW_M = 40.0
_ARROW_SPACING_M = 20.0
_ARROW_LENGTH_M = 2.2
_DPI = 150

_COLOR = {
    "drivable": "#e9e9e9",
    "lane": "#d2d2d2",
    "intersection": "#e9d8b4",
    "boundary": "#9a9a9a",
    "crosswalk_face": "#fbfbfb",
    "crosswalk_hatch": "#b5b5b5",
    "arrow": "#8a8a8a",
    "path": "#1b5e20",
    "occupied_face": "#7ccf7c",
    "occupied_edge": "#2e7d32",
    "free_edge": "#7e9cc4",
    "unknown_face": "#e4e4e4",
    "unknown_edge": "#8c8c8c",
    "sdv": "#d62728",
    "actor": "#0b2a6b",
}
_KIND_COLOR = {
    ActorKind.VEHICLE: "#8fb8de",
    ActorKind.BUS: "#5aa9a0",
    ActorKind.MOTORCYCLIST: "#b784c9",
    ActorKind.CYCLIST: "#e39a5b",
    ActorKind.PEDESTRIAN: "#e8c547",
    ActorKind.STATIC: "#a3a3a3",
    ActorKind.UNKNOWN: "#c4c4c4",
}


def default_t_index(scene: Scene, horizon_s: float) -> int:
    """The latest step from which ``horizon_s`` seconds are still inside the scene (>= 0)."""
    return max(0, scene.num_steps - 1 - scene.horizon_steps(horizon_s))


def choose_actor(
    scene: Scene,
    t_index: int,
    config: PathConfig = PATHS_PAPER,
    min_speed_mps: float = MOVING_SPEED_MPS,
) -> str | None:
    """The actor a scene figure shows by default (see the module docstring).

    Args:
        scene: the scene.
        t_index: the step shown.
        config: candidate-path parameters.
        min_speed_mps: vehicles faster than this count as moving.

    Returns:
        The id of the moving vehicle (not the SDV) with the most candidate paths, ties to the
        first in track order; a non-moving vehicle with paths if none moves; None if no
        vehicle observed at ``t_index`` has a candidate path.
    """
    actor_id, _ = _choose(scene, scene.check_t_index(t_index), config, min_speed_mps)
    return actor_id


def _choose(
    scene: Scene, t: int, config: PathConfig, min_speed_mps: float
) -> tuple[str | None, list[LanePath]]:
    best: dict[bool, tuple[int, str, list[LanePath]]] = {}
    for tid, track in scene.tracks.items():
        if tid == scene.sdv_id or track.kind not in VEHICLE_KINDS or not track.valid[t]:
            continue
        with warnings.catch_warnings():
            # Off-map vehicles are simply not chosen; no warning for each of them.
            warnings.simplefilter("ignore", SceneWarning)
            paths = candidate_paths(scene, tid, t, config)
        moving = bool(track.speed_mps[t] > min_speed_mps)
        if paths and (moving not in best or len(paths) > best[moving][0]):
            best[moving] = (len(paths), tid, paths)
    for moving in (True, False):
        if moving in best:
            return best[moving][1], best[moving][2]
    return None, []


def plot_scene(
    scene: Scene,
    actor_id: str | None = None,
    t_index: int | None = None,
    horizon_s: float = 6.0,
    config: PathConfig = PATHS_PAPER,
    ax: Axes | None = None,
    extent_m: Extent | None = None,
) -> Figure:
    """Draw a scene, an actor's candidate paths and their cell labels (paper Figure 3).

    Args:
        scene: the scene.
        actor_id: the actor of interest; None chooses one (:func:`choose_actor`).
        t_index: the step shown; None is the latest step with the whole horizon ahead
            (:func:`default_t_index`). Negative values count from the end.
        horizon_s: label horizon H in seconds (the paper uses 3, 6 and 9).
        config: candidate-path parameters (paper defaults).
        ax: axes to draw into; None makes a new figure on the Agg canvas.
        extent_m: the view, (x_min, x_max, y_min, y_max) in metres; None zooms to the
            actor's paths and future.

    Returns:
        The figure drawn into: a new one (its only axes is ``fig.axes[0]``), or the figure
        that holds ``ax``.

    Raises:
        SceneError: unknown actor, bad ``t_index``, or the actor not observed at ``t_index``.
        ConfigError: ``horizon_s`` not > 0, or an empty ``extent_m``.
    """
    if not (np.isfinite(horizon_s) and horizon_s > 0):
        raise ConfigError(f"horizon_s must be > 0, got {horizon_s}")
    t = scene.check_t_index(default_t_index(scene, horizon_s) if t_index is None else t_index)
    if actor_id is None:
        actor_id, paths = _choose(scene, t, config, MOVING_SPEED_MPS)
    else:
        track = scene.track(actor_id)
        if not track.valid[t]:
            raise SceneError(
                f"scene {scene.scene_id!r}: actor {actor_id!r} is not observed at t_index {t}"
            )
        paths = candidate_paths(scene, actor_id, t, config)
    labels: Int8Array = (
        occupancy_labels(scene, actor_id, t, paths, horizon_s)
        if actor_id is not None and paths
        else np.zeros((0, config.num_cells), dtype=np.int8)
    )

    fig, ax = figure_and_axes(ax)
    if extent_m is None:
        extent_m = _default_extent(scene, actor_id, t, horizon_s, paths)
    x0, x1, y0, y1 = (float(v) for v in extent_m)
    if not (x1 > x0 and y1 > y0):
        raise ConfigError(f"extent_m must be (x_min, x_max, y_min, y_max), got {extent_m}")
    view = shapely.box(x0, y0, x1, y1)

    has_crosswalks = _draw_map(ax, scene.map, view)
    _draw_paths(ax, paths)
    present = _draw_cells(ax, paths, labels)
    kinds = _draw_actors(ax, scene, t, actor_id)
    if actor_id is not None:
        _draw_future(ax, scene, actor_id, t, horizon_s)

    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.tick_params(labelsize=8)
    ax.set_facecolor("white")
    ax.set_title(_title(scene, actor_id, t, horizon_s, paths), fontsize=10)
    ax.legend(
        handles=_legend_handles(scene, actor_id, kinds, present, has_crosswalks),
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
        frameon=False,
    )
    return fig


def figure_and_axes(ax: Axes | None) -> tuple[Figure, Axes]:
    """The figure holding ``ax``, or a new 10 x 8 in figure on the Agg canvas and its axes."""
    if ax is not None:
        return ax.get_figure(root=True), ax  # type: ignore[return-value]
    fig = Figure(figsize=(10.0, 8.0), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = _DPI) -> Path:
    """Write ``fig`` as a PNG at ``path`` atomically (a temporary file, then a rename)."""
    return write_png_atomic(fig, path, dpi=dpi, facecolor="white")


def plot_scene_to_file(
    source_path: str | os.PathLike[str],
    actor_id: str | None,
    t_s: float,
    out_png: str | os.PathLike[str],
    horizon_s: float = 6.0,
    scene_id: str | None = None,
) -> Path:
    """Load a scene, draw it with :func:`plot_scene` and write the PNG (``lonplan plot scene``).

    Args:
        source_path: anything :func:`lonplan.io.find_sources` reads (file or folder).
        actor_id: the actor of interest; None chooses one (:func:`choose_actor`).
        t_s: time in seconds after the scene's first step (nearest step).
        out_png: the PNG to write (atomically).
        horizon_s: label horizon in seconds.
        scene_id: which scene of the source; None is the first one.

    Returns:
        The path of the PNG.

    Raises:
        SceneError: no scene with ``scene_id``, ``t_s`` outside the scene, an unknown actor,
            or the actor not observed at ``t_s``.
        DataFormatError: the source cannot be read.
    """
    scene = _load_scene(source_path, scene_id)
    where = f"scene {scene.scene_id!r} ({source_path})"
    half_step = 0.5 * scene.dt_s
    if not (np.isfinite(t_s) and -half_step <= t_s <= scene.duration_s + half_step):
        raise SceneError(f"{where}: t = {t_s} s is outside the scene [0, {scene.duration_s:.1f}] s")
    t = scene.t_index_at(t_s)
    if actor_id is not None:
        if actor_id not in scene.tracks:
            observed = [
                tid for tid, tr in scene.tracks.items() if tr.valid[t] and tr.kind in VEHICLE_KINDS
            ]
            shown = ", ".join(observed[:12]) + (" ..." if len(observed) > 12 else "")
            raise SceneError(
                f"{where}: no actor {actor_id!r} among its {len(scene.tracks)} tracks "
                f"(vehicles observed at t = {t_s:g} s: {shown or 'none'})"
            )
        track = scene.tracks[actor_id]
        if not track.valid[t]:
            steps = track.valid_indices()
            first, last = scene.timestamps_s[[steps[0], steps[-1]]] - scene.timestamps_s[0]
            raise SceneError(
                f"{where}: actor {actor_id!r} is not observed at t = {t_s:g} s (index {t}); "
                f"it is observed between {first:.1f} s and {last:.1f} s"
            )
    fig = plot_scene(scene, actor_id, t, horizon_s)
    return save_figure(fig, out_png)


def _load_scene(source_path: str | os.PathLike[str], scene_id: str | None) -> Scene:
    sources = find_sources(source_path)
    if scene_id is not None:
        # Sources named after the scene (AV2 folders, CommonRoad files) are read first.
        sources.sort(key=lambda src: scene_id not in src.path.name)
    seen: list[str] = []
    for source in sources:
        scene = source.read()
        if scene_id is None or scene.scene_id == scene_id:
            return scene
        seen.append(scene.scene_id)
    shown = ", ".join(seen[:10]) + (" ..." if len(seen) > 10 else "")
    raise SceneError(f"{source_path}: no scene with id {scene_id!r} (found: {shown})")


def _default_extent(
    scene: Scene, actor_id: str | None, t: int, horizon_s: float, paths: Sequence[LanePath]
) -> Extent:
    if actor_id is None:
        x0, y0, x1, y1 = scene.map.bounds_m()
        lo, hi = np.array([x0, y0]), np.array([x1, y1])
    else:
        track = scene.tracks[actor_id]
        end = min(t + scene.horizon_steps(horizon_s), scene.num_steps - 1)
        start = max(0, t - (round(HISTORY_S / scene.dt_s) if scene.dt_s > 0 else 0))
        seen = track.xy_m[start : end + 1][track.valid[start : end + 1]]  # history + future
        cells = [p.cell_vertices_m[p.cell_valid].reshape(-1, 2) for p in paths]
        points = np.vstack([seen, *cells])
        lo, hi = points.min(axis=0), points.max(axis=0)
    center = 0.5 * (lo + hi)
    side = max(float(np.max(hi - lo)) + 2.0 * _VIEW_PAD_M, _MIN_VIEW_M)
    half = 0.5 * side
    return (center[0] - half, center[0] + half, center[1] - half, center[1] + half)


def _exterior_rings(geoms: Iterable[shapely.Geometry]) -> list[FloatArray]:
    """Exterior rings (each (V,2)) of the polygons in ``geoms`` (multi-parts exploded)."""
    arr = np.asarray(list(geoms), dtype=object)
    if arr.size == 0:
        return []
    parts = shapely.get_parts(arr)
    parts = parts[shapely.get_type_id(parts) == shapely.GeometryType.POLYGON]
    parts = parts[~shapely.is_empty(parts)]
    if parts.size == 0:
        return []
    coords, owner = shapely.get_coordinates(shapely.get_exterior_ring(parts), return_index=True)
    return np.split(coords, np.flatnonzero(np.diff(owner)) + 1)


def _in_view(geoms: Sequence[shapely.Geometry], view: shapely.Polygon) -> list[shapely.Geometry]:
    if not geoms:
        return []
    arr = np.asarray(geoms, dtype=object)
    return list(arr[shapely.intersects(arr, view)])


def _draw_map(ax: Axes, lane_map: LaneMap, view: shapely.Polygon) -> bool:
    """Drivable areas, lanes, boundaries, crosswalks and arrows in the view; True if crosswalks."""
    idx = np.sort(np.asarray(lane_map.tree.query(view, predicate="intersects"), dtype=np.int64))
    lanes = [lane_map.lanes[lane_map.lane_ids[i]] for i in idx]
    inter = np.array([lane.is_intersection for lane in lanes], dtype=bool)
    polygons = lane_map.lane_polygons[idx]

    ax.add_collection(
        PolyCollection(
            _exterior_rings(_in_view(lane_map.drivable_areas, view)),
            facecolors=_COLOR["drivable"],
            edgecolors="none",
            zorder=0.5,
            gid="drivable_areas",
        )
    )
    ax.add_collection(
        PolyCollection(
            _exterior_rings(polygons[~inter]),
            facecolors=_COLOR["lane"],
            edgecolors="none",
            zorder=1.0,
            gid="lanes",
        )
    )
    ax.add_collection(
        PolyCollection(
            _exterior_rings(polygons[inter]),
            facecolors=to_rgba(_COLOR["intersection"], 0.55),
            edgecolors="none",
            zorder=1.1,
            gid="intersection_lanes",
        )
    )
    crosswalks = _in_view(lane_map.crosswalks, view)
    ax.add_collection(
        PolyCollection(
            _exterior_rings(crosswalks),
            facecolors=_COLOR["crosswalk_face"],
            edgecolors=_COLOR["crosswalk_hatch"],
            hatch="////",
            linewidths=0.5,
            zorder=1.2,
            gid="crosswalks",
        )
    )
    boundaries = [b for lane in lanes for b in (lane.left_boundary_m, lane.right_boundary_m)]
    ax.add_collection(
        LineCollection(
            boundaries, colors=_COLOR["boundary"], linewidths=0.5, zorder=1.5, gid="lane_boundaries"
        )
    )
    xy, uv = _arrows([lane for lane, i in zip(lanes, inter, strict=True) if not i])
    if len(xy):
        ax.quiver(
            xy[:, 0],
            xy[:, 1],
            uv[:, 0],
            uv[:, 1],
            angles="xy",
            scale_units="xy",
            scale=1.0,
            width=0.0025,
            headwidth=4.0,
            headlength=4.0,
            headaxislength=3.5,
            color=_COLOR["arrow"],
            zorder=1.6,
            gid="lane_arrows",
        )
    return bool(crosswalks)


def _arrows(lanes: Sequence[Lane]) -> tuple[FloatArray, FloatArray]:
    """Arrow tails (N,2) and vectors (N,2): one every ~20 m of each lane, centred on it."""
    tails, vectors = [], []
    for lane in lanes:
        n = max(1, int(lane.length_m // _ARROW_SPACING_M))
        s = (np.arange(n) + 0.5) * (lane.length_m / n)
        st, xy = lane.stations_s_m, lane.stations_xy_m
        ahead = np.stack([np.interp(s + 0.5, st, xy[:, d]) for d in (0, 1)], axis=1)
        behind = np.stack([np.interp(s - 0.5, st, xy[:, d]) for d in (0, 1)], axis=1)
        d = ahead - behind
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        ok = norm[:, 0] > 1e-9
        unit = d[ok] / norm[ok]
        mid = 0.5 * (ahead + behind)[ok]
        tails.append(mid - 0.5 * _ARROW_LENGTH_M * unit)
        vectors.append(_ARROW_LENGTH_M * unit)
    if not tails:
        return np.zeros((0, 2)), np.zeros((0, 2))
    return np.vstack(tails), np.vstack(vectors)


def _draw_paths(ax: Axes, paths: Sequence[LanePath]) -> None:
    ax.add_collection(
        LineCollection(
            [p.centerline_m for p in paths],
            colors=_COLOR["path"],
            linewidths=0.8,
            linestyles=(0, (1.0, 2.0)),
            alpha=0.8,
            zorder=3.6,
            gid="path_centerlines",
        )
    )


def _draw_cells(ax: Axes, paths: Sequence[LanePath], labels: Int8Array) -> set[int]:
    """One polygon per valid cell of each path, one collection per label; returns labels drawn."""
    if paths:
        vertices = np.concatenate([p.cell_vertices_m for p in paths])  # (P*K, V, 2)
        valid = np.concatenate([p.cell_valid for p in paths])
    else:
        vertices = np.zeros((0, 4, 2))
        valid = np.zeros(0, dtype=bool)
    flat = labels.reshape(-1)
    style = {
        1: {
            "facecolors": to_rgba(_COLOR["occupied_face"], 0.8),
            "edgecolors": _COLOR["occupied_edge"],
            "linewidths": 0.7,
            "zorder": 3.4,
        },
        0: {
            "facecolors": "none",
            "edgecolors": _COLOR["free_edge"],
            "linewidths": 0.6,
            "zorder": 3.2,
        },
        -1: {
            "facecolors": to_rgba(_COLOR["unknown_face"], 0.6),
            "edgecolors": _COLOR["unknown_edge"],
            "hatch": "////",
            "linewidths": 0.5,
            "zorder": 3.3,
        },
    }
    present: set[int] = set()
    for value, gid in zip((1, 0, -1), CELL_LAYERS, strict=True):
        chosen = vertices[valid & (flat == value)]
        if len(chosen):
            present.add(value)
        ax.add_collection(PolyCollection(list(chosen), gid=gid, **style[value]))  # type: ignore[arg-type]
    return present


def _actor_color(scene: Scene, track_id: str, kind: ActorKind, actor_id: str | None) -> str:
    if track_id == actor_id:
        return _COLOR["actor"]
    if track_id == scene.sdv_id:
        return _COLOR["sdv"]
    return _KIND_COLOR[kind]


def _draw_actors(ax: Axes, scene: Scene, t: int, actor_id: str | None) -> set[ActorKind]:
    """Boxes, heading ticks and history trails of the actors observed at t; returns their kinds."""
    tracks = [tr for tr in scene.tracks.values() if tr.valid[t]]
    # The actor of interest and the SDV on top of the others.
    tracks.sort(key=lambda tr: (tr.track_id == actor_id, tr.track_id == scene.sdv_id))
    if not tracks:
        return set()
    xy = np.array([tr.xy_m[t] for tr in tracks])
    heading = np.array([tr.heading_rad[t] for tr in tracks])
    length = np.array([tr.length_m for tr in tracks])
    width = np.array([tr.width_m for tr in tracks])
    colors = [_actor_color(scene, tr.track_id, tr.kind, actor_id) for tr in tracks]
    corners = box_corners(xy, heading, length[:, None], width[:, None])

    steps_back = max(1, round(HISTORY_S / scene.dt_s)) if scene.dt_s > 0 else 1
    segments, seg_colors = [], []
    for tr, color in zip(tracks, colors, strict=True):
        lo = max(0, t - steps_back)
        steps = np.flatnonzero(tr.valid[lo : t + 1]) + lo
        if len(steps) < 2:
            continue
        pts = tr.xy_m[steps]
        segments.append(np.stack([pts[:-1], pts[1:]], axis=1))
        alpha = np.linspace(0.1, 0.9, len(steps) - 1)
        rgba = np.tile(to_rgba(color), (len(alpha), 1))
        rgba[:, 3] = alpha
        seg_colors.append(rgba)
    if segments:
        ax.add_collection(
            LineCollection(
                list(np.concatenate(segments)),
                colors=np.concatenate(seg_colors),
                linewidths=1.6,
                capstyle="round",
                zorder=5.0,
                gid="history",
            )
        )
    ax.add_collection(
        PolyCollection(
            list(corners),
            facecolors=colors,
            edgecolors="#222222",
            linewidths=0.6,
            zorder=6.0,
            gid="actors",
        )
    )
    front = 0.5 * (corners[:, 0] + corners[:, 3])
    ax.add_collection(
        LineCollection(
            list(np.stack([xy, front], axis=1)),
            colors="#f5f5f5",
            linewidths=0.9,
            zorder=6.1,
            gid="actor_headings",
        )
    )
    return {tr.kind for tr in tracks if tr.track_id not in (actor_id, scene.sdv_id)}


def _draw_future(ax: Axes, scene: Scene, actor_id: str, t: int, horizon_s: float) -> None:
    track = scene.tracks[actor_id]
    end = min(t + scene.horizon_steps(horizon_s), scene.num_steps - 1)
    steps = np.flatnonzero(track.valid[t : end + 1]) + t
    xy = track.xy_m[steps]
    color = _COLOR["actor"]
    ax.plot(
        xy[:, 0],
        xy[:, 1],
        linestyle="--",
        color=color,
        linewidth=1.6,
        zorder=7.0,
        gid="future",
        path_effects=[patheffects.Stroke(linewidth=3.2, foreground="white"), patheffects.Normal()],
    )
    last = steps[-1]
    box = box_corners(
        track.xy_m[last][None, :], track.heading_rad[last : last + 1], track.length_m, track.width_m
    )
    ax.add_collection(
        PolyCollection(
            list(box),
            facecolors="none",
            edgecolors=color,
            linestyles="--",
            linewidths=1.0,
            zorder=7.0,
            gid="future_footprint",
        )
    )


def _title(
    scene: Scene, actor_id: str | None, t: int, horizon_s: float, paths: Sequence[LanePath]
) -> str:
    t_s = float(scene.timestamps_s[t] - scene.timestamps_s[0])
    when = f"t = {t_s:.1f} s (step {t}), horizon {horizon_s:g} s"
    if actor_id is None:
        return f"scene {scene.scene_id}\nno vehicle with candidate paths; {when}"
    kind = scene.tracks[actor_id].kind.value
    count = f"{len(paths)} candidate path" + ("" if len(paths) == 1 else "s")
    return f"scene {scene.scene_id}\nactor {actor_id} ({kind}), {count}; {when}"


def _legend_handles(
    scene: Scene,
    actor_id: str | None,
    kinds: set[ActorKind],
    present: set[int],
    has_crosswalks: bool,
) -> list[Patch | Line2D]:
    handles: list[Patch | Line2D] = [
        Patch(facecolor=_COLOR["lane"], edgecolor=_COLOR["boundary"], label="lane"),
        Patch(
            facecolor=_COLOR["intersection"],
            edgecolor=_COLOR["boundary"],
            label="intersection lane",
        ),
    ]
    if scene.map.drivable_areas:
        handles.append(
            Patch(facecolor=_COLOR["drivable"], edgecolor="#cccccc", label="drivable area")
        )
    if has_crosswalks:
        handles.append(
            Patch(
                facecolor=_COLOR["crosswalk_face"],
                edgecolor=_COLOR["crosswalk_hatch"],
                hatch="////",
                label="crosswalk",
            )
        )
    if actor_id is not None:
        handles.append(
            Patch(facecolor=_COLOR["actor"], edgecolor="#222222", label="actor of interest")
        )
    if scene.sdv_id is not None:
        handles.append(Patch(facecolor=_COLOR["sdv"], edgecolor="#222222", label="SDV"))
    for kind in ActorKind:
        if kind in kinds:
            handles.append(
                Patch(facecolor=_KIND_COLOR[kind], edgecolor="#222222", label=kind.value)
            )
    handles.append(
        Line2D(
            [], [], color="#555555", linewidth=1.6, alpha=0.6, label=f"history ({HISTORY_S:g} s)"
        )
    )
    if actor_id is not None:
        handles.append(
            Line2D(
                [],
                [],
                color=_COLOR["actor"],
                linestyle="--",
                linewidth=1.6,
                label="future over the horizon",
            )
        )
        handles.append(
            Line2D([], [], color=_COLOR["path"], linestyle=(0, (1.0, 2.0)), label="candidate path")
        )
        handles.append(
            Patch(
                facecolor=to_rgba(_COLOR["occupied_face"], 0.8),
                edgecolor=_COLOR["occupied_edge"],
                label="cell occupied (1)",
            )
        )
        handles.append(
            Patch(facecolor="none", edgecolor=_COLOR["free_edge"], label="cell free (0)")
        )
        if -1 in present:
            handles.append(
                Patch(
                    facecolor=to_rgba(_COLOR["unknown_face"], 0.6),
                    edgecolor=_COLOR["unknown_edge"],
                    hatch="////",
                    label="cell unknown (-1)",
                )
            )
    return handles
