"""Figures of the planning stages: most likely paths, their timing, and a plan's QPs.

- :func:`plot_cost_map_layers`: a cost map's occupancy, one time bin and off-road cells.
- :func:`plot_most_likely_paths`: the map, the actors, and each actor's most likely paths
  (DESIGN section 9) up to the reach (line width and opacity by the path's probability),
  the 0.8 / 0.2 brackets as ticks, and the recorded future where the scene has one.
- :func:`plot_timed_trajectories`: s(t) and v(t) of timed paths with their early / late
  profiles (the timing brackets).
- :func:`plot_plan`: one planning cycle (DESIGN section 10): the plan over the cost map, the
  path QP's offset l(s) within its hard bounds, the speed QP's s(t) among the ST footprints
  of the moving actors (coloured by the planner's decision), and v, a, jerk within the
  limits.

Shapes: T timesteps, n path knots.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import shapely
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from lonplan.costmap import CostMap
from lonplan.errors import ConfigError
from lonplan.planning.config import PLAN_DEFAULT, PlanConfig
from lonplan.planning.result import Decision, PlanResult
from lonplan.planning.st import EgoPath, STFootprint, st_footprints
from lonplan.scene import Scene
from lonplan.search import ActorPath
from lonplan.timing import TimedTrajectory
from lonplan.viz.scene_plot import _draw_actors, _draw_map, figure_and_axes

_DECISION_COLOR = {
    Decision.YIELD: "tab:red",
    Decision.OVERTAKE: "tab:green",
    Decision.ALONGSIDE: "tab:purple",
    Decision.STOP: "black",
    Decision.NUDGE_LEFT: "tab:brown",
    Decision.NUDGE_RIGHT: "tab:brown",
    Decision.IGNORE: "tab:gray",
}
_MIN_P = 0.05  # cost-map cells below this are not drawn under the plan


def _figure(width_in: float, height_in: float) -> Figure:
    """A new figure on the Agg canvas (no pyplot state), constrained layout."""
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_cost_map_layers(cost_map: CostMap, time_bin: int = 2) -> Figure:
    """Three panels of a cost map (:meth:`CostMap.plot` each): occupancy, a bin, off-road.

    ``occupancy`` is drawn with the timed trajectories, then one time bin of
    ``occupancy_by_time``, then ``offroad``.

    Args:
        cost_map: the cost map.
        time_bin: the bin shown (clipped to the last one).
    """
    fig = _figure(19.0, 6.0)
    axes = fig.subplots(1, 3)
    cost_map.plot(ax=axes[0], layer="occupancy")
    b = min(max(time_bin, 0), cost_map.num_bins - 1)
    cost_map.plot(ax=axes[1], layer="occupancy_by_time", time_bin=b, show_trajectories=False)
    cost_map.plot(ax=axes[2], layer="offroad", show_trajectories=False)
    return fig


def _view(points_m: np.ndarray, margin_m: float, min_side_m: float) -> tuple[float, ...]:
    lo, hi = points_m.min(axis=0) - margin_m, points_m.max(axis=0) + margin_m
    side = max(float((hi - lo).max()), min_side_m)
    mid = (lo + hi) / 2
    return (mid[0] - side / 2, mid[0] + side / 2, mid[1] - side / 2, mid[1] + side / 2)


def _draw_scene(ax: Axes, scene: Scene, t: int, extent_m: Sequence[float]) -> None:
    x0, x1, y0, y1 = extent_m
    _draw_map(ax, scene.map, shapely.box(x0, y0, x1, y1))
    _draw_actors(ax, scene, t, None)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.tick_params(labelsize=8)


def _point_at(path: ActorPath, s_m: float) -> np.ndarray:
    return np.array([np.interp(s_m, path.stations_s_m, path.centerline_m[:, k]) for k in range(2)])


def plot_most_likely_paths(
    scene: Scene,
    t_index: int,
    paths: Mapping[str, Sequence[ActorPath]],
    extent_m: Sequence[float] | None = None,
    ax: Axes | None = None,
    show_future: bool = True,
    label_probabilities: bool = True,
) -> Figure:
    """Draw each actor's most likely paths up to their reach over the map.

    Each path's centreline is drawn from the actor (s = 0) to its reach (``reach_s_m``),
    width and opacity growing with its probability; a bar across it marks the late (0.8)
    and early (0.2) brackets; the probability is written at the reach.

    Args:
        scene: the scene.
        t_index: the step the paths were predicted at.
        paths: actor id -> its most likely paths (``most_likely_paths``), most probable first.
        extent_m: the view (x_min, x_max, y_min, y_max); None: around the paths.
        ax: axes to draw into; None makes a new figure.
        show_future: draw the recorded future (next ``horizon_s``) of each actor dashed.
        label_probabilities: write each path's probability at its reach.

    Returns:
        The figure.
    """
    t = scene.check_t_index(t_index)
    fig, ax = figure_and_axes(ax)
    drawn = [p for ps in paths.values() for p in ps]
    if extent_m is None:
        pts = [p.centerline_m for p in drawn] or [
            np.array([tr.xy_m[t] for tr in scene.tracks.values() if tr.valid[t]])
        ]
        extent_m = _view(np.concatenate(pts), 10.0, 60.0)
    if len(extent_m) != 4 or not (extent_m[1] > extent_m[0] and extent_m[3] > extent_m[2]):
        raise ConfigError(f"extent_m must be (x_min, x_max, y_min, y_max), got {extent_m}")
    _draw_scene(ax, scene, t, extent_m)
    cmap = colormaps["tab10"]
    for i, (actor_id, actor_paths) in enumerate(paths.items()):
        color = cmap(i % 10)
        for path in actor_paths:
            upto = path.stations_s_m <= path.reach_early_s_m
            keep = path.centerline_m[upto]
            reach = _point_at(path, path.reach_s_m)
            ax.plot(*keep.T, "-", color=color, lw=0.8, alpha=0.35, zorder=7.0)
            nominal = path.centerline_m[path.stations_s_m <= path.reach_s_m]
            line = np.vstack([nominal, reach[None]])
            prob = float(path.probability)
            width, alpha = 1.0 + 3.0 * prob, 0.4 + 0.6 * prob
            ax.plot(*line.T, "-", color=color, lw=width, alpha=alpha, zorder=7.2)
            for s_m in (path.reach_late_s_m, path.reach_early_s_m):
                ax.plot(*_point_at(path, s_m), marker="|", color=color, ms=8, zorder=7.3)
            ax.plot(*reach, marker="o", color=color, ms=4, zorder=7.4)
            if label_probabilities:
                ax.annotate(
                    f"{prob:.2f}",
                    (float(reach[0]), float(reach[1])),
                    textcoords="offset points",
                    xytext=(3, 3),
                    fontsize=7,
                    color=color,
                    zorder=7.5,
                )
        if show_future and actor_paths:
            track = scene.track(actor_id)
            horizon = actor_paths[0].horizon_s
            end = min(t + scene.horizon_steps(horizon), scene.num_steps - 1)
            steps = np.flatnonzero(track.valid[t : end + 1]) + t
            if len(steps) > 1:
                ax.plot(*track.xy_m[steps].T, "--", color="black", lw=0.9, zorder=7.1)
    ax.set_title(
        f"scene {scene.scene_id}: most likely paths to their reach (dashed: recorded future)",
        fontsize=9,
    )
    return fig


def plot_timed_trajectories(
    trajectories: Sequence[TimedTrajectory], axes: Sequence[Axes] | None = None
) -> Figure:
    """Draw s(t) and v(t) of timed trajectories with their early and late profiles.

    Args:
        trajectories: timed trajectories (``ActorPath.timed``), e.g. one actor's paths.
        axes: two axes (s(t), v(t)); None makes a new figure.

    Returns:
        The figure.
    """
    if axes is None:
        fig = _figure(10.0, 3.8)
        ax_s, ax_v = fig.subplots(1, 2)
    else:
        if len(axes) != 2:
            raise ConfigError(f"plot_timed_trajectories needs two axes, got {len(axes)}")
        ax_s, ax_v = axes
        fig = ax_s.get_figure(root=True)  # type: ignore[assignment]
    cmap = colormaps["tab10"]
    for i, traj in enumerate(trajectories):
        color = cmap(i % 10)
        label = f"{traj.actor_id} p={traj.probability:.2f}"
        ax_s.plot(traj.t_s, traj.s_m, "-", color=color, label=label)
        ax_v.plot(traj.t_s, traj.v_mps, "-", color=color, label=label)
        early, late = traj.early, traj.late
        if early is not None and late is not None:
            ax_s.fill_between(traj.t_s, late.s_m, early.s_m, color=color, alpha=0.15, lw=0)
        for prof, style in ((early, "--"), (late, ":")):
            if prof is not None:
                ax_s.plot(prof.t_s, prof.s_m, style, color=color, lw=1.0)
                ax_v.plot(prof.t_s, prof.v_mps, style, color=color, lw=1.0)
        if np.isfinite(traj.speed_cap_mps):
            ax_v.axhline(traj.speed_cap_mps, color=color, lw=0.6, alpha=0.5)
    ax_s.set_xlabel("t [s]")
    ax_s.set_ylabel("s [m] along the path")
    ax_s.set_title("s(t): nominal (solid), early (--), late (:)", fontsize=9)
    ax_v.set_xlabel("t [s]")
    ax_v.set_ylabel("v [m/s]")
    ax_v.set_title("v(t) (thin: speed cap)", fontsize=9)
    ax_s.legend(fontsize=7)
    for ax in (ax_s, ax_v):
        ax.grid(alpha=0.3)
    return fig


def plan_footprints(
    scene: Scene,
    result: PlanResult,
    trajectories: Mapping[str, Sequence[TimedTrajectory]],
    config: PlanConfig = PLAN_DEFAULT,
) -> list[STFootprint]:
    """The ST footprints of the moving actors on a plan's path, as the speed QP saw them.

    Rebuilt from the plan's path (:func:`lonplan.planning.st.st_footprints`) for figures,
    without the SDV and the actors that the plan took as static (``result.static_ids``:
    the path QP's bounds and stop fences handle those).

    Args:
        scene: the scene planned on.
        result: the plan.
        trajectories: the cost map's timed trajectories (``CostMap.trajectories``).
        config: the planner's configuration (speed QP steps, corridor margin).
    """
    times = np.arange(config.speed.num_steps, dtype=np.float64) * config.speed.dt_s
    ego_path = EgoPath(result.path.arc_m, result.path.xy_m, result.path.heading_rad)
    skip = frozenset({result.sdv_id, *result.static_ids})
    sdv = scene.track(result.sdv_id)
    half_w = sdv.width_m / 2 + config.speed.corridor_margin_m
    return st_footprints(
        ego_path, trajectories, times, half_w, skip,
        ego_length_m=sdv.length_m, keep_speed=config.speed.keep_speed_bracket,
    )  # fmt: skip


def _draw_occupancy(ax: Axes, cost_map: CostMap) -> None:
    """The cost map's occupancy layer (p >= 0.05) over the lanes, under the actors."""
    from matplotlib.transforms import Affine2D

    spec = cost_map.spec
    h, w = spec.shape
    ox, oy = spec.origin_xy_m
    res = spec.resolution_m
    place = Affine2D().rotate_around(ox, oy, spec.rotation_rad) + ax.transData
    values = cost_map.layer("occupancy")
    ax.imshow(
        np.ma.masked_where(values < _MIN_P, values),
        origin="lower",
        extent=(ox, ox + w * res, oy, oy + h * res),
        cmap="viridis",
        vmin=0.0,
        vmax=1.0,
        alpha=0.7,
        transform=place,
        interpolation="nearest",
        zorder=3.0,
    )


def plot_plan(
    scene: Scene,
    result: PlanResult,
    trajectories: Mapping[str, Sequence[TimedTrajectory]] | None = None,
    config: PlanConfig = PLAN_DEFAULT,
    cost_map: CostMap | None = None,
) -> Figure:
    """Draw one planning cycle: map view, l(s), s(t) with ST footprints, v / a / jerk.

    Args:
        scene: the scene planned on.
        result: the plan (:func:`lonplan.planning.plan`).
        trajectories: the timed trajectories the planner used (``CostMap.trajectories``)
            for the ST footprints; None: no footprints.
        config: the planner's configuration (limits drawn as dashed lines).
        cost_map: a :class:`lonplan.costmap.CostMap` whose ``occupancy`` layer (p >= 0.05)
            is drawn in the map view; None: the map only.

    Returns:
        The figure (2 x 3 panels).
    """
    fig = _figure(15.0, 8.5)
    grid = fig.add_gridspec(2, 3)
    ax_map = fig.add_subplot(grid[:, 0])
    ax_l = fig.add_subplot(grid[0, 1])
    ax_st = fig.add_subplot(grid[0, 2])
    ax_v = fig.add_subplot(grid[1, 1])
    ax_aj = fig.add_subplot(grid[1, 2])
    traj, path = result.trajectory, result.path
    t = result.t_index
    sdv = scene.track(result.sdv_id)
    lim = config.limits

    extent = _view(np.vstack([path.xy_m, sdv.xy_m[t][None]]), 15.0, 60.0)
    _draw_scene(ax_map, scene, t, extent)
    if cost_map is not None:
        _draw_occupancy(ax_map, cost_map)
    ax_map.plot(*path.xy_m.T, "-", color="tab:red", lw=1.0, zorder=8)
    ax_map.plot(*traj.xy_m.T, "-", color="tab:red", lw=3.0, zorder=8.1, label="planned (8 s)")
    end = min(t + scene.horizon_steps(traj.t_s[-1]), scene.num_steps - 1)
    steps = np.flatnonzero(sdv.valid[t : end + 1]) + t
    if len(steps) > 1:
        ax_map.plot(*sdv.xy_m[steps].T, "--", color="black", lw=1.0, zorder=8.2, label="recorded")
    ax_map.legend(fontsize=8, loc="upper right")
    ax_map.set_title(f"plan: {result.status.value} (scene {result.scene_id}, step {t})", fontsize=9)

    arc = path.arc_m
    lower = np.where(np.isfinite(path.lower_m), path.lower_m, np.nan)
    upper = np.where(np.isfinite(path.upper_m), path.upper_m, np.nan)
    ax_l.fill_between(arc, lower, upper, color="tab:blue", alpha=0.12, label="hard bounds")
    ax_l.plot(arc, lower, color="tab:blue", lw=0.8)
    ax_l.plot(arc, upper, color="tab:blue", lw=0.8)
    ax_l.plot(arc, path.l_m, color="tab:red", lw=1.6, label="l(s)")
    ax_l.axhline(0.0, color="black", lw=0.5)
    ax_l.set_xlabel("arc length along the path [m]")
    ax_l.set_ylabel("lateral offset l [m] (left +)")
    ax_l.set_title(
        f"path QP: {len(arc)} knots, {result.solve_time_s.path_s * 1e3:.1f} ms", fontsize=9
    )
    ax_l.legend(fontsize=8)

    if trajectories is not None:
        for fp in plan_footprints(scene, result, trajectories, config):
            decision = result.decisions.get(fp.actor_id, Decision.IGNORE)
            color = _DECISION_COLOR.get(decision, "tab:gray")
            times = np.arange(len(fp.present)) * config.speed.dt_s
            ax_st.fill_between(
                times,
                fp.s_lo_m,
                fp.s_hi_m,
                where=fp.present,
                color=color,
                alpha=0.15 + 0.6 * fp.probability,
                lw=0,
            )
            first = int(np.flatnonzero(fp.present)[0])
            ax_st.annotate(
                f"{fp.actor_id} {decision.value} p={fp.probability:.2f}",
                (times[first], fp.s_lo_m[first]),
                fontsize=6,
                color=color,
            )
    ax_st.fill_between(
        traj.t_s,
        traj.s_m - sdv.length_m / 2,
        traj.s_m + sdv.length_m / 2,
        color="tab:red",
        alpha=0.2,
        lw=0,
    )
    ax_st.plot(traj.t_s, traj.s_m, color="tab:red", lw=1.6, label="ego s(t)")
    ax_st.set_ylim(-5.0, max(float(traj.s_m[-1]) * 1.5, 30.0))
    ax_st.set_xlabel("t [s]")
    ax_st.set_ylabel("s [m] along the path")
    ax_st.set_title(
        f"speed QP: ST footprints (red yield, green overtake), "
        f"{result.solve_time_s.speed_s * 1e3:.1f} ms",
        fontsize=9,
    )
    ax_st.legend(fontsize=8, loc="upper left")

    ax_v.plot(traj.t_s, traj.v_mps, color="tab:red", lw=1.6, label="v")
    ax_v.axhline(lim.v_max_mps, color="tab:red", ls="--", lw=0.8, label="v max")
    ax_v.axhline(config.speed.v_cruise_mps, color="tab:gray", ls=":", lw=0.8, label="cruise")
    ax_v.set_xlabel("t [s]")
    ax_v.set_ylabel("v [m/s]")
    ax_v.set_ylim(0.0, lim.v_max_mps * 1.1)
    ax_v.legend(fontsize=8)
    ax_v.set_title("speed", fontsize=9)

    ax_aj.plot(traj.t_s, traj.a_mps2, color="tab:blue", lw=1.4, label="a [m/s²]")
    ax_aj.plot(traj.t_s, traj.jerk_mps3, color="tab:orange", lw=1.0, label="jerk [m/s³]")
    for value, color in (
        (lim.a_min_mps2, "tab:blue"),
        (lim.a_max_mps2, "tab:blue"),
        (lim.jerk_min_mps3, "tab:orange"),
        (lim.jerk_max_mps3, "tab:orange"),
    ):
        ax_aj.axhline(value, color=color, ls="--", lw=0.7)
    ax_aj.set_xlabel("t [s]")
    ax_aj.set_title("acceleration and jerk (dashed: limits)", fontsize=9)
    ax_aj.legend(fontsize=8)
    for ax in (ax_l, ax_st, ax_v, ax_aj):
        ax.grid(alpha=0.3)
    return fig
