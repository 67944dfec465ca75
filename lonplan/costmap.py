"""Cost map around the SDV: occupancy of every other actor, per second, and off-road cells.

:func:`costmap` predicts every actor of a scene at one step in one batch
(``Predictor.predict_all``) and turns the predictions into layers on one world-aligned grid
around the SDV (default 200 m x 200 m of 0.5 m cells, :meth:`GridSpec.world_aligned`):

- ``occupancy`` (H, W): probability that some actor other than the SDV occupies the cell at
  some time within the horizon, ``1 - prod_a (1 - p_a)`` over actors a (independent actors).
- ``occupancy_by_time`` (B, H, W): the same within each time bin ``[t_b, t_b+1]`` (1 s bins
  by default, ``time_edges_s``).
- ``offroad`` (H, W) bool: cells whose centre lies on no lane and in no drivable area.

Each actor's layers. Path occupancy (LON):

- ``occupancy``: :func:`lonplan.grid.path_occupancy_grid` (the largest p of the lane cells
  touching a grid cell), together with the actor's current footprint at p = 1 (LON's lane cells
  start at the actor's projection on its lane, so its rear half would otherwise be missing).
- ``occupancy_by_time``: the k most likely paths (:func:`lonplan.search.most_likely_paths`),
  timed (:meth:`ActorPath.timed`); in bin b, path j covers the footprints swept along its
  centreline from the late profile's station at ``t_b`` to the early profile's station at
  ``t_b+1`` (the nominal profile's stations widen that span if they fall outside it), weighted
  by the path's probability ``w_j``. The paths are exclusive events, so an actor's p in a
  cell is ``min(1, sum_j w_j [cell covered by j])``; the k paths need not exhaust the
  actor's probability, so this layer can be lower than ``occupancy``.

Trajectory mixtures (MTP, UKF, constant velocity), and every actor the chosen predictor does
not serve (pedestrians, cyclists and vehicles without candidate paths under LON, see below):
Monte Carlo over ``mc_samples`` sampled trajectories
(:func:`lonplan.grid.sample_trajectories`; one generator per actor seeded by ``seed`` and the
actor id, so that results repeat). ``occupancy`` is the share of samples whose swept
footprint over the horizon touches the cell (as :func:`lonplan.grid.mixture_occupancy`), and
bin b's layer the share whose footprint swept from the step nearest ``t_b`` to the step
nearest ``t_b+1`` does (:func:`lonplan.grid.swept_footprint_share_by_span`: both from one
rasterization). Footprints are swept every ``MC_STEP_S`` = 0.5 s (the steps nearest to
multiples of it and to the bin edges), not at every step of the mixture: the hull of two
footprints 0.5 s apart covers the motion between them up to a sliver on tight curves
(7 cm at 8 m/s and 0.3 rad/s).

A mixture whose covariances are all zero (constant velocity with ``sigma_growth_mps = 0``,
the recorded truth, held actors) has no spread to sample: each mode is swept once and
weighted by its probability, the limit the Monte Carlo share tends to.

Actors the chosen predictor leaves out: static objects (``ActorKind.STATIC``: cones,
barriers, parked-object boxes) stay where they are (served by ``"static"``: the open-loop
UKF would spread a box that never moves over tens of metres); the others go to the UKF
(:class:`UKFPredictor`), and those it cannot filter (fewer than ``min_history_steps``
observations) to constant velocity (in a scene of a single step, where neither baseline has
a step to predict at, the current velocity is held at 0.1 s steps with zero covariance).
``served_by`` says which predictor served each actor.

Trajectories (``CostMap.trajectories``): for path occupancy the timed most likely paths
(with their early and late profiles); for mixtures one :class:`TimedTrajectory` per mode:
the mode's mean at 0.1 s steps (linear interpolation, the current pose at t = 0), with the
mode probability, headings along the motion (kept while slower than 0.5 m/s), and early /
late profiles placed ``+- 1 sigma`` along the mean path, sigma being the standard deviation
of the mode's covariance along the direction of motion (the late one never moves back).
These mixture profiles are for consumers; the mixture layers come from Monte Carlo.

Speed. Each actor's layers are computed on a window of the big grid (the cells its cells,
samples or footprints can touch, plus one cell; for path occupancy one window for the lane
cells and one for the timed paths) and multiplied into the product there; the
rasterizers are vectorized over polygons and samples (no loop over cells or samples). The
window's cells are the big grid's cells, so the result equals per-actor rasterization on
the whole grid (checked in the tests).

Off-road. Lanes are rasterized as the convex hulls of the quads between consecutive
stations of their boundaries, drivable areas (AV2) as their constrained Delaunay triangles;
a cell is on the road when its centre lies in one of them (closed sets, a tolerance of
1e-9 cell), by a vectorized point-in-convex-polygon test solved per row as runs of cells.

Sampling (:meth:`CostMap.sample`): bilinear between cell centres; outside the grid a layer is
extended by its fill value (0 for occupancy, 1 for off-road), so that values blend towards
it from the last cell centres to half a cell outside the border, and read it farther out.

Shapes: H x W grid cells, B time bins, N points or Monte Carlo samples, T timesteps, M modes,
Q poses per bin. World frame, metres, seconds after ``t_index``.
"""

from __future__ import annotations

import dataclasses
import math
import weakref
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from lonplan.config import REACH_LEVELS_DEFAULT, TIMING_DEFAULT, UKF_DEFAULT, ReachLevels
from lonplan.errors import ConfigError, SceneError
from lonplan.geometry import FloatArray, box_corners
from lonplan.grid import (
    MIN_SPEED_MPS,
    TOLERANCE_CELLS,
    GridSpec,
    convex_hull_rings,
    path_occupancy_grid,
    rasterize_convex,
    sample_trajectories,
    swept_footprint_grid,
    swept_footprint_share_by_span,
)
from lonplan.map.lane_map import LaneMap
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.predictors.registry import (
    ConstantVelocityPredictor,
    LONPredictor,
    Prediction,
    Predictor,
    UKFPredictor,
    as_predictor,
)
from lonplan.scene import ActorKind, Scene
from lonplan.search import most_likely_paths
from lonplan.timing import TimedTrajectory

BoolArray = npt.NDArray[np.bool_]

SIZE_M = 200.0
"""Default side of the cost map's square grid."""
RESOLUTION_M = 0.5
"""Default cell side."""
TIME_BIN_S = 1.0
"""Default width of the time bins."""
MC_SAMPLES = 200
"""Default number of Monte Carlo samples per mixture (the paper's evaluation uses 1000)."""
K_PATHS = 3
"""Default number of most likely paths timed per path-occupancy actor."""
TRAJECTORY_DT_S = 0.1
"""Step of the trajectories built from mixture modes."""
MC_STEP_S = 0.5
"""Monte Carlo footprints are swept every this many seconds (and at the bin edges); the hull
of two footprints 0.5 s apart covers the sweep between them up to slivers on curves."""
POSE_SPACING_M = 1.0
"""Largest arc-length spacing of the footprints swept along a timed path within a bin."""

LAYERS = ("occupancy", "occupancy_by_time", "offroad")
"""Layer names of :class:`CostMap`."""
_FILL = {"occupancy": 0.0, "occupancy_by_time": 0.0, "offroad": 1.0}
_TIME_EPS_S = 1e-9


# --- the result ---------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CostMap:
    """Predicted occupancy of the actors around the SDV, and off-road cells, on one grid.

    Attributes:
        spec: the grid (world aligned, centred on the SDV by default).
        occupancy: (H, W) probability that some actor but the SDV occupies the cell within
            the horizon.
        time_edges_s: (B+1,) edges of the time bins, 0 to the horizon, seconds after
            ``t_index``.
        occupancy_by_time: (B, H, W) the same within each bin ``[t_b, t_b+1]``.
        offroad: (H, W) True where the cell's centre is on no lane and no drivable area.
        trajectories: actor id -> its timed trajectories, most probable first (timed most
            likely paths for path occupancy; one per mode for mixtures).
        served_by: actor id -> name of the predictor whose prediction made its layers.
        sdv_id: the SDV's track id (not in any layer).
        t_index: the step predicted from.
        horizon_s: the horizon.
        predictor: name of the predictor asked first.
        sdv_xy_m: (2,) the SDV's position at ``t_index`` (None where not known).
    """

    spec: GridSpec
    occupancy: FloatArray = field(repr=False)
    time_edges_s: FloatArray = field(repr=False)
    occupancy_by_time: FloatArray = field(repr=False)
    offroad: BoolArray = field(repr=False)
    trajectories: Mapping[str, tuple[TimedTrajectory, ...]] = field(repr=False)
    served_by: Mapping[str, str] = field(repr=False)
    sdv_id: str
    t_index: int
    horizon_s: float
    predictor: str
    sdv_xy_m: FloatArray | None = None

    def __post_init__(self) -> None:
        shape = self.spec.shape
        edges = np.asarray(self.time_edges_s, dtype=np.float64)
        if edges.ndim != 1 or len(edges) < 2 or (np.diff(edges) <= 0).any():
            raise ValueError(
                f"CostMap.time_edges_s must be (B+1,) increasing with B >= 1, got {edges}"
            )
        b = len(edges) - 1
        for name, want in (
            ("occupancy", shape),
            ("occupancy_by_time", (b, *shape)),
            ("offroad", shape),
        ):
            got = np.shape(getattr(self, name))
            if got != want:
                raise ValueError(f"CostMap.{name} must have shape {want}, got {got}")
        for name in ("occupancy", "occupancy_by_time"):
            p = getattr(self, name)
            if not np.isfinite(p).all() or (p < 0).any() or (p > 1).any():
                raise ValueError(f"CostMap.{name} must hold finite probabilities in [0, 1]")
        if np.asarray(self.offroad).dtype != np.bool_:
            raise ValueError(f"CostMap.offroad must be bool, got {np.asarray(self.offroad).dtype}")
        object.__setattr__(self, "time_edges_s", edges)

    @property
    def num_bins(self) -> int:
        """B, the number of time bins."""
        return len(self.time_edges_s) - 1

    def time_bin(self, time_s: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Index of the bin holding each time (bins are [t_b, t_b+1); the horizon is in the last).

        Raises:
            ValueError: a time is not finite or outside [0, horizon].
        """
        t = np.asarray(time_s, dtype=np.float64)
        edges = self.time_edges_s
        if not np.isfinite(t).all() or (t < -_TIME_EPS_S).any() or (t > edges[-1] + 1e-6).any():
            raise ValueError(f"times must be within [0, {edges[-1]}] s, got {t}")
        out = np.searchsorted(edges, t, side="right") - 1
        return np.clip(out, 0, self.num_bins - 1).astype(np.int64)

    def layer(self, name: str = "occupancy") -> FloatArray:
        """A layer as float64: (H, W), or (B, H, W) for ``"occupancy_by_time"``."""
        if name not in LAYERS:
            raise ConfigError(f"unknown cost map layer {name!r}; choose from {list(LAYERS)}")
        return np.asarray(getattr(self, name), dtype=np.float64)

    def sample(
        self,
        points_m: npt.ArrayLike,
        layer: str = "occupancy",
        time_s: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """Bilinear interpolation of a layer at world points, between cell centres.

        Outside the grid the layer reads its fill value (0 for occupancy, 1 for off-road).

        Args:
            points_m: (N, 2) world points.
            layer: ``"occupancy"``, ``"offroad"`` (as 0.0 / 1.0) or ``"occupancy_by_time"``.
            time_s: for ``"occupancy_by_time"``: one time or (N,) times after ``t_index``;
                each point reads the bin holding its time. None reads every bin.

        Returns:
            (N,) values, or (B, N) for ``"occupancy_by_time"`` without ``time_s``.
        """
        pts = np.asarray(points_m, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.isfinite(pts).all():
            raise ValueError(f"points_m must be (N, 2) finite points, got shape {pts.shape}")
        values = self.layer(layer)
        if layer != "occupancy_by_time":
            if time_s is not None:
                raise ConfigError(f"time_s applies to 'occupancy_by_time' only, not {layer!r}")
            return _bilinear(self.spec, values[None], pts, _FILL[layer], None)[0]
        if time_s is None:
            return _bilinear(self.spec, values, pts, 0.0, None)
        bins = np.broadcast_to(self.time_bin(time_s), (len(pts),))
        return _bilinear(self.spec, values, pts, 0.0, bins)[0]

    def plot(
        self,
        ax: Any = None,
        layer: str = "occupancy",
        time_bin: int | None = None,
        show_trajectories: bool = True,
        show_offroad: bool = True,
    ) -> Any:
        """Draw a layer with matplotlib (imported here), off-road cells grey, trajectories.

        Args:
            ax: a matplotlib Axes; None makes a new figure.
            layer: the layer to draw; ``"occupancy_by_time"`` needs ``time_bin``.
            time_bin: the bin of ``"occupancy_by_time"`` to draw.
            show_trajectories: draw each actor's trajectories (alpha by probability).
            show_offroad: shade the off-road cells under an occupancy layer.

        Returns:
            The Axes.
        """
        import matplotlib.pyplot as plt
        from matplotlib.transforms import Affine2D

        if ax is None:
            _, ax = plt.subplots(figsize=(7, 7))
        values = self.layer(layer)
        title = layer
        if layer == "occupancy_by_time":
            if time_bin is None or not 0 <= time_bin < self.num_bins:
                raise ConfigError(
                    f"'occupancy_by_time' needs time_bin in [0, {self.num_bins}), got {time_bin}"
                )
            values = values[time_bin]
            lo, hi = self.time_edges_s[time_bin : time_bin + 2]
            title = f"occupancy {lo:g}-{hi:g} s"
        h, w = self.spec.shape
        res = self.spec.resolution_m
        ox, oy = self.spec.origin_xy_m
        place = Affine2D().rotate_around(ox, oy, self.spec.rotation_rad) + ax.transData
        extent = (ox, ox + w * res, oy, oy + h * res)
        if show_offroad and layer != "offroad":
            ax.imshow(
                np.where(self.offroad, 0.85, np.nan),
                origin="lower",
                extent=extent,
                cmap="gray",
                vmin=0.0,
                vmax=1.0,
                transform=place,
                interpolation="nearest",
            )
        masked = np.ma.masked_where(values <= 0, values) if layer != "offroad" else values
        image = ax.imshow(
            masked,
            origin="lower",
            extent=extent,
            cmap="Greys" if layer == "offroad" else "viridis",
            vmin=0.0,
            vmax=1.0,
            transform=place,
            interpolation="nearest",
        )
        if show_trajectories:
            for trajs in self.trajectories.values():
                for traj in trajs:
                    alpha = 0.3 + 0.7 * float(np.clip(traj.probability, 0.0, 1.0))
                    ax.plot(
                        traj.xy_m[:, 0],
                        traj.xy_m[:, 1],
                        "-",
                        color="tab:orange",
                        lw=1.0,
                        alpha=alpha,
                    )
        if self.sdv_xy_m is not None:
            ax.plot(*self.sdv_xy_m, marker="*", color="tab:red", ms=10, label=self.sdv_id)
        corners = self.spec.to_world(np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=float))
        ax.set_xlim(corners[:, 0].min(), corners[:, 0].max())
        ax.set_ylim(corners[:, 1].min(), corners[:, 1].max())
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{title} (t_index {self.t_index}, {self.predictor})")
        if layer != "offroad":
            ax.figure.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="p")
        return ax


@dataclass(frozen=True, eq=False)
class ActorLayers:
    """One actor's layers on a grid (before combination with the other actors).

    Attributes:
        occupancy: (H, W) probability within the horizon.
        occupancy_by_time: (B, H, W) probability within each time bin.
        trajectories: the actor's timed trajectories, most probable first.
    """

    occupancy: FloatArray = field(repr=False)
    occupancy_by_time: FloatArray = field(repr=False)
    trajectories: tuple[TimedTrajectory, ...] = field(repr=False)


# --- the public functions -----------------------------------------------------------------------


def costmap(
    scene: Scene,
    t_index: int | None = None,
    horizon_s: float = 9.0,
    predictor: str | Predictor | None = None,
    spec: GridSpec | None = None,
    k_paths: int = K_PATHS,
    time_bin_s: float = TIME_BIN_S,
    mc_samples: int = MC_SAMPLES,
    seed: int = 0,
    reach_levels: ReachLevels = REACH_LEVELS_DEFAULT,
) -> CostMap:
    """The cost map around the SDV at one step (see the module docstring for the layers).

    Args:
        scene: a scene with an SDV.
        t_index: the current step (negative counts from the end); None: the SDV's last
            observed step (in closed loop, now).
        horizon_s: prediction horizon; with LON, one of the model's horizons (3, 6, 9 s).
        predictor: None (LON with the shipped model), a name (``"lon"``, ``"mtp"``,
            ``"ukf"``, ``"cv"``, ``"truth"``) or a :class:`Predictor`.
        spec: the grid; None: 200 m x 200 m of 0.5 m cells, world aligned, centred on the SDV.
        k_paths: most likely paths timed per path-occupancy actor.
        time_bin_s: width of the time bins (the last one ends at the horizon).
        mc_samples: Monte Carlo samples per trajectory mixture.
        seed: seeds every actor's Monte Carlo generator (with the actor id).
        reach_levels: where the most likely paths' reaches are read
            (:func:`lonplan.search.most_likely_paths`).

    Returns:
        The :class:`CostMap`.

    Raises:
        SceneError: the scene has no SDV, ``t_index`` is out of range, or the SDV is not
            observed at ``t_index``.
        ConfigError: a bad horizon, bin width, sample count, k or predictor name.
    """
    if scene.sdv_id is None:
        raise SceneError(
            f"scene {scene.scene_id!r} has no SDV (sdv_id is None): a cost map is centred on it"
        )
    sdv = scene.track(scene.sdv_id)
    if t_index is None:
        t = int(sdv.valid_indices()[-1])
    else:
        t = scene.check_t_index(t_index)
    if not sdv.valid[t]:
        raise SceneError(
            f"scene {scene.scene_id!r}: the SDV {scene.sdv_id!r} is not observed at t_index {t}"
        )
    edges = _time_edges(horizon_s, time_bin_s)
    _check_counts(k_paths, mc_samples)
    if spec is None:
        spec = GridSpec.world_aligned(sdv.xy_m[t], SIZE_M, RESOLUTION_M)
    first = LONPredictor() if predictor is None else as_predictor(predictor)
    ids = [a for a, track in scene.tracks.items() if a != scene.sdv_id and track.valid[t]]
    predictions, served_by = _predict(scene, t, ids, horizon_s, first)

    free = np.ones(spec.shape)
    free_by_time = np.ones((len(edges) - 1, *spec.shape))
    trajectories: dict[str, tuple[TimedTrajectory, ...]] = {}
    for actor_id in ids:
        geom = _geometry(
            predictions[actor_id], edges, k_paths, mc_samples, _rng(seed, actor_id), reach_levels,
            scene.tracks[actor_id].kind,
        )  # fmt: skip
        trajectories[actor_id] = geom.trajectories
        if geom.occupancy is None:  # a mixture: both layers from one pass on one window
            window = _window(spec, geom.lo_m, geom.hi_m)
            if window is not None:
                sub, rows, cols = window
                occ, by_time = _mixture_layers(geom, sub)
                free[rows, cols] *= 1.0 - occ
                free_by_time[:, rows, cols] *= 1.0 - by_time
            continue
        window = _window(spec, geom.lo_m, geom.hi_m)  # the lane cells and the footprint
        if window is not None:
            sub, rows, cols = window
            free[rows, cols] *= 1.0 - _path_occupancy(geom, sub)
        window = _window(spec, geom.time_lo_m, geom.time_hi_m)  # the timed paths' footprints
        if window is not None and geom.weights is not None and len(geom.weights):
            sub, rows, cols = window
            free_by_time[:, rows, cols] *= 1.0 - _path_by_time(geom, sub)
    return CostMap(
        spec=spec,
        occupancy=np.clip(1.0 - free, 0.0, 1.0),
        time_edges_s=edges,
        occupancy_by_time=np.clip(1.0 - free_by_time, 0.0, 1.0),
        offroad=offroad_mask(spec, scene.map),
        trajectories=trajectories,
        served_by=served_by,
        sdv_id=scene.sdv_id,
        t_index=t,
        horizon_s=float(horizon_s),
        predictor=first.name,
        sdv_xy_m=sdv.xy_m[t].copy(),
    )


def actor_layers(
    spec: GridSpec,
    prediction: Prediction,
    horizon_s: float = 9.0,
    k_paths: int = K_PATHS,
    time_bin_s: float = TIME_BIN_S,
    mc_samples: int = MC_SAMPLES,
    seed: int = 0,
    reach_levels: ReachLevels = REACH_LEVELS_DEFAULT,
    kind: ActorKind | str = ActorKind.VEHICLE,
) -> ActorLayers:
    """One actor's layers on a whole grid, as :func:`costmap` computes them on its window.

    Same arguments as :func:`costmap` (``seed`` with the prediction's actor id seeds the Monte
    Carlo generator as there), so that ``1 - prod(1 - p)`` of these over the actors is the
    cost map; ``kind``: the actor's (a mixture's early profiles keep to its top speed).
    """
    edges = _time_edges(horizon_s, time_bin_s)
    _check_counts(k_paths, mc_samples)
    rng = _rng(seed, prediction.actor_id)
    geom = _geometry(prediction, edges, k_paths, mc_samples, rng, reach_levels, kind)
    occ, by_time = _rasterize(geom, spec)
    return ActorLayers(occ, by_time, geom.trajectories)


def offroad_mask(spec: GridSpec, lane_map: LaneMap) -> BoolArray:
    """(H, W) True where a cell's centre lies on no lane and in no drivable area of the map."""
    h, w = spec.shape
    corners = spec.to_world(np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=np.float64))
    rings = _road_rings(lane_map, shapely.box(*corners.min(0), *corners.max(0)))
    return ~_fill_centres(spec, rings)


# --- predictions --------------------------------------------------------------------------------


def _predict(
    scene: Scene, t: int, ids: list[str], horizon_s: float, first: Predictor
) -> tuple[dict[str, Prediction], dict[str, str]]:
    """Every actor's prediction: the first predictor, then the UKF, then constant velocity."""
    predictions: dict[str, Prediction] = {}
    served_by: dict[str, str] = {}
    chain: list[Predictor] = [first]
    if scene.num_steps > 1:  # the baselines step at the scene's rate
        if first.name != "ukf":
            # The default noise: the tuned one (UKF_TUNED, fitted to SUMO vehicles) would
            # spread walking pedestrians and cyclists over the whole map.
            chain.append(UKFPredictor(UKF_DEFAULT))
        if first.name != "cv":
            chain.append(ConstantVelocityPredictor())
    for i, pred in enumerate(chain):
        missing = [a for a in ids if a not in predictions]
        if not missing:
            break
        for actor_id, p in pred.predict_all(scene, t, missing, horizon_s).items():
            if actor_id in missing:
                predictions[actor_id] = p
                served_by[actor_id] = pred.name
        if i == 0:  # static objects the chosen predictor leaves out stay where they are
            for actor_id in missing:
                if actor_id not in predictions and scene.track(actor_id).kind is ActorKind.STATIC:
                    predictions[actor_id] = _held(scene, actor_id, t, horizon_s, moving=False)
                    served_by[actor_id] = "static"
    for actor_id in ids:  # only in a single-step scene: its current velocity, held
        if actor_id not in predictions:
            predictions[actor_id] = _held(scene, actor_id, t, horizon_s, moving=True)
            served_by[actor_id] = "cv"
    return predictions, served_by


def _held(scene: Scene, actor_id: str, t: int, horizon_s: float, moving: bool) -> TrajectoryMixture:
    """A zero-covariance mixture at ``TRAJECTORY_DT_S`` steps: the current velocity or none."""
    track = scene.track(actor_id)
    n = max(1, round(horizon_s / TRAJECTORY_DT_S))
    times = np.arange(1, n + 1, dtype=np.float64) * TRAJECTORY_DT_S
    xy = track.xy_m[t]
    velocity = track.velocity_mps[t] if moving else np.zeros(2)
    return TrajectoryMixture(
        actor_id=actor_id,
        t_index=t,
        times_s=times,
        mean_m=(xy + times[:, None] * velocity)[None],
        cov_m2=np.zeros((1, n, 2, 2)),
        mode_prob=np.ones(1),
        start_xy_m=xy.copy(),
        start_heading_rad=float(track.heading_rad[t]),
        length_m=track.length_m,
        width_m=track.width_m,
    )


def _rng(seed: int, actor_id: str) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(actor_id.encode())])


def _time_edges(horizon_s: float, time_bin_s: float) -> FloatArray:
    if not (math.isfinite(horizon_s) and horizon_s > 0):
        raise ConfigError(f"horizon_s must be > 0, got {horizon_s}")
    if not (math.isfinite(time_bin_s) and time_bin_s > 0):
        raise ConfigError(f"time_bin_s must be > 0, got {time_bin_s}")
    n = max(1, math.ceil(horizon_s / time_bin_s - 1e-9))
    return np.minimum(np.arange(n + 1) * time_bin_s, horizon_s)


def _check_counts(k_paths: int, mc_samples: int) -> None:
    if int(k_paths) != k_paths or k_paths < 1:
        raise ConfigError(f"k_paths must be a positive integer, got {k_paths}")
    if int(mc_samples) != mc_samples or mc_samples < 1:
        raise ConfigError(f"mc_samples must be a positive integer, got {mc_samples}")


# --- per-actor geometry -------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Geometry:
    """What one actor puts on the grid, before rasterization, and its bounding box.

    Path occupancy: ``occupancy`` (the prediction), ``box_m`` (4, 2) current footprint,
    ``bin_centers_m`` (J B, Q, 2) / ``bin_headings_rad`` (J B, Q) the footprints swept in each
    bin by each of J paths, ``weights`` (J,). Mixtures: ``centers_m`` (N, T+1, 2),
    ``headings_rad`` (N, T'+1) samples at the swept steps, ``bin_edges`` (B+1,) the step
    nearest to each bin edge, and ``sample_weights`` (N,) (None: 1/N each; deterministic
    mixtures have one trajectory per mode, weighted by its probability).
    """

    lo_m: FloatArray
    hi_m: FloatArray
    time_lo_m: FloatArray
    time_hi_m: FloatArray
    length_m: float
    width_m: float
    num_bins: int
    trajectories: tuple[TimedTrajectory, ...]
    occupancy: PathOccupancy | None = None
    box_m: FloatArray | None = None
    bin_centers_m: FloatArray | None = None
    bin_headings_rad: FloatArray | None = None
    weights: FloatArray | None = None
    centers_m: FloatArray | None = None
    headings_rad: FloatArray | None = None
    bin_edges: npt.NDArray[np.int64] | None = None
    sample_weights: FloatArray | None = None


def _geometry(
    prediction: Prediction,
    edges: FloatArray,
    k_paths: int,
    mc_samples: int,
    rng: np.random.Generator,
    reach_levels: ReachLevels,
    kind: ActorKind | str,
) -> _Geometry:
    if isinstance(prediction, PathOccupancy):
        return _path_geometry(prediction, edges, k_paths, reach_levels)
    if isinstance(prediction, TrajectoryMixture):
        top_speed = TIMING_DEFAULT.limits_for(kind).max_speed_mps
        return _mixture_geometry(prediction, edges, mc_samples, rng, top_speed)
    raise ConfigError(
        f"a predictor returned {type(prediction).__name__}; expected PathOccupancy or "
        "TrajectoryMixture"
    )


def _path_geometry(
    occ: PathOccupancy, edges: FloatArray, k_paths: int, reach_levels: ReachLevels
) -> _Geometry:
    state = occ.state
    if state is None:
        raise ConfigError(
            f"PathOccupancy of actor {occ.actor_id!r} has no state (current pose and size): "
            "predict it with lonplan.models.inference.predict_all"
        )
    length, width = float(state.length_m), float(state.width_m)
    box = box_corners(
        np.asarray(state.xy_m, dtype=np.float64)[None],
        np.array([state.heading_rad]),
        length,
        width,
    )[0]
    horizon = float(edges[-1])
    paths = most_likely_paths(occ, k_paths, reach_levels)
    trajs = tuple(path.timed(horizon) for path in paths)
    b = len(edges) - 1
    points = [box]
    valid = occ.cell_valid & (occ.p > 0)
    if valid.any():
        for i, path in enumerate(occ.paths):
            if valid[i].any():
                points.append(path.cell_vertices_m[valid[i]].reshape(-1, 2))
    if trajs:
        poses = [_bin_poses(tr, edges) for tr in trajs]
        q = max(c.shape[1] for c, _ in poses)
        centers = np.concatenate([_pad_poses(c, q) for c, _ in poses])  # (J B, Q, 2)
        headings = np.concatenate([_pad_poses(h, q) for _, h in poses])
        weights = np.array([tr.probability for tr in trajs], dtype=np.float64)
        swept = _grow(centers.reshape(-1, 2), length, width)
    else:
        centers, headings, weights = np.zeros((0, 1, 2)), np.zeros((0, 1)), np.zeros(0)
        swept = box
    allp = np.concatenate(points)
    return _Geometry(
        lo_m=allp.min(0),
        hi_m=allp.max(0),
        time_lo_m=swept.min(0),
        time_hi_m=swept.max(0),
        length_m=length,
        width_m=width,
        num_bins=b,
        trajectories=trajs,
        occupancy=occ,
        box_m=box,
        bin_centers_m=centers,
        bin_headings_rad=headings,
        weights=weights,
    )


def _grow(centers: FloatArray, length_m: float, width_m: float) -> FloatArray:
    """Corners of the axis-aligned boxes that hold a footprint at any heading around points."""
    r = 0.5 * math.hypot(length_m, width_m)
    return np.concatenate([centers - r, centers + r])


def _pad_poses(x: FloatArray, q: int) -> FloatArray:
    """Pad (B, Q', ...) to (B, q, ...) by repeating the last pose (a repeat adds no area)."""
    if x.shape[1] == q:
        return x
    pad = np.repeat(x[:, -1:], q - x.shape[1], axis=1)
    return np.concatenate([x, pad], axis=1)


def _bin_poses(traj: TimedTrajectory, edges: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Footprint poses swept along a timed path in each bin: (B, Q, 2) centres, (B, Q) headings.

    Bin b spans the stations from the late profile's at ``t_b`` to the early profile's at
    ``t_b+1`` (widened by the nominal profile's), at most ``POSE_SPACING_M`` apart. The
    three profiles follow one centreline, so their (station, pose) samples, merged and sorted
    by station, give the pose at any station they reach.
    """
    nominal = traj
    early = traj.early if traj.early is not None else traj
    late = traj.late if traj.late is not None else traj
    parts = [p for p in (nominal, traj.early, traj.late) if p is not None]
    s = np.concatenate([p.s_m for p in parts])
    xy = np.concatenate([p.xy_m for p in parts])
    hd = np.concatenate([p.heading_rad for p in parts])
    order = np.argsort(s, kind="stable")
    s, xy, hd = s[order], xy[order], np.unwrap(hd[order])
    t0, t1 = edges[:-1], edges[1:]
    s_lo = np.minimum(np.interp(t0, late.t_s, late.s_m), np.interp(t0, nominal.t_s, nominal.s_m))
    s_hi = np.maximum(np.interp(t1, early.t_s, early.s_m), np.interp(t1, nominal.t_s, nominal.s_m))
    s_hi = np.maximum(s_hi, s_lo)
    q = max(2, int(np.ceil((s_hi - s_lo).max() / POSE_SPACING_M - 1e-9)) + 1)
    st = s_lo[:, None] + (s_hi - s_lo)[:, None] * np.linspace(0.0, 1.0, q)[None]
    centers = np.stack([np.interp(st, s, xy[:, 0]), np.interp(st, s, xy[:, 1])], axis=-1)
    return centers, np.interp(st, s, hd)


def _mixture_geometry(
    mix: TrajectoryMixture,
    edges: FloatArray,
    mc_samples: int,
    rng: np.random.Generator,
    max_speed_mps: float,
) -> _Geometry:
    horizon = float(edges[-1])
    weights = None
    if np.any(mix.cov_m2):
        centers, headings = sample_trajectories(mix, horizon, mc_samples, rng)
    else:  # deterministic modes: each mode once, weighted by its probability (exact)
        modes = [
            sample_trajectories(_one_mode(mix, m), horizon, 1, rng) for m in range(mix.num_modes)
        ]
        centers = np.concatenate([c for c, _ in modes])
        headings = np.concatenate([h for _, h in modes])
        weights = np.asarray(mix.mode_prob, dtype=np.float64)
    times = np.concatenate([[0.0], mix.times_s[mix.times_s <= horizon + _TIME_EPS_S]])
    steps = _mc_steps(times, edges)
    centers, headings, times = centers[:, steps], headings[:, steps], times[steps]
    grown = _grow(centers.reshape(-1, 2), mix.length_m, mix.width_m)
    lo, hi = grown.min(0), grown.max(0)
    return _Geometry(
        lo_m=lo,
        hi_m=hi,
        time_lo_m=lo,
        time_hi_m=hi,
        length_m=mix.length_m,
        width_m=mix.width_m,
        num_bins=len(edges) - 1,
        trajectories=mode_trajectories(mix, horizon, max_speed_mps),
        centers_m=centers,
        headings_rad=headings,
        bin_edges=_nearest(times, edges),
        sample_weights=weights,
    )


def _one_mode(mix: TrajectoryMixture, m: int) -> TrajectoryMixture:
    return dataclasses.replace(
        mix,
        mean_m=mix.mean_m[m : m + 1],
        cov_m2=mix.cov_m2[m : m + 1],
        mode_prob=np.ones(1),
    )


def _nearest(times: FloatArray, marks: FloatArray) -> npt.NDArray[np.int64]:
    """Index of the time nearest to each mark (the earlier one on a tie); times increasing."""
    if len(times) == 1:
        return np.zeros(len(marks), dtype=np.int64)
    right = np.clip(np.searchsorted(times, marks), 1, len(times) - 1)
    return np.where(marks - times[right - 1] <= times[right] - marks, right - 1, right).astype(
        np.int64
    )


def _mc_steps(times: FloatArray, edges: FloatArray) -> npt.NDArray[np.int64]:
    """Steps whose footprints are swept: the nearest to every ``MC_STEP_S`` and bin edge.

    The first (current pose) and last steps are always kept.
    """
    marks = np.union1d(np.arange(0.0, times[-1] + MC_STEP_S, MC_STEP_S), edges)
    marks = marks[marks <= times[-1] + MC_STEP_S / 2]
    return np.union1d(_nearest(times, marks), [0, len(times) - 1]).astype(np.int64)


def _rasterize(geom: _Geometry, spec: GridSpec) -> tuple[FloatArray, FloatArray]:
    """(H, W) occupancy and (B, H, W) per-bin occupancy of one actor on ``spec``."""
    if geom.occupancy is None:
        return _mixture_layers(geom, spec)
    return _path_occupancy(geom, spec), _path_by_time(geom, spec)


def _path_occupancy(geom: _Geometry, spec: GridSpec) -> FloatArray:
    """(H, W): the lane cells' largest p, 1 on the current footprint."""
    assert geom.occupancy is not None and geom.box_m is not None
    occ = path_occupancy_grid(spec, geom.occupancy).p
    return np.maximum(occ, rasterize_convex(spec, geom.box_m[None], union=True), out=occ)


def _path_by_time(geom: _Geometry, spec: GridSpec) -> FloatArray:
    """(B, H, W): per bin, the sum of the probabilities of the timed paths covering a cell."""
    assert geom.weights is not None
    assert geom.bin_centers_m is not None and geom.bin_headings_rad is not None
    if not len(geom.weights):
        return np.zeros((geom.num_bins, *spec.shape))
    masks = swept_footprint_grid(
        spec, geom.bin_centers_m, geom.bin_headings_rad, geom.length_m, geom.width_m
    ).reshape(len(geom.weights), geom.num_bins, *spec.shape)
    return np.minimum(np.einsum("j,jbhw->bhw", geom.weights, masks), 1.0)


def _mixture_layers(geom: _Geometry, spec: GridSpec) -> tuple[FloatArray, FloatArray]:
    """(H, W) and (B, H, W) shares of the Monte Carlo samples, from one rasterization."""
    assert geom.centers_m is not None and geom.headings_rad is not None
    assert geom.bin_edges is not None
    c, hd, size = geom.centers_m, geom.headings_rad, (geom.length_m, geom.width_m)
    if geom.sample_weights is None:
        return swept_footprint_share_by_span(spec, c, hd, *size, geom.bin_edges)
    occ = np.zeros(spec.shape)
    by_time = np.zeros((geom.num_bins, *spec.shape))
    for n, weight in enumerate(geom.sample_weights.tolist()):  # the M <= few modes
        o, b = swept_footprint_share_by_span(
            spec, c[n : n + 1], hd[n : n + 1], *size, geom.bin_edges
        )
        occ += weight * o
        by_time += weight * b
    return np.minimum(occ, 1.0), np.minimum(by_time, 1.0)


def _window(
    spec: GridSpec, lo_m: FloatArray, hi_m: FloatArray
) -> tuple[GridSpec, slice, slice] | None:
    """The sub-grid of ``spec`` holding a world box (plus one cell), or None if it misses it."""
    box = np.array([[lo_m[0], lo_m[1]], [hi_m[0], lo_m[1]], [hi_m[0], hi_m[1]], [lo_m[0], hi_m[1]]])
    uv = spec.to_grid(box)
    h, w = spec.shape
    j0 = max(int(np.floor(uv[:, 0].min())) - 1, 0)
    j1 = min(int(np.ceil(uv[:, 0].max())) + 1, w)
    i0 = max(int(np.floor(uv[:, 1].min())) - 1, 0)
    i1 = min(int(np.ceil(uv[:, 1].max())) + 1, h)
    if j0 >= j1 or i0 >= i1:
        return None
    origin = spec.to_world(np.array([j0, i0], dtype=np.float64))
    sub = GridSpec(
        (i1 - i0, j1 - j0),
        spec.resolution_m,
        (float(origin[0]), float(origin[1])),
        spec.rotation_rad,
    )
    return sub, slice(i0, i1), slice(j0, j1)


# --- trajectories from mixture modes ------------------------------------------------------------


def mode_trajectories(
    mix: TrajectoryMixture, horizon_s: float, max_speed_mps: float = math.inf
) -> tuple[TimedTrajectory, ...]:
    """One :class:`TimedTrajectory` per mode of a mixture, most probable first.

    The mode's mean at 0.1 s steps from 0 (the current pose) to the horizon, or to the
    mixture's last time if earlier (linear interpolation); headings along the motion (kept
    while slower than 0.5 m/s); ``early`` / ``late``: the stations ``s +- sigma`` along the
    mean path (sigma: the mode's standard deviation along the direction of motion; past the
    path's end it is extended along its last heading, and the late station never decreases).
    The early profile never moves faster than ``max_speed_mps`` (the kind's top speed,
    :class:`lonplan.config.KinematicLimits`) or the mean, if that is faster: a UKF's sigma
    grows by metres a second, and a pedestrian's early profile ran at 8 m/s (AV2 log
    adcf7d18, where it held the planner at rest).
    """
    keep = mix.times_s <= horizon_s + _TIME_EPS_S
    times = np.concatenate([[0.0], mix.times_s[keep]])
    end = min(float(horizon_s), float(times[-1]))
    n = max(1, round(end / TRAJECTORY_DT_S))
    t_s = np.linspace(0.0, n * TRAJECTORY_DT_S, n + 1)
    order = np.argsort(-np.asarray(mix.mode_prob), kind="stable")
    out = []
    start = np.asarray(mix.start_xy_m, dtype=np.float64)
    for m in order.tolist():
        mean = np.concatenate([start[None], mix.mean_m[m, keep]])
        cov = np.concatenate([np.zeros((1, 2, 2)), mix.cov_m2[m, keep]])
        xy = np.stack([np.interp(t_s, times, mean[:, d]) for d in (0, 1)], axis=1)
        c = np.stack(
            [np.interp(t_s, times, cov[:, i, j]) for i in (0, 1) for j in (0, 1)], axis=1
        ).reshape(-1, 2, 2)
        heading = _motion_heading(xy, t_s, float(mix.start_heading_rad))
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        f = np.stack([np.cos(heading), np.sin(heading)], axis=1)
        sigma = np.sqrt(np.maximum(np.einsum("ti,tij,tj->t", f, c, f), 0.0))
        s_early = _speed_capped(s, np.maximum.accumulate(s + sigma), t_s, max_speed_mps)
        s_late = np.maximum.accumulate(np.maximum(s - sigma, 0.0))
        nominal = _timed(mix, float(mix.mode_prob[m]), t_s, s, xy, heading)
        early = _timed(mix, float(mix.mode_prob[m]), t_s, s_early, *_along(s, xy, heading, s_early))
        late = _timed(mix, float(mix.mode_prob[m]), t_s, s_late, *_along(s, xy, heading, s_late))
        out.append(_with_profiles(nominal, early, late))
    return tuple(out)


def _speed_capped(
    s_m: FloatArray, s_early_m: FloatArray, t_s: FloatArray, max_speed_mps: float
) -> FloatArray:
    """(T,) early stations whose speed stays within max(max_speed, the mean's speed)."""
    if len(t_s) < 2 or not math.isfinite(max_speed_mps):
        return s_early_m
    dt = np.diff(t_s)
    steps = np.minimum(np.diff(s_early_m), np.maximum(max_speed_mps * dt, np.diff(s_m)))
    capped = s_early_m[0] + np.concatenate([[0.0], np.cumsum(steps)])
    return np.maximum(s_m, capped)


def _motion_heading(xy: FloatArray, t_s: FloatArray, start_heading_rad: float) -> FloatArray:
    d = np.diff(xy, axis=0)
    moving = np.hypot(d[:, 0], d[:, 1]) >= MIN_SPEED_MPS * np.diff(t_s)
    step = np.arctan2(d[:, 1], d[:, 0])
    last = np.maximum.accumulate(np.where(moving, np.arange(len(d)), -1))
    filled = np.where(last >= 0, step[np.maximum(last, 0)], start_heading_rad)
    return np.concatenate([[start_heading_rad], filled])


def _along(
    s: FloatArray, xy: FloatArray, heading: FloatArray, s_query: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Poses at stations along a polyline (stations s), extended past its end on a line."""
    uniq, idx = np.unique(s, return_index=True)
    px, py, ph = xy[idx, 0], xy[idx, 1], np.unwrap(heading)[idx]
    q = np.minimum(s_query, uniq[-1])
    out_xy = np.stack([np.interp(q, uniq, px), np.interp(q, uniq, py)], axis=1)
    extra = np.maximum(s_query - uniq[-1], 0.0)
    out_xy += extra[:, None] * np.array([np.cos(heading[-1]), np.sin(heading[-1])])
    return out_xy, np.interp(q, uniq, ph)


def _timed(
    mix: TrajectoryMixture,
    probability: float,
    t_s: FloatArray,
    s_m: FloatArray,
    xy_m: FloatArray,
    heading_rad: FloatArray,
) -> TimedTrajectory:
    if len(t_s) > 1:
        v = np.gradient(s_m, t_s)
        a = np.gradient(v, t_s)
    else:
        v = a = np.zeros(1)
    return TimedTrajectory(
        actor_id=mix.actor_id,
        probability=probability,
        t_s=t_s,
        s_m=s_m,
        xy_m=xy_m,
        heading_rad=heading_rad,
        v_mps=v,
        a_mps2=a,
        length_m=mix.length_m,
        width_m=mix.width_m,
    )


def _with_profiles(
    nominal: TimedTrajectory, early: TimedTrajectory, late: TimedTrajectory
) -> TimedTrajectory:
    return dataclasses.replace(nominal, early=early, late=late)


# --- off-road -----------------------------------------------------------------------------------


_ROAD_CACHE: weakref.WeakKeyDictionary[LaneMap, tuple[FloatArray, FloatArray]] = (
    weakref.WeakKeyDictionary()
)


def _map_rings(lane_map: LaneMap) -> tuple[FloatArray, FloatArray]:
    """All the map's road pieces (R, 4, 2) as convex rings, and their boxes (R, 4).

    Computed once per map (the map is immutable): lane quads, then drivable-area triangles.
    """
    cached = _ROAD_CACHE.get(lane_map)
    if cached is not None:
        return cached
    quads = []
    for lane in lane_map.lanes.values():
        left, right = lane.stations_left_m, lane.stations_right_m
        if len(left) >= 2:
            quads.append(np.stack([left[:-1], left[1:], right[1:], right[:-1]], axis=1))
    rings = [convex_hull_rings(np.concatenate(quads))] if quads else []
    areas = [a for a in lane_map.drivable_areas if not a.is_empty]
    if areas:
        tris = shapely.get_parts(shapely.constrained_delaunay_triangles(np.array(areas)))
        tris = tris[~shapely.is_empty(tris)]
        if len(tris):
            coords = shapely.get_coordinates(shapely.get_exterior_ring(tris)).reshape(-1, 4, 2)
            rings.append(coords)
    all_rings = np.concatenate(rings) if rings else np.zeros((0, 4, 2))
    boxes = np.concatenate([all_rings.min(1), all_rings.max(1)], axis=1)
    _ROAD_CACHE[lane_map] = (all_rings, boxes)
    return all_rings, boxes


def _road_rings(lane_map: LaneMap, area: shapely.Polygon) -> FloatArray:
    rings, boxes = _map_rings(lane_map)
    x0, y0, x1, y1 = area.bounds
    near = (boxes[:, 2] >= x0) & (boxes[:, 0] <= x1) & (boxes[:, 3] >= y0) & (boxes[:, 1] <= y1)
    return rings[near]


def _fill_centres(spec: GridSpec, rings_m: FloatArray) -> BoolArray:
    """(H, W) True where a cell's centre lies in one of the convex rings (N, V, 2).

    For each ring edge with normal n, the centre c is inside when ``pmin <= n . c <= pmax``,
    [pmin, pmax] being the ring's extent along n; per row of centres that is an interval of
    u per edge, and their intersection a run of columns. Loops over row offsets only.
    """
    h, w = spec.shape
    out = np.zeros((h, w + 1), dtype=np.int64)
    if len(rings_m) == 0:
        return out[:, :w] > 0
    g = spec.to_grid(rings_m)
    u, v = g[..., 0], g[..., 1]
    eps = TOLERANCE_CELLS
    umin, umax, vmin, vmax = u.min(1), u.max(1), v.min(1), v.max(1)
    r0 = np.maximum(np.ceil(vmin - 0.5 - eps), 0).astype(np.int64)
    r1 = np.minimum(np.floor(vmax - 0.5 + eps), h - 1).astype(np.int64)
    keep = (r1 >= r0) & (umax >= 0.5 - eps) & (umin <= w - 0.5 + eps)
    u, v, umin, umax, r0, r1 = u[keep], v[keep], umin[keep], umax[keep], r0[keep], r1[keep]
    nu = np.roll(v, -1, axis=1) - v  # (N, V) edge normals
    nv = u - np.roll(u, -1, axis=1)
    proj = nu[:, :, None] * u[:, None, :] + nv[:, :, None] * v[:, None, :]  # (N, V, V)
    norm = np.abs(nu) + np.abs(nv)
    pmin = proj.min(2) - eps * norm
    pmax = proj.max(2) + eps * norm
    usable = np.abs(nu) > 1e-12 * norm
    inv = np.divide(1.0, nu, out=np.zeros_like(nu), where=usable)
    rows = r1 - r0 + 1
    order = np.argsort(-rows, kind="stable")
    u_lo0, u_hi0 = np.maximum(umin, 0.0)[order], np.minimum(umax, float(w))[order]
    nu, nv, pmin, pmax, inv, usable = (x[order] for x in (nu, nv, pmin, pmax, inv, usable))
    r0, rows = r0[order], rows[order]
    active = np.searchsorted(-rows, -np.arange(int(rows[0]) if len(rows) else 0), side="left")
    run_row, run_lo, run_hi = [], [], []
    for r, m in enumerate(active.tolist()):
        vc = (r0[:m] + r + 0.5)[:, None]
        lo_b = pmin[:m] - nv[:m] * vc  # constraint lo_b <= nu u <= hi_b
        hi_b = pmax[:m] - nv[:m] * vc
        a, b = lo_b * inv[:m], hi_b * inv[:m]
        neg = nu[:m] < 0
        lo_u = np.where(usable[:m], np.where(neg, b, a), -np.inf)
        hi_u = np.where(usable[:m], np.where(neg, a, b), np.inf)
        flat_ok = (~usable[:m] & ((lo_b > 0) | (hi_b < 0))).any(axis=1)  # a row-only edge fails
        lo = np.ceil(np.maximum(lo_u.max(1), u_lo0[:m] - eps) - 0.5 - eps)
        hi = np.floor(np.minimum(hi_u.min(1), u_hi0[:m] + eps) - 0.5 + eps)
        lo, hi = np.maximum(lo, 0), np.minimum(hi, w - 1)
        ok = (lo <= hi) & ~flat_ok
        run_row.append(r0[:m][ok] + r)
        run_lo.append(lo[ok].astype(np.int64))
        run_hi.append(hi[ok].astype(np.int64))
    if run_row:
        row, lo, hi = np.concatenate(run_row), np.concatenate(run_lo), np.concatenate(run_hi)
        flat = out.reshape(-1)
        np.add.at(flat, row * (w + 1) + lo, 1)
        np.add.at(flat, row * (w + 1) + hi + 1, -1)
    return np.cumsum(out, axis=1)[:, :w] > 0


# --- sampling -----------------------------------------------------------------------------------


def _bilinear(
    spec: GridSpec,
    values: FloatArray,
    points_m: FloatArray,
    fill: float,
    layer_of_point: npt.NDArray[np.int64] | None,
) -> FloatArray:
    """Bilinear values of layers (L, H, W) at points (N, 2) between cell centres.

    Returns (L, N), or (1, N) when ``layer_of_point`` (N,) picks one layer per point.
    """
    h, w = spec.shape
    padded = np.pad(values, ((0, 0), (1, 1), (1, 1)), constant_values=fill)
    uv = spec.to_grid(points_m)
    x = np.clip(uv[:, 0] + 0.5, 0.0, w + 1.0)  # padded index of the cell centre to the left
    y = np.clip(uv[:, 1] + 0.5, 0.0, h + 1.0)
    j0 = np.minimum(np.floor(x).astype(np.int64), w)
    i0 = np.minimum(np.floor(y).astype(np.int64), h)
    fx, fy = x - j0, y - i0
    if layer_of_point is None:
        p = padded
        return (
            p[:, i0, j0] * (1 - fx) * (1 - fy)
            + p[:, i0, j0 + 1] * fx * (1 - fy)
            + p[:, i0 + 1, j0] * (1 - fx) * fy
            + p[:, i0 + 1, j0 + 1] * fx * fy
        )
    k = layer_of_point
    out = (
        padded[k, i0, j0] * (1 - fx) * (1 - fy)
        + padded[k, i0, j0 + 1] * fx * (1 - fy)
        + padded[k, i0 + 1, j0] * (1 - fx) * fy
        + padded[k, i0 + 1, j0 + 1] * fx * fy
    )
    return out[None]


__all__ = [
    "K_PATHS",
    "LAYERS",
    "MC_SAMPLES",
    "MC_STEP_S",
    "POSE_SPACING_M",
    "RESOLUTION_M",
    "SIZE_M",
    "TIME_BIN_S",
    "TRAJECTORY_DT_S",
    "ActorLayers",
    "CostMap",
    "actor_layers",
    "costmap",
    "mode_trajectories",
    "offroad_mask",
]
