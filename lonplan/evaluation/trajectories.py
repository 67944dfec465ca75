"""LON's timed most likely paths scored as trajectory forecasts, beside MTP's modes (DESIGN 8-9).

LaneOccupancyNet predicts *spatial* occupancy; :func:`lonplan.search.most_likely_paths` reads
it as branch probabilities and reaches, and :meth:`lonplan.search.ActorPath.timed` turns a
path into a trajectory (a further, heuristic model). This module measures how good that
reading is as a forecast, on the same actor-frames as the grid evaluation
(:func:`lonplan.evaluation.runner.select_actor_frames`), against the recorded future:

- **Displacement errors.** Per method up to K forecasts, most probable first: LON's K timed
  most likely paths (nominal profile, sampled at 0.1 s and interpolated at the recorded
  steps), MTP's modes sorted by mode probability, the UKF and constant velocity as one mode
  each (their mean), the recorded future itself (``"truth"``, a sanity check). ADE = mean
  distance over the recorded steps ``t + dt .. t + H``, FDE = distance at ``t + H``.
  ``minFDE@k`` = the smallest FDE among the first k forecasts and ``minADE@k`` = the ADE of
  that (endpoint-best) forecast, as in Argoverse 2; **miss** = minFDE@k > 2 m (Argoverse);
  **lateral/longitudinal miss** (Waymo Open Motion style) = no forecast among the first k
  whose final error, in the frame of the recorded heading at ``t + H``, is within the
  lateral and longitudinal thresholds (:func:`latlon_thresholds`); **brier-minFDE@k** =
  minFDE@k + (1 - p)^2, p the endpoint-best forecast's probability after normalizing the
  first k probabilities to sum 1 (Argoverse 2).
- **Branch-probability calibration** (LON). Each of the actor's most likely paths (up to
  ``calibration_paths`` of them, all leaves of probability > 0 in practice) is an event with
  a predicted probability; it *happened* when the recorded future centres
  ``t + dt .. t + H`` all lie within ``follow_tolerance_m`` of the path's valid cells. The
  pairs give a binned reliability curve, ECE and Brier score. Caveat: an actor that does not
  pass a fork within the horizon lies in the cells of every branch after it, so several
  paths "happen" at once (the events are not exclusive); ``n_followed_ge2`` counts such
  frames; the ``decided`` block repeats the calibration on the frames with at most one, and
  the ``exclusive`` block merges a frame's followed paths into one event (probabilities
  summed; LON's leaves are exclusive, and those the future cannot tell apart are one
  outcome), so that each frame's events are exclusive.
- **Running minimum.** Share of LON's actor-frames whose running minimum of p along a path
  lowered some cell (the ``running_min_changed`` of :class:`lonplan.search.BranchTree`,
  computed here the same way from the prediction, without building the tree twice).
- **Reach.** On the most probable path the actor followed: where the recorded centre is at
  ``t + H`` along the path (projection on the centerline) against the nominal reach and the
  late / early brackets (coverage = late <= truth <= early); and the share of frames whose
  recorded position lies beyond the reach read at each of :data:`REACH_CURVE_LEVELS` (were
  the probabilities given the path calibrated, it would equal the level), with the levels
  at which it is 0.5, 0.8 and 0.2 (``calibrated_levels``, for ``--reach-levels``).

Means carry 95 % scene-bootstrap intervals
(:func:`~lonplan.evaluation.metrics.scene_bootstrap`; frames 0.1 s apart are not
independent) and paired differences ``lon - other`` at the same k. All methods are compared
on the actor-frames that every method serves (``n_common``); ``n_missing`` counts, per
method, the frames it did not (LON: no candidate path or no path of probability > 0).

Files, beside (not instead of) those of ``lonplan evaluate`` in the same folder:
``DIR/trajectories_run.json`` (settings and scenes; other settings in the same folder are
refused), ``DIR/trajectory_parts/<scene>.npz`` (per scene, atomically, so that a killed run
resumes and shards share scenes), ``DIR/trajectories.json`` once every part exists.
Figures: :mod:`lonplan.viz.trajectory_plot`.

Shapes: M methods, F actor-frames, K forecasts per method, T recorded future steps, Q scored
paths, G example frames, L example lanes, S stations.
"""

from __future__ import annotations

import functools
import json
import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from lonplan.config import REACH_LEVELS_DEFAULT, ReachLevels
from lonplan.errors import ConfigError, DataFormatError, SceneError
from lonplan.evaluation.metrics import calibration, scene_bootstrap
from lonplan.evaluation.runner import (
    ActorFrame,
    EvaluationConfig,
    check_or_write_manifest,
    part_names,
    run_scene_parts,
    select_actor_frames,
)
from lonplan.io.atomic import atomic_path, write_text_atomic
from lonplan.io.sources import Source, find_sources
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.predictors.registry import Predictor, get_predictor
from lonplan.scene import Scene
from lonplan.search import most_likely_paths

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
StrArray = npt.NDArray[np.str_]

MANIFEST = "trajectories_run.json"
RESULTS = "trajectories.json"
PARTS = "trajectory_parts"
FORMAT_VERSION = 2
TIMING_DT_S = 0.1
"""Sample spacing of LON's timed paths (interpolated at the recorded steps)."""
CALIBRATION_BINS = 10
"""Equal-width bins of the branch-probability reliability curve."""
MISS_THRESHOLD_M = 2.0
"""Argoverse's miss threshold on the minimum final displacement."""
LATLON_TIMES_S = (3.0, 5.0, 8.0)
LAT_THRESHOLDS_M = (1.0, 1.8, 3.0)
LON_THRESHOLDS_M = (2.0, 3.6, 6.0)
"""Waymo Open Motion miss thresholds (lateral, longitudinal) at 3, 5 and 8 s."""
REACH_CURVE_LEVELS = np.round(np.arange(0.025, 0.976, 0.025), 3)
"""Levels at which the reach is also read to measure its calibration (the reach block)."""
_EXAMPLE_STATIONS = 60


@dataclass(frozen=True)
class TrajectoryEvalConfig:
    """Settings of one trajectory evaluation (every field changes the numbers).

    Attributes:
        horizon_s: H; errors over the recorded steps ``t + dt .. t + H``.
        methods: predictor names, in the order of the tables (``"lon"`` gets the branch
            calibration, the running-minimum and reach blocks).
        max_modes: K, forecasts scored per method (k = 1 .. K).
        calibration_paths: most likely paths per LON actor-frame in the calibration.
        frame_stride_s / max_frames_per_scene / max_sdv_distance_m / min_speed_mps /
            min_history_s: the actor-frame selection, as in
            :class:`~lonplan.evaluation.runner.EvaluationConfig`.
        miss_threshold_m: miss when minFDE > this (Argoverse: 2 m).
        follow_tolerance_m: a recorded centre this close to a path's cells is on it.
        example_frames_per_scene: actor-frames per scene kept for the example figure.
        model_path / mtp_model_path: checkpoints (None: shipped).
        reach_levels: where LON's reaches are read (:class:`~lonplan.config.ReachLevels`).
    """

    horizon_s: float = 9.0
    methods: tuple[str, ...] = ("lon", "mtp", "ukf", "cv")
    max_modes: int = 3
    calibration_paths: int = 10
    frame_stride_s: float = 1.0
    max_frames_per_scene: int | None = None
    max_sdv_distance_m: float = 50.0
    min_speed_mps: float = 0.5
    min_history_s: float = 1.0
    miss_threshold_m: float = MISS_THRESHOLD_M
    follow_tolerance_m: float = 0.5
    example_frames_per_scene: int = 1
    model_path: str | None = None
    mtp_model_path: str | None = None
    reach_levels: ReachLevels = REACH_LEVELS_DEFAULT

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", tuple(self.methods))
        for name in ("model_path", "mtp_model_path"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, str(value))
        for name in ("max_modes", "calibration_paths"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ConfigError(
                    f"TrajectoryEvalConfig.{name} must be an integer >= 1, got {value}"
                )
        for name in ("miss_threshold_m", "follow_tolerance_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"TrajectoryEvalConfig.{name} must be >= 0, got {value}")
        if self.example_frames_per_scene < 0:
            raise ConfigError(
                "TrajectoryEvalConfig.example_frames_per_scene must be >= 0, got "
                f"{self.example_frames_per_scene}"
            )
        self.selection()  # checks methods, horizon and the selection settings

    def selection(self) -> EvaluationConfig:
        """The grid evaluation's settings that select the same actor-frames."""
        return EvaluationConfig(
            horizon_s=self.horizon_s,
            methods=self.methods,
            frame_stride_s=self.frame_stride_s,
            max_frames_per_scene=self.max_frames_per_scene,
            max_sdv_distance_m=self.max_sdv_distance_m,
            min_speed_mps=self.min_speed_mps,
            min_history_s=self.min_history_s,
            model_path=self.model_path,
            mtp_model_path=self.mtp_model_path,
        )

    def to_json(self) -> dict[str, Any]:
        """JSON-ready settings."""
        out = asdict(self)
        out["methods"] = list(self.methods)
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrajectoryEvalConfig:
        """Inverse of :meth:`to_json`."""
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise DataFormatError(f"trajectory evaluation settings have unknown fields {unknown}")
        values = dict(data)
        values["methods"] = tuple(values.get("methods", cls.methods))
        if "reach_levels" in values:
            values["reach_levels"] = ReachLevels(**values["reach_levels"])
        return cls(**values)

    def predictor_kwargs(self, name: str) -> dict[str, Any]:
        """Keywords of :func:`~lonplan.predictors.registry.get_predictor` for ``name``."""
        return self.selection().predictor_kwargs(name)


# --- metric functions -----------------------------------------------------------------------------


def displacement_errors(
    pred_xy_m: npt.ArrayLike, truth_xy_m: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """ADE and FDE of M forecasts against one recorded future.

    Args:
        pred_xy_m: (M, T, 2) forecast positions at the recorded steps.
        truth_xy_m: (T, 2) recorded positions.

    Returns:
        (M,) ADE (mean distance over the T steps) and (M,) FDE (distance at the last step).
    """
    pred = np.asarray(pred_xy_m, dtype=np.float64)
    truth = np.asarray(truth_xy_m, dtype=np.float64)
    if truth.ndim != 2 or truth.shape[1] != 2 or len(truth) == 0:
        raise ValueError(f"truth_xy_m must be (T, 2) with T >= 1, got {truth.shape}")
    if pred.ndim != 3 or pred.shape[1:] != truth.shape:
        raise ValueError(f"pred_xy_m must be (M, {len(truth)}, 2), got {pred.shape}")
    dist = np.linalg.norm(pred - truth[None], axis=-1)
    return dist.mean(axis=1), dist[:, -1]


def final_error_lon_lat(
    pred_final_m: npt.ArrayLike, truth_final_m: npt.ArrayLike, heading_rad: float
) -> FloatArray:
    """(M, 2) final errors (longitudinal, lateral) in the frame of the recorded heading.

    Args:
        pred_final_m: (M, 2) forecast positions at ``t + H``.
        truth_final_m: (2,) recorded position at ``t + H``.
        heading_rad: recorded heading at ``t + H``.
    """
    d = np.asarray(pred_final_m, dtype=np.float64) - np.asarray(truth_final_m, dtype=np.float64)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], axis=-1)


def latlon_thresholds(horizon_s: float, speed_mps: npt.ArrayLike) -> FloatArray:
    """(F, 2) Waymo-style (longitudinal, lateral) miss thresholds at ``horizon_s``.

    Linear in the horizon between Waymo's anchors (3, 5, 8 s: lateral 1, 1.8, 3 m;
    longitudinal 2, 3.6, 6 m), held beyond them, and scaled by the initial speed: 0.5 below
    1.4 m/s, 1 above 11 m/s, linear in between.
    """
    v = np.atleast_1d(np.asarray(speed_mps, dtype=np.float64))
    scale = np.interp(v, [1.4, 11.0], [0.5, 1.0])
    lat = float(np.interp(horizon_s, LATLON_TIMES_S, LAT_THRESHOLDS_M))
    lon = float(np.interp(horizon_s, LATLON_TIMES_S, LON_THRESHOLDS_M))
    return np.stack([lon * scale, lat * scale], axis=-1)


@dataclass(frozen=True, eq=False)
class ForecastScores:
    """Per-actor-frame scores of one method at one k (:func:`min_at_k`).

    Attributes:
        k: forecasts considered (the first k valid ones).
        has: (F,) at least one valid forecast among the first k (else the scores are 0).
        best: (F,) index of the endpoint-best forecast (-1 where ``has`` is False).
        min_ade_m: (F,) ADE of the endpoint-best forecast.
        min_fde_m: (F,) its FDE (the minimum over the first k).
        miss: (F,) ``min_fde_m`` > the miss threshold.
        miss_latlon: (F,) no forecast within the lateral/longitudinal thresholds (False
            where no thresholds were given).
        best_probability: (F,) the endpoint-best forecast's probability, the first k
            normalized to sum 1 (uniform where they sum to 0).
        brier_min_fde_m: (F,) ``min_fde_m + (1 - best_probability)^2``.
    """

    k: int
    has: BoolArray = field(repr=False)
    best: IntArray = field(repr=False)
    min_ade_m: FloatArray = field(repr=False)
    min_fde_m: FloatArray = field(repr=False)
    miss: BoolArray = field(repr=False)
    miss_latlon: BoolArray = field(repr=False)
    best_probability: FloatArray = field(repr=False)
    brier_min_fde_m: FloatArray = field(repr=False)


def min_at_k(
    ade_m: npt.ArrayLike,
    fde_m: npt.ArrayLike,
    probability: npt.ArrayLike,
    valid: npt.ArrayLike,
    k: int,
    miss_threshold_m: float = MISS_THRESHOLD_M,
    final_lon_lat_m: npt.ArrayLike | None = None,
    thresholds_m: npt.ArrayLike | None = None,
) -> ForecastScores:
    """minADE@k, minFDE@k, miss and brier-minFDE@k of F actor-frames (module docstring).

    Args:
        ade_m: (F, K) ADE per forecast, most probable first.
        fde_m: (F, K) FDE per forecast.
        probability: (F, K) forecast probabilities.
        valid: (F, K) which forecasts exist (padded data: invalid entries are ignored).
        k: the first k valid forecasts of each frame count (forecasts are ranked, and valid
            ones come first).
        miss_threshold_m: the miss threshold on minFDE.
        final_lon_lat_m: (F, K, 2) final errors (longitudinal, lateral) for the
            lateral/longitudinal miss (None: ``miss_latlon`` is all False).
        thresholds_m: (F, 2) their thresholds (:func:`latlon_thresholds`).
    """
    ade = np.asarray(ade_m, dtype=np.float64)
    fde = np.asarray(fde_m, dtype=np.float64)
    prob = np.asarray(probability, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool)
    if not (ade.shape == fde.shape == prob.shape == ok.shape) or ade.ndim != 2:
        raise ValueError(
            f"ade, fde, probability and valid must be (F, K) alike, got {ade.shape}, "
            f"{fde.shape}, {prob.shape}, {ok.shape}"
        )
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    first = ok & (np.cumsum(ok, axis=1) <= k)
    has: BoolArray = np.asarray(first.any(axis=1), dtype=bool)
    rows = np.arange(len(ade))
    masked = np.where(first, fde, np.inf)
    best = np.where(has, masked.argmin(axis=1), -1)
    pick = np.maximum(best, 0)
    min_fde = np.where(has, fde[rows, pick], 0.0)
    min_ade = np.where(has, ade[rows, pick], 0.0)
    p = np.where(first, np.clip(prob, 0.0, None), 0.0)
    total = p.sum(axis=1)
    count = first.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        p_best = np.where(
            total > 0, p[rows, pick] / np.where(total > 0, total, 1.0), 1.0 / np.maximum(count, 1)
        )
    p_best = np.where(has, p_best, 0.0)
    miss_latlon: BoolArray = np.zeros(len(ade), dtype=bool)
    if final_lon_lat_m is not None:
        if thresholds_m is None:
            raise ValueError("final_lon_lat_m needs thresholds_m")
        err = np.abs(np.asarray(final_lon_lat_m, dtype=np.float64))
        thr = np.asarray(thresholds_m, dtype=np.float64)
        if err.shape != (*ade.shape, 2) or thr.shape != (len(ade), 2):
            raise ValueError(
                f"final_lon_lat_m must be {(*ade.shape, 2)} and thresholds_m {(len(ade), 2)}, "
                f"got {err.shape} and {thr.shape}"
            )
        hit = first & (err[..., 0] <= thr[:, None, 0]) & (err[..., 1] <= thr[:, None, 1])
        miss_latlon = np.asarray(has & ~hit.any(axis=1), dtype=bool)
    return ForecastScores(
        k=k,
        has=has,
        best=best.astype(np.int64),
        min_ade_m=min_ade,
        min_fde_m=min_fde,
        miss=has & (min_fde > miss_threshold_m),
        miss_latlon=miss_latlon,
        best_probability=p_best,
        brier_min_fde_m=np.where(has, min_fde + (1.0 - p_best) ** 2, 0.0),
    )


def path_followed(
    future_xy_m: npt.ArrayLike, cell_polygons: Sequence[Any], tolerance_m: float = 0.5
) -> bool:
    """Whether every recorded future centre lies within ``tolerance_m`` of the path's cells.

    Args:
        future_xy_m: (T, 2) recorded centres ``t + dt .. t + H``.
        cell_polygons: the path's valid cells (shapely polygons).
        tolerance_m: distance allowed outside the cells (lane-boundary noise, a centre on a
            lane line).
    """
    xy = np.asarray(future_xy_m, dtype=np.float64).reshape(-1, 2)
    polygons = [c for c in cell_polygons if c is not None and not c.is_empty]
    if not polygons:
        return False
    if len(xy) == 0:
        return True
    tree = shapely.STRtree(polygons)
    pos, _ = tree.query(shapely.points(xy), predicate="dwithin", distance=tolerance_m)
    inside = np.zeros(len(xy), dtype=bool)
    inside[pos] = True
    return bool(inside.all())


def running_min_lowered(actor: PathOccupancy) -> tuple[int, int]:
    """(unique cells the running minimum of p lowered, unique valid cells) of a prediction.

    The count of :attr:`lonplan.search.BranchTree.running_min_changed`, from the prediction
    alone (shared cells share their prefix, so their running minimum is the same on every
    path through them).
    """
    valid = actor.cell_valid
    p_rm = np.minimum.accumulate(np.where(valid, actor.p, 0.0), axis=1)
    keys = actor.cell_keys[valid]
    lowered = (actor.p - p_rm)[valid] > 1e-12
    unique = np.unique(keys)
    return len(np.unique(keys[lowered])), len(unique)


def project_arc_length(
    centerline_m: npt.ArrayLike, stations_s_m: npt.ArrayLike, point_m: npt.ArrayLike
) -> float:
    """Arc length (in the stations' coordinates) of a point's projection on a polyline."""
    line = np.asarray(centerline_m, dtype=np.float64)
    s = np.asarray(stations_s_m, dtype=np.float64)
    pt = np.asarray(point_m, dtype=np.float64)
    if len(line) == 1:
        return float(s[0])
    a, b = line[:-1], line[1:]
    d = b - a
    seg2 = np.maximum((d * d).sum(axis=1), 1e-12)
    u = np.clip(((pt - a) * d).sum(axis=1) / seg2, 0.0, 1.0)
    foot = a + u[:, None] * d
    i = int(np.argmin(((foot - pt) ** 2).sum(axis=1)))
    return float(s[i] + u[i] * (s[i + 1] - s[i]))


# --- per-actor-frame scores -----------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrajectoryScores:
    """What is kept of every scored actor-frame (a part file; aggregated by :func:`summarize`).

    Attributes:
        methods: (M,) method names.
        scene_ids / actor_ids: (F,) the actor-frames' scene and actor.
        t_index: (F,) their step.
        in_intersection: (F,) through a junction lane within the horizon.
        speed_mps: (F,) the actor's speed at t (scales the lateral/longitudinal thresholds).
        served: (M, F) the method forecast the frame.
        ade_m / fde_m: (M, F, K) per forecast (most probable first).
        final_lon_lat_m: (M, F, K, 2) final error along / across the recorded heading.
        probability: (M, F, K) forecast probabilities (LON: path probabilities).
        mode_valid: (M, F, K) which forecasts exist.
        lon_cells / lon_cells_lowered: (F,) LON's unique cells and those the running minimum
            lowered (0 where LON did not predict).
        reach_valid: (F,) LON followed-path reach measured.
        reach_rank: (F,) rank (0-based) of the most probable followed path (-1: none).
        reach_true_s_m: (F,) recorded centre at ``t + H`` along that path.
        reach_s_m / reach_late_s_m / reach_early_s_m: (F,) its nominal, late and early
            reaches (at the config's ``reach_levels``: 0.5 / 0.8 / 0.2 by default).
        reach_curve_s_m: (F, G) its reach read at each of :data:`REACH_CURVE_LEVELS` (G,).
        path_frame: (Q,) frame of each scored LON path (into this object's frames).
        path_rank: (Q,) its rank (0 = most probable).
        path_probability: (Q,) its probability.
        path_followed: (Q,) the recorded future stayed in its cells.
    """

    methods: tuple[str, ...]
    scene_ids: StrArray
    actor_ids: StrArray
    t_index: IntArray
    in_intersection: BoolArray
    speed_mps: FloatArray
    served: BoolArray
    ade_m: FloatArray
    fde_m: FloatArray
    final_lon_lat_m: FloatArray
    probability: FloatArray
    mode_valid: BoolArray
    lon_cells: IntArray
    lon_cells_lowered: IntArray
    reach_valid: BoolArray
    reach_rank: IntArray
    reach_true_s_m: FloatArray
    reach_s_m: FloatArray
    reach_late_s_m: FloatArray
    reach_early_s_m: FloatArray
    reach_curve_s_m: FloatArray
    path_frame: IntArray
    path_rank: IntArray
    path_probability: FloatArray
    path_followed: BoolArray

    def __post_init__(self) -> None:
        m, f = len(self.methods), len(self.scene_ids)
        k = np.shape(self.ade_m)[2] if np.ndim(self.ade_m) == 3 else -1
        q = len(self.path_frame)
        want: dict[str, tuple[int, ...]] = {name: (f,) for name in _PER_FRAME}
        want |= {name: (m, f, k) for name in _PER_MODE}
        want |= {name: (q,) for name in _PER_PATH}
        want["served"] = (m, f)
        want["final_lon_lat_m"] = (m, f, k, 2)
        want["reach_curve_s_m"] = (f, len(REACH_CURVE_LEVELS))
        for name, shape in want.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"TrajectoryScores.{name} must have shape {shape}, got {got}")
        if len(set(self.methods)) != m:
            raise ValueError(f"TrajectoryScores.methods must be unique, got {self.methods}")
        if q and (self.path_frame.min() < 0 or self.path_frame.max() >= f):
            raise ValueError("TrajectoryScores.path_frame must index the frames")

    @property
    def num_frames(self) -> int:
        """F."""
        return len(self.scene_ids)

    @property
    def max_modes(self) -> int:
        """K."""
        return int(self.ade_m.shape[2])

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for ``np.savez`` (no pickled objects)."""
        out = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}
        out["methods"] = np.asarray(self.methods, dtype=np.str_)
        return out

    @classmethod
    def from_arrays(cls, arrays: Any, where: str = "") -> TrajectoryScores:
        """Inverse of :meth:`to_arrays` (``arrays``: a mapping or an ``NpzFile``)."""
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in arrays]
        if missing:
            raise DataFormatError(f"{where}: trajectory scores lack {missing}")
        values: dict[str, Any] = {n: np.asarray(arrays[n]) for n in names}
        values["methods"] = tuple(str(x) for x in values["methods"].tolist())
        return cls(**values)

    @classmethod
    def concatenate(cls, parts: Sequence[TrajectoryScores]) -> TrajectoryScores:
        """All actor-frames of ``parts`` (same methods and K), in order."""
        if not parts:
            raise ValueError("concatenate needs at least one TrajectoryScores")
        first = parts[0]
        for p in parts[1:]:
            if p.methods != first.methods or p.max_modes != first.max_modes:
                raise ValueError(
                    f"cannot concatenate scores of methods {p.methods} (K {p.max_modes}) with "
                    f"{first.methods} (K {first.max_modes})"
                )
        offsets = np.cumsum([0] + [p.num_frames for p in parts[:-1]])
        values: dict[str, Any] = {"methods": first.methods}
        for name in _PER_FRAME + _PER_PATH:
            values[name] = np.concatenate([getattr(p, name) for p in parts])
        values["path_frame"] = np.concatenate(
            [p.path_frame + o for p, o in zip(parts, offsets, strict=True)]
        ).astype(np.int64)
        for name in (*_PER_MODE, "served", "final_lon_lat_m"):
            values[name] = np.concatenate([getattr(p, name) for p in parts], axis=1)
        return cls(**values)

    def select(self, index: npt.ArrayLike) -> TrajectoryScores:
        """The actor-frames at ``index`` (F',) and their paths."""
        idx = np.asarray(index, dtype=np.int64)
        values: dict[str, Any] = {"methods": self.methods}
        for name in _PER_FRAME:
            values[name] = getattr(self, name)[idx]
        for name in (*_PER_MODE, "served", "final_lon_lat_m"):
            values[name] = getattr(self, name)[:, idx]
        new_of = np.full(self.num_frames, -1, dtype=np.int64)
        new_of[idx] = np.arange(len(idx))
        keep = new_of[self.path_frame] >= 0
        for name in _PER_PATH:
            values[name] = getattr(self, name)[keep]
        values["path_frame"] = new_of[self.path_frame[keep]]
        return TrajectoryScores(**values)


_PER_FRAME = (
    "scene_ids",
    "actor_ids",
    "t_index",
    "in_intersection",
    "speed_mps",
    "lon_cells",
    "lon_cells_lowered",
    "reach_valid",
    "reach_rank",
    "reach_true_s_m",
    "reach_s_m",
    "reach_late_s_m",
    "reach_early_s_m",
    "reach_curve_s_m",
)
_PER_MODE = ("ade_m", "fde_m", "probability", "mode_valid")
_PER_PATH = ("path_frame", "path_rank", "path_probability", "path_followed")


@dataclass(frozen=True, eq=False)
class Examples:
    """A few actor-frames of a scene kept for the example figure (world frame).

    Attributes:
        frame: (G,) index into the part's frames.
        pose: (G, 3) the actor's x, y, heading at t.
        history_xy_m: (G, Th, 2) recorded centres over the last ``min_history_s``.
        times_s: (T,) the recorded future steps' times after t.
        truth_xy_m: (G, T, 2) recorded centres at those times.
        forecast_xy_m: (M, G, K, T, 2) each method's forecasts at those steps.
        forecast_probability: (M, G, K); forecast_valid: (M, G, K).
        lane_xy_m: (G, L, S, 2) LON's candidate path centerlines (resampled);
            lane_valid: (G, L) which exist.
    """

    frame: IntArray
    pose: FloatArray = field(repr=False)
    history_xy_m: FloatArray = field(repr=False)
    times_s: FloatArray = field(repr=False)
    truth_xy_m: FloatArray = field(repr=False)
    forecast_xy_m: FloatArray = field(repr=False)
    forecast_probability: FloatArray = field(repr=False)
    forecast_valid: BoolArray = field(repr=False)
    lane_xy_m: FloatArray = field(repr=False)
    lane_valid: BoolArray = field(repr=False)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain arrays for ``np.savez``."""
        return {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_arrays(cls, arrays: Any, where: str = "") -> Examples:
        """Inverse of :meth:`to_arrays`."""
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in arrays]
        if missing:
            raise DataFormatError(f"{where}: examples lack {missing}")
        return cls(**{n: np.asarray(arrays[n]) for n in names})


@dataclass(frozen=True, eq=False)
class TrajectoryPart:
    """One scene's part: its scores and examples, with the settings they were computed with.

    Attributes:
        name: the part's name.
        scene_id: the scene's id.
        scores: the scored actor-frames.
        examples: the kept example frames.
        config: the settings (JSON).
    """

    name: str
    scene_id: str
    scores: TrajectoryScores
    examples: Examples
    config: dict[str, Any] = field(repr=False)


@dataclass(frozen=True, eq=False)
class _Forecast:
    """Up to K forecasts of one method for one actor-frame, at the recorded steps."""

    xy_m: FloatArray  # (n, T, 2)
    probability: FloatArray  # (n,)


@dataclass(frozen=True, eq=False)
class _LonFrame:
    """LON's forecasts and branch data for one actor-frame."""

    forecast: _Forecast
    cells: int
    cells_lowered: int
    path_probability: FloatArray  # (Q,)
    path_followed: BoolArray  # (Q,)
    reach_rank: int
    reach: tuple[float, float, float, float]  # true, nominal, late, early
    reach_curve: FloatArray  # (G,) at REACH_CURVE_LEVELS
    lanes: list[FloatArray]


def _resample(line: FloatArray, n: int) -> FloatArray:
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(line[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, line[:, 0]), np.interp(u, s, line[:, 1])], axis=1)


def _interp_xy(t_s: FloatArray, xy_m: FloatArray, at_s: FloatArray) -> FloatArray:
    return np.stack([np.interp(at_s, t_s, xy_m[:, 0]), np.interp(at_s, t_s, xy_m[:, 1])], axis=1)


def _mixture_forecast(mix: TrajectoryMixture, at_s: FloatArray, k: int) -> _Forecast:
    """The first k modes by probability (ties: mode order), means at ``at_s``."""
    order = np.argsort(-mix.mode_prob, kind="stable")[:k]
    t = np.concatenate([[0.0], mix.times_s])
    xy = np.stack(
        [_interp_xy(t, np.vstack([mix.start_xy_m[None], mix.mean_m[m]]), at_s) for m in order]
    )
    return _Forecast(xy, mix.mode_prob[order].astype(np.float64))


def _lon_frame(
    actor: PathOccupancy, future_xy_m: FloatArray, at_s: FloatArray, config: TrajectoryEvalConfig
) -> _LonFrame | None:
    """LON's timed paths, followed flags, reach and running minimum (None: no path)."""
    paths = most_likely_paths(
        actor, k=max(config.calibration_paths, config.max_modes), levels=config.reach_levels
    )
    if not paths:
        return None
    xy: list[FloatArray] = []
    prob: list[float] = []
    for ap in paths[: config.max_modes]:
        try:
            timed = ap.timed(horizon_s=config.horizon_s, dt_s=TIMING_DT_S)
        except SceneError:  # no ActorState on the prediction: it cannot be timed
            break
        xy.append(_interp_xy(timed.t_s, timed.xy_m, at_s))
        prob.append(ap.probability)
    if not xy:
        return None
    followed_cache: dict[int, bool] = {}

    def followed(i: int) -> bool:
        if i not in followed_cache:
            lane_path = actor.paths[i]
            cells = lane_path.cell_polygons[lane_path.cell_valid]
            followed_cache[i] = path_followed(future_xy_m, list(cells), config.follow_tolerance_m)
        return followed_cache[i]

    # A path stands for all the candidate paths it merged (lonplan.search, step 5): it is
    # followed where one of them is, and the truth's arc length is read along that one.
    scored = paths[: config.calibration_paths]
    taken = [next((i for i in ap.path_indices if followed(i)), -1) for ap in scored]
    flags = np.array([i >= 0 for i in taken], dtype=bool)
    rank = int(np.argmax(flags)) if flags.any() else -1
    reach = (0.0, 0.0, 0.0, 0.0)
    curve = np.zeros(len(REACH_CURVE_LEVELS))
    if rank >= 0:
        ap, lane_path = scored[rank], actor.paths[taken[rank]]
        true_s = project_arc_length(lane_path.centerline_m, lane_path.stations_s_m, future_xy_m[-1])
        reach = (true_s, ap.reach_s_m, ap.reach_late_s_m, ap.reach_early_s_m)
        curve = ap.reach_at(REACH_CURVE_LEVELS)
    lowered, cells = running_min_lowered(actor)
    return _LonFrame(
        forecast=_Forecast(np.stack(xy), np.asarray(prob, dtype=np.float64)),
        cells=cells,
        cells_lowered=lowered,
        path_probability=np.array([ap.probability for ap in scored], dtype=np.float64),
        path_followed=flags,
        reach_rank=rank,
        reach=reach,
        reach_curve=curve,
        lanes=[_resample(p.centerline_m, _EXAMPLE_STATIONS) for p in actor.paths],
    )


def _example_choice(frames: list[ActorFrame], count: int) -> list[int]:
    """Frames kept as examples: in-intersection ones first, each group evenly spread."""
    if count <= 0 or not frames:
        return []

    def evenly(idx: list[int], n: int) -> list[int]:
        if len(idx) <= n:
            return idx
        return [idx[int(i)] for i in np.unique(np.round(np.linspace(0, len(idx) - 1, n)))]

    inside = [i for i, f in enumerate(frames) if f.in_intersection]
    chosen = evenly(inside, count)
    rest = count - len(chosen)
    if rest > 0:
        chosen += evenly([i for i, f in enumerate(frames) if not f.in_intersection], rest)
    return sorted(chosen)


def evaluate_scene(
    scene: Scene,
    config: TrajectoryEvalConfig,
    predictors: dict[str, Predictor] | None = None,
    name: str | None = None,
) -> TrajectoryPart:
    """Score every method's forecasts on the scene's actor-frames.

    Args:
        scene: the scene.
        config: the settings.
        predictors: method name -> predictor (None: built from ``config``, cached per
            process).
        name: the part's name (default: the scene id).

    Returns:
        The scene's part.
    """
    predictors = predictors if predictors is not None else _predictors(config)
    methods = config.methods
    frames = select_actor_frames(scene, config.selection())
    kept = _example_choice(frames, config.example_frames_per_scene)
    m, f, k = len(methods), len(frames), config.max_modes
    steps = max(1, scene.horizon_steps(config.horizon_s))
    back = scene.horizon_steps(config.min_history_s)
    ade = np.zeros((m, f, k))
    fde = np.zeros((m, f, k))
    lon_lat = np.zeros((m, f, k, 2))
    prob = np.zeros((m, f, k))
    valid = np.zeros((m, f, k), dtype=bool)
    served = np.zeros((m, f), dtype=bool)
    speed = np.zeros(f)
    lon_cells = np.zeros(f, dtype=np.int64)
    lon_lowered = np.zeros(f, dtype=np.int64)
    reach_valid = np.zeros(f, dtype=bool)
    reach_rank = np.full(f, -1, dtype=np.int64)
    reach = np.zeros((f, 4))
    reach_curve = np.zeros((f, len(REACH_CURVE_LEVELS)))
    path_rows: list[tuple[int, int, float, bool]] = []
    ex_rows: dict[int, dict[str, Any]] = {}
    by_t: dict[int, list[int]] = {}
    for i, frame in enumerate(frames):
        by_t.setdefault(frame.t_index, []).append(i)
    for t, idx in by_t.items():
        ids = [frames[i].actor_id for i in idx]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            preds = {
                name_: predictors[name_].predict_all(scene, t, ids, horizon_s=config.horizon_s)
                for name_ in methods
            }
        future = np.arange(t + 1, t + steps + 1)
        at_s = scene.timestamps_s[future] - scene.timestamps_s[t]
        for j, actor_id in zip(idx, ids, strict=True):
            track = scene.track(actor_id)
            truth = track.xy_m[future]
            speed[j] = float(track.speed_mps[t])
            heading_final = float(track.heading_rad[future[-1]])
            lanes: list[FloatArray] = []
            forecasts: dict[int, _Forecast] = {}
            for i, method in enumerate(methods):
                pred = preds[method].get(actor_id)
                forecast: _Forecast | None = None
                if isinstance(pred, TrajectoryMixture):
                    forecast = _mixture_forecast(pred, at_s, k)
                elif isinstance(pred, PathOccupancy):
                    lon = _lon_frame(pred, truth, at_s, config)
                    if lon is not None:
                        forecast = lon.forecast
                        lanes = lon.lanes
                        lon_cells[j], lon_lowered[j] = lon.cells, lon.cells_lowered
                        path_rows += [
                            (j, r, float(p), bool(z))
                            for r, (p, z) in enumerate(
                                zip(lon.path_probability, lon.path_followed, strict=True)
                            )
                        ]
                        if lon.reach_rank >= 0:
                            reach_valid[j] = True
                            reach_rank[j] = lon.reach_rank
                            reach[j] = lon.reach
                            reach_curve[j] = lon.reach_curve
                elif pred is not None:
                    raise TypeError(f"predictor {method!r} returned {type(pred).__name__}")
                if forecast is None:
                    continue
                n = len(forecast.probability)
                a, e = displacement_errors(forecast.xy_m, truth)
                served[i, j] = True
                ade[i, j, :n], fde[i, j, :n] = a, e
                lon_lat[i, j, :n] = final_error_lon_lat(
                    forecast.xy_m[:, -1], truth[-1], heading_final
                )
                prob[i, j, :n] = forecast.probability
                valid[i, j, :n] = True
                forecasts[i] = forecast
            if j in kept:
                ex_rows[j] = {
                    "pose": np.array([*track.xy_m[t], track.heading_rad[t]]),
                    "history": track.xy_m[max(0, t - back) : t + 1],
                    "truth": truth,
                    "times": at_s,
                    "forecasts": forecasts,
                    "lanes": lanes,
                }
    path_arr = np.array(path_rows, dtype=np.float64).reshape(-1, 4)
    scores = TrajectoryScores(
        methods=methods,
        scene_ids=np.asarray([scene.scene_id] * f, dtype=np.str_),
        actor_ids=np.asarray([fr.actor_id for fr in frames], dtype=np.str_),
        t_index=np.asarray([fr.t_index for fr in frames], dtype=np.int64),
        in_intersection=np.asarray([fr.in_intersection for fr in frames], dtype=bool),
        speed_mps=speed,
        served=served,
        ade_m=ade,
        fde_m=fde,
        final_lon_lat_m=lon_lat,
        probability=prob,
        mode_valid=valid,
        lon_cells=lon_cells,
        lon_cells_lowered=lon_lowered,
        reach_valid=reach_valid,
        reach_rank=reach_rank,
        reach_true_s_m=reach[:, 0],
        reach_s_m=reach[:, 1],
        reach_late_s_m=reach[:, 2],
        reach_early_s_m=reach[:, 3],
        reach_curve_s_m=reach_curve,
        path_frame=path_arr[:, 0].astype(np.int64),
        path_rank=path_arr[:, 1].astype(np.int64),
        path_probability=path_arr[:, 2],
        path_followed=path_arr[:, 3] > 0.5,
    )
    return TrajectoryPart(
        name=name or scene.scene_id,
        scene_id=scene.scene_id,
        scores=scores,
        examples=_examples(ex_rows, m, k, steps, back),
        config=config.to_json(),
    )


def _examples(rows: dict[int, dict[str, Any]], m: int, k: int, steps: int, back: int) -> Examples:
    g = len(rows)
    order = sorted(rows)
    times = rows[order[0]]["times"] if order else np.zeros(steps)
    num_lanes = max([len(rows[j]["lanes"]) for j in order], default=0)
    out = Examples(
        frame=np.asarray(order, dtype=np.int64),
        pose=np.zeros((g, 3)),
        history_xy_m=np.zeros((g, back + 1, 2)),
        times_s=np.asarray(times, dtype=np.float64),
        truth_xy_m=np.zeros((g, steps, 2)),
        forecast_xy_m=np.zeros((m, g, k, steps, 2)),
        forecast_probability=np.zeros((m, g, k)),
        forecast_valid=np.zeros((m, g, k), dtype=bool),
        lane_xy_m=np.zeros((g, num_lanes, _EXAMPLE_STATIONS, 2)),
        lane_valid=np.zeros((g, num_lanes), dtype=bool),
    )
    for gi, j in enumerate(order):
        row = rows[j]
        out.pose[gi] = row["pose"]
        hist = row["history"]
        out.history_xy_m[gi, -len(hist) :] = hist
        out.history_xy_m[gi, : back + 1 - len(hist)] = hist[0]
        out.truth_xy_m[gi] = row["truth"]
        for i, fc in row["forecasts"].items():
            n = len(fc.probability)
            out.forecast_xy_m[i, gi, :n] = fc.xy_m
            out.forecast_probability[i, gi, :n] = fc.probability
            out.forecast_valid[i, gi, :n] = True
        for li, lane in enumerate(row["lanes"]):
            out.lane_xy_m[gi, li] = lane
            out.lane_valid[gi, li] = True
    return out


@functools.lru_cache(maxsize=4)
def _predictors(config: TrajectoryEvalConfig) -> dict[str, Predictor]:
    """One predictor per method, built once per process and settings (models load lazily)."""
    return {m: get_predictor(m, **config.predictor_kwargs(m)) for m in config.methods}


# --- part files -----------------------------------------------------------------------------------


def write_part(path: str | os.PathLike[str], part: TrajectoryPart) -> Path:
    """Write a scene part atomically (``.npz``, no pickled objects)."""
    path = Path(path)
    arrays: dict[str, Any] = {f"scores__{k}": v for k, v in part.scores.to_arrays().items()}
    arrays |= {f"examples__{k}": v for k, v in part.examples.to_arrays().items()}
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            format_version=np.asarray(FORMAT_VERSION),
            name=np.asarray(part.name),
            scene_id=np.asarray(part.scene_id),
            config=np.asarray(json.dumps(part.config, sort_keys=True)),
            **arrays,
        )
    return path


def read_part(path: str | os.PathLike[str]) -> TrajectoryPart:
    """Read a part written by :func:`write_part`; :class:`DataFormatError` if it is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            if int(data["format_version"]) != FORMAT_VERSION:
                raise DataFormatError(
                    f"{path}: part format {int(data['format_version'])}, expected {FORMAT_VERSION}"
                )
            scores = {k.removeprefix("scores__"): data[k] for k in data.files if "scores__" in k}
            examples = {
                k.removeprefix("examples__"): data[k] for k in data.files if "examples__" in k
            }
            return TrajectoryPart(
                name=str(data["name"]),
                scene_id=str(data["scene_id"]),
                scores=TrajectoryScores.from_arrays(scores, str(path)),
                examples=Examples.from_arrays(examples, str(path)),
                config=json.loads(str(data["config"])),
            )
    except (OSError, ValueError, KeyError) as exc:
        raise DataFormatError(f"{path}: not a readable trajectory part ({exc})") from exc


# --- the run --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrajectoryRun:
    """What :func:`evaluate_trajectories` did.

    Attributes:
        out_dir: the output folder.
        computed: parts computed by this call.
        existing: parts of this shard already there (resumed past).
        missing: parts of the whole run (all shards) still missing.
        results: the aggregated results (``trajectories.json``) if none is missing.
    """

    out_dir: Path
    computed: tuple[str, ...]
    existing: tuple[str, ...]
    missing: tuple[str, ...]
    results: dict[str, Any] | None


def _manifest(
    source: str, config: TrajectoryEvalConfig, sources: Sequence[Source]
) -> dict[str, Any]:
    return {
        "format": "lonplan_trajectory_evaluation",
        "format_version": FORMAT_VERSION,
        "source": source,
        "config": config.to_json(),
        "scenes": [
            {"name": name, "layout": s.layout.value, "path": str(s.path)}
            for name, s in zip(part_names(sources), sources, strict=True)
        ],
    }


def read_manifest(out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The run's ``trajectories_run.json``; :class:`DataFormatError` if there is none."""
    path = Path(out_dir) / MANIFEST
    try:
        data: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataFormatError(
            f"{path}: no readable trajectory-evaluation manifest ({exc})"
        ) from exc
    if data.get("format") != "lonplan_trajectory_evaluation":
        raise DataFormatError(f"{path}: not a lonplan trajectory-evaluation manifest")
    return data


def _check_model_paths(config: TrajectoryEvalConfig) -> None:
    for name, path in (("lon", config.model_path), ("mtp", config.mtp_model_path)):
        if name in config.methods and path is not None and not Path(path).is_file():
            raise ConfigError(f"{name} checkpoint {path!r} does not exist")


def _job(job: tuple[Source, Path, str, TrajectoryEvalConfig]) -> tuple[str, int]:
    source, path, name, config = job
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        scene = source.read()
        part = evaluate_scene(scene, config, name=name)
    write_part(path, part)
    return name, part.scores.num_frames


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


def evaluate_trajectories(
    source: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: TrajectoryEvalConfig = TrajectoryEvalConfig(),
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
    num_resamples: int = 1000,
    seed: int = 0,
    on_part: Callable[[str, int], None] | None = None,
) -> TrajectoryRun:
    """Evaluate (or resume) the trajectory forecasts of ``config.methods`` under ``source``.

    Args:
        source: a folder or file that :func:`~lonplan.io.find_sources` reads.
        out_dir: the run's folder (see the module docstring for its files).
        config: the settings.
        workers: processes (spawned; 1: in this process).
        shard: (i, n): this call computes the scenes i, i + n, ... of the sorted list.
        progress: show a progress bar over scenes.
        num_resamples: scene-bootstrap resamples of the aggregation.
        seed: seed of the bootstrap.
        on_part: called with (part name, actor-frames) after each part is written.

    Returns:
        What was computed and, once every part exists, the results (also written to
        ``DIR/trajectories.json``).
    """
    _check_model_paths(config)
    i, n = shard
    if n < 1 or not 0 <= i < n:
        raise ConfigError(f"shard must be (i, n) with 0 <= i < n, got {shard}")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    out = Path(out_dir)
    sources = find_sources(source)
    out.mkdir(parents=True, exist_ok=True)
    check_or_write_manifest(
        out,
        _manifest(str(source), config, sources),
        MANIFEST,
        read_manifest,
        "a trajectory evaluation",
    )
    names = part_names(sources)
    part_dir = out / PARTS
    computed, existing = run_scene_parts(
        sources,
        names,
        part_dir,
        config,
        (i, n),
        _job,
        _init_worker,
        workers,
        "trajectories",
        progress,
        on_part,
    )
    missing = tuple(name for name in names if not (part_dir / f"{name}.npz").exists())
    results = None if missing else aggregate(out, num_resamples=num_resamples, seed=seed)
    return TrajectoryRun(out, tuple(computed), tuple(existing), missing, results)


def load_parts(out_dir: str | os.PathLike[str]) -> list[TrajectoryPart]:
    """Every part of the run, in the manifest's scene order.

    Raises:
        DataFormatError: a part is missing or was computed with other settings.
    """
    out = Path(out_dir)
    manifest = read_manifest(out)
    paths = [out / PARTS / f"{s['name']}.npz" for s in manifest["scenes"]]
    absent = [p.name for p in paths if not p.exists()]
    if absent:
        shown = ", ".join(absent[:5]) + (" ..." if len(absent) > 5 else "")
        raise DataFormatError(
            f"{out}: {len(absent)} of {len(paths)} trajectory parts are missing ({shown}); "
            "run the missing shards (or the same command again to resume)"
        )
    parts = [read_part(p) for p in paths]
    for p, part in zip(paths, parts, strict=True):
        if part.config != manifest["config"]:
            raise DataFormatError(f"{p}: was computed with other settings than {out / MANIFEST}")
    return parts


# --- aggregation ----------------------------------------------------------------------------------

K_METRICS: tuple[str, ...] = (
    "min_ade_m",
    "min_fde_m",
    "miss_rate",
    "miss_rate_latlon",
    "brier_min_fde_m",
)
"""Per-k metrics: means over actor-frames with scene-bootstrap intervals."""


def _iv(value: Any) -> dict[str, float]:
    return {"mean": value.mean, "low": value.low, "high": value.high}


def _k_values(
    scores: TrajectoryScores, i: int, k: int, miss_threshold_m: float, horizon_s: float
) -> dict[str, FloatArray]:
    res = min_at_k(
        scores.ade_m[i],
        scores.fde_m[i],
        scores.probability[i],
        scores.mode_valid[i],
        k,
        miss_threshold_m,
        scores.final_lon_lat_m[i],
        latlon_thresholds(horizon_s, scores.speed_mps),
    )
    return {
        "min_ade_m": res.min_ade_m,
        "min_fde_m": res.min_fde_m,
        "miss_rate": res.miss.astype(np.float64),
        "miss_rate_latlon": res.miss_latlon.astype(np.float64),
        "brier_min_fde_m": res.brier_min_fde_m,
    }


def _displacement_block(
    scores: TrajectoryScores,
    config: TrajectoryEvalConfig,
    num_resamples: int,
    seed: int,
    confidence: float,
) -> tuple[dict[str, Any], dict[str, Any], int]:
    """Per method and per ``lon - other`` the k metrics on the frames every method serves."""
    methods = scores.methods
    common = scores.served.all(axis=0)
    n_common = int(common.sum())
    ref = "lon" if "lon" in methods else None
    pairs = [(ref, m) for m in methods if ref is not None and m not in (ref, "truth")]
    per_method: dict[str, Any] = {m: {"k": {}} for m in methods}
    diffs: dict[str, Any] = {f"{a} - {b}": {"k": {}} for a, b in pairs}
    if n_common == 0:
        return per_method, diffs, 0
    sub = scores.select(np.flatnonzero(common))
    for k in range(1, scores.max_modes + 1):
        values = {
            m: _k_values(sub, i, k, config.miss_threshold_m, config.horizon_s)
            for i, m in enumerate(methods)
        }
        for metric in K_METRICS:
            res = scene_bootstrap(
                {m: values[m][metric] for m in methods},
                sub.scene_ids,
                num_resamples=num_resamples,
                seed=seed,
                differences=pairs,
                confidence=confidence,
            )
            for m in methods:
                per_method[m]["k"].setdefault(str(k), {})[metric] = _iv(res[m])
            for a, b in pairs:
                diffs[f"{a} - {b}"]["k"].setdefault(str(k), {})[metric] = _iv(res[f"{a} - {b}"])
    for i, m in enumerate(methods):
        per_method[m]["mean_forecasts"] = float(sub.mode_valid[i].sum(axis=1).mean())
    return per_method, diffs, n_common


def _scene_draws(scene_ids: StrArray, num_resamples: int, seed: int) -> tuple[IntArray, FloatArray]:
    """Scene of each item and the resamples' scene counts: scene_bootstrap's draws."""
    _, scene_of = np.unique(scene_ids, return_inverse=True)
    num_scenes = int(scene_of.max()) + 1
    rng = np.random.default_rng(seed)
    draws = rng.multinomial(num_scenes, np.full(num_scenes, 1.0 / num_scenes), size=num_resamples)
    return scene_of.reshape(-1), draws.astype(np.float64)


def _calibration_json(
    prob: FloatArray,
    followed: BoolArray,
    scene_ids: StrArray,
    num_resamples: int,
    seed: int,
    confidence: float,
) -> dict[str, Any] | None:
    """Reliability, ECE (with a scene-bootstrap interval) and Brier score of (p, followed)."""
    if len(prob) == 0:
        return None
    cal = calibration(prob, followed, num_bins=CALIBRATION_BINS)
    num_bins = CALIBRATION_BINS
    idx = np.clip(np.searchsorted(cal.bin_edges, prob, side="right") - 1, 0, num_bins - 1)
    scene_of, draws = _scene_draws(scene_ids, num_resamples, seed)
    per_scene = np.zeros((3, draws.shape[1], num_bins))
    for row, weight in enumerate((np.ones_like(prob), prob, followed.astype(np.float64))):
        np.add.at(per_scene[row], (scene_of, idx), weight)
    count, sum_p, sum_z = (draws @ per_scene[row] for row in range(3))
    total = count.sum(axis=1)
    ece_res = np.abs(sum_p - sum_z).sum(axis=1) / np.maximum(total, 1.0)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(ece_res[total > 0], [tail, 100.0 - tail])
    return {
        "n_paths": len(prob),
        "followed_share": float(followed.mean()),
        "mean_probability": float(prob.mean()),
        "ece": {"mean": cal.ece, "low": float(low), "high": float(high)},
        "brier": cal.brier,
        "reliability": {
            "bin_edges": cal.bin_edges.tolist(),
            "mean_predicted": cal.mean_predicted.tolist(),
            "observed_frequency": cal.observed_frequency.tolist(),
            "count": cal.count.tolist(),
        },
    }


def _branch_block(
    scores: TrajectoryScores, num_resamples: int, seed: int, confidence: float
) -> dict[str, Any] | None:
    """LON's branch-probability calibration, by rank, and how many paths each frame followed."""
    if "lon" not in scores.methods:
        return None
    lon = scores.methods.index("lon")
    frames = np.flatnonzero(scores.served[lon])
    if len(frames) == 0 or len(scores.path_frame) == 0:
        return None
    prob, followed = scores.path_probability, scores.path_followed
    scene_of_path = scores.scene_ids[scores.path_frame]
    per_frame = np.bincount(scores.path_frame, weights=followed, minlength=scores.num_frames)
    n_followed = per_frame[frames]
    out = _calibration_json(prob, followed, scene_of_path, num_resamples, seed, confidence)
    assert out is not None
    decided_frames = np.zeros(scores.num_frames, dtype=bool)
    decided_frames[frames[n_followed <= 1]] = True
    decided = decided_frames[scores.path_frame]
    out["decided"] = _calibration_json(
        prob[decided], followed[decided], scene_of_path[decided], num_resamples, seed, confidence
    )
    # Exclusive events: the followed paths of a frame are one event (their probabilities
    # summed), each other path its own.
    merged_p = np.bincount(scores.path_frame, weights=prob * followed, minlength=scores.num_frames)
    has = np.zeros(scores.num_frames, dtype=bool)
    has[scores.path_frame[followed]] = True
    ex_p = np.concatenate([prob[~followed], merged_p[has]])
    ex_z = np.concatenate([np.zeros(int((~followed).sum()), bool), np.ones(int(has.sum()), bool)])
    ex_scene = np.concatenate([scene_of_path[~followed], scores.scene_ids[has]])
    out["exclusive"] = _calibration_json(
        np.clip(ex_p, 0.0, 1.0), ex_z, ex_scene, num_resamples, seed, confidence
    )
    by_rank = {}
    for r in np.unique(scores.path_rank):
        sel = scores.path_rank == r
        by_rank[str(int(r) + 1)] = {
            "n": int(sel.sum()),
            "mean_probability": float(prob[sel].mean()),
            "followed_share": float(followed[sel].mean()),
        }
    out["by_rank"] = by_rank
    out["n_actor_frames"] = len(frames)
    out["n_followed_0"] = int((n_followed == 0).sum())
    out["n_followed_1"] = int((n_followed == 1).sum())
    out["n_followed_ge2"] = int((n_followed >= 2).sum())
    out["mean_paths_per_frame"] = float(len(prob) / len(frames))
    return out


def _running_min_block(scores: TrajectoryScores) -> dict[str, Any] | None:
    if "lon" not in scores.methods:
        return None
    frames = scores.served[scores.methods.index("lon")]
    if not frames.any():
        return None
    cells = scores.lon_cells[frames].astype(np.float64)
    lowered = scores.lon_cells_lowered[frames].astype(np.float64)
    return {
        "n_actor_frames": int(frames.sum()),
        "share_frames_changed": float((lowered > 0).mean()),
        "share_cells_lowered": float(lowered.sum() / max(cells.sum(), 1.0)),
        "mean_share_cells_lowered": float((lowered / np.maximum(cells, 1.0)).mean()),
    }


def _reach_block(
    scores: TrajectoryScores, num_resamples: int, seed: int, confidence: float
) -> dict[str, Any] | None:
    sel = np.flatnonzero(scores.reach_valid)
    if len(sel) == 0:
        return None
    true_s = scores.reach_true_s_m[sel]
    nominal = scores.reach_s_m[sel]
    late, early = scores.reach_late_s_m[sel], scores.reach_early_s_m[sel]
    res = scene_bootstrap(
        {
            "signed_error_m": true_s - nominal,
            "abs_error_m": np.abs(true_s - nominal),
            "covered": ((late <= true_s) & (true_s <= early)).astype(np.float64),
        },
        scores.scene_ids[sel],
        num_resamples=num_resamples,
        seed=seed,
        confidence=confidence,
    )
    return {
        "n_actor_frames": len(sel),
        "signed_error_m": _iv(res["signed_error_m"]),
        "abs_error_m": _iv(res["abs_error_m"]),
        "bracket_coverage": _iv(res["covered"]),
        "share_beyond_early": float((true_s > early).mean()),
        "share_short_of_late": float((true_s < late).mean()),
        "mean_bracket_width_m": float((early - late).mean()),
        "top_path_share": float((scores.reach_rank[sel] == 0).mean()),
        **_level_calibration(true_s, scores.reach_curve_s_m[sel]),
    }


def _level_calibration(true_s_m: FloatArray, curve_s_m: FloatArray) -> dict[str, Any]:
    """How often the recorded position lies beyond the reach read at each level.

    Were the probabilities given the path calibrated, that share would equal the level
    (:class:`~lonplan.config.ReachLevels`). ``calibrated_levels`` are the levels at which
    the measured share is 0.5 (nominal), 0.8 (late) and 0.2 (early), interpolated on the
    curve made monotone, and clipped to the measured levels' range.

    Args:
        true_s_m: (F,) recorded centres at the horizon along the followed paths.
        curve_s_m: (F, G) the reaches at :data:`REACH_CURVE_LEVELS`.
    """
    beyond = (true_s_m[:, None] > curve_s_m + 1e-9).mean(axis=0)
    monotone = np.maximum.accumulate(beyond) + 1e-9 * np.arange(len(beyond))
    # The design's levels are the shares each reading is meant to have beyond it.
    at = {
        name: float(np.interp(share, monotone, REACH_CURVE_LEVELS))
        for name, share in asdict(REACH_LEVELS_DEFAULT).items()
    }
    return {
        "level_curve": {
            "levels": REACH_CURVE_LEVELS.tolist(),
            "share_beyond": beyond.tolist(),
        },
        "calibrated_levels": at,
    }


def summarize(
    scores: TrajectoryScores,
    config: TrajectoryEvalConfig,
    num_resamples: int = 1000,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict[str, Any]:
    """Aggregate scored actor-frames into the results of ``trajectories.json`` (JSON-ready).

    Returns:
        ``{"n_actor_frames", "n_common", "n_scenes", "ks", "methods": {name: {"n_served",
        "n_missing", "mean_forecasts", "k": {"1": {metric: interval}, ...}}},
        "differences": {"lon - b": {"k": ...}}, "branch_calibration", "running_minimum",
        "reach", "splits": {"intersection" | "not_intersection": {...}}}`` (see the module
        docstring); intervals are ``{"mean", "low", "high"}``.
    """
    per_method, diffs, n_common = _displacement_block(
        scores, config, num_resamples, seed, confidence
    )
    for i, m in enumerate(scores.methods):
        per_method[m]["n_served"] = int(scores.served[i].sum())
        per_method[m]["n_missing"] = int((~scores.served[i]).sum())
    splits: dict[str, Any] = {}
    for split, mask in (
        ("intersection", scores.in_intersection),
        ("not_intersection", ~scores.in_intersection),
    ):
        sub = scores.select(np.flatnonzero(mask))
        sub_methods, sub_diffs, sub_common = _displacement_block(
            sub, config, num_resamples, seed, confidence
        )
        splits[split] = {
            "n_actor_frames": sub.num_frames,
            "n_common": sub_common,
            "methods": sub_methods,
            "differences": sub_diffs,
        }
    return {
        "n_actor_frames": scores.num_frames,
        "n_common": n_common,
        "n_scenes": len(np.unique(scores.scene_ids)),
        "ks": list(range(1, scores.max_modes + 1)),
        "bootstrap": {"resamples": num_resamples, "seed": seed, "confidence": confidence},
        "methods": per_method,
        "differences": diffs,
        "branch_calibration": _branch_block(scores, num_resamples, seed, confidence),
        "running_minimum": _running_min_block(scores),
        "reach": _reach_block(scores, num_resamples, seed, confidence),
        "splits": splits,
    }


def _json_safe(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def aggregate(
    out_dir: str | os.PathLike[str], num_resamples: int = 1000, seed: int = 0
) -> dict[str, Any]:
    """Aggregate every part of a run into ``DIR/trajectories.json`` (NaN written as null)."""
    out = Path(out_dir)
    manifest = read_manifest(out)
    parts = load_parts(out)
    config = TrajectoryEvalConfig.from_json(manifest["config"])
    scores = TrajectoryScores.concatenate([p.scores for p in parts])
    results = _json_safe(
        {
            "format": "lonplan_trajectory_metrics",
            "source": manifest["source"],
            "config": manifest["config"],
            "horizon_s": config.horizon_s,
            "miss_threshold_m": config.miss_threshold_m,
            **summarize(scores, config, num_resamples=num_resamples, seed=seed),
        }
    )
    write_text_atomic(out / RESULTS, json.dumps(results, indent=1) + "\n")
    return dict(results)


# --- the printed table ----------------------------------------------------------------------------

_LABELS = {"lon": "LON", "mtp": "MTP", "ukf": "UKF", "cv": "CV", "truth": "truth"}


def _cell(iv: dict[str, Any] | None, digits: int = 2) -> str:
    if not iv or iv.get("mean") is None:
        return "-"
    text = f"{iv['mean']:.{digits}f}"
    if iv.get("low") is not None and iv.get("high") is not None:
        text += f" [{iv['low']:.{digits}f}, {iv['high']:.{digits}f}]"
    return text


def trajectory_table(results: dict[str, Any]) -> str:
    """The table: rows LON k=1, LON k=K, MTP k=1, MTP k=K, UKF, CV (and any other method).

    Columns: minADE, minFDE, miss rate (minFDE > threshold), the lateral/longitudinal miss
    rate and the number of actor-frames (those every method serves); then the paired
    differences ``lon - other`` and the branch-calibration, running-minimum and reach lines.
    """
    ks = results.get("ks") or [1]
    kmax = str(ks[-1])
    header = ("forecast", "minADE m", "minFDE m", "miss rate", "miss lat/lon", "n")
    rows: list[tuple[str, ...]] = []
    n = str(results["n_common"])

    def row(label: str, block: dict[str, Any] | None) -> tuple[str, ...]:
        block = block or {}
        return (
            label,
            _cell(block.get("min_ade_m")),
            _cell(block.get("min_fde_m")),
            _cell(block.get("miss_rate"), 3),
            _cell(block.get("miss_rate_latlon"), 3),
            n,
        )

    for name, entry in results["methods"].items():
        label = _LABELS.get(name, name)
        multi = entry.get("mean_forecasts", 1.0) > 1.0 + 1e-9 or name in ("lon", "mtp")
        rows.append(row(f"{label} k=1", entry["k"].get("1")))
        if multi and kmax != "1":
            rows.append(row(f"{label} k={kmax}", entry["k"].get(kmax)))
    diff_rows = []
    for name, entry in results.get("differences", {}).items():
        a, b = name.split(" - ")
        for k in ("1", kmax) if kmax != "1" else ("1",):
            if k != "1" and b not in ("mtp", "lon"):
                continue
            label = f"{_LABELS.get(a, a)} - {_LABELS.get(b, b)} k={k}"
            diff_rows.append(row(label, entry["k"].get(k)))
    widths = [max(len(r[i]) for r in (header, *rows, *diff_rows)) for i in range(len(header))]

    def fmt(r: tuple[str, ...]) -> str:
        return "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ).rstrip()

    rule = "  ".join("-" * w for w in widths)
    lines = [
        f"Trajectory forecasts at {results['horizon_s']:g} s: mean [95 % scene-bootstrap "
        f"interval]; miss = minFDE > {results['miss_threshold_m']:g} m",
        fmt(header),
        rule,
        *(fmt(r) for r in rows),
    ]
    if diff_rows:
        lines += [rule, *(fmt(r) for r in diff_rows)]
    lines.append(
        f"{results['n_common']} actor-frames served by every method, of "
        f"{results['n_actor_frames']} in {results['n_scenes']} scenes; missing: "
        + ", ".join(f"{_LABELS.get(m, m)} {e['n_missing']}" for m, e in results["methods"].items())
    )
    for split, block in (results.get("splits") or {}).items():
        if not block.get("n_common"):
            continue
        shown = [
            f"{_LABELS.get(m, m)} {_cell((e['k'].get(kmax) or {}).get('min_fde_m'))}"
            for m, e in block["methods"].items()
            if m != "truth"
        ]
        lines.append(
            f"{split.replace('_', ' ')} ({block['n_common']} frames), minFDE@{kmax} m: "
            + "; ".join(shown)
        )
    cal = results.get("branch_calibration")
    if cal:
        dec = cal.get("decided") or {}
        lines.append(
            f"LON branch probabilities: {cal['n_paths']} paths of {cal['n_actor_frames']} "
            f"frames, ECE {_cell(cal['ece'], 3)}, Brier {cal['brier']:.3f}; followed 0 / 1 / "
            f">=2 paths: {cal['n_followed_0']} / {cal['n_followed_1']} / {cal['n_followed_ge2']}"
            + (f"; decided frames ECE {_cell(dec.get('ece'), 3)}" if dec else "")
        )
        exc = cal.get("exclusive") or {}
        if exc:
            lines.append(
                f"  exclusive events (followed paths merged): ECE {_cell(exc.get('ece'), 3)}, "
                f"Brier {exc['brier']:.3f}, n {exc['n_paths']}"
            )
        top = cal["by_rank"].get("1")
        if top:
            lines.append(
                f"  most probable path: mean p {top['mean_probability']:.3f}, followed "
                f"{top['followed_share']:.3f}"
            )
    rm = results.get("running_minimum")
    if rm:
        lines.append(
            f"running minimum changed p in {rm['share_frames_changed']:.1%} of LON's "
            f"actor-frames ({rm['share_cells_lowered']:.1%} of cells)"
        )
    reach = results.get("reach")
    if reach:
        lines.append(
            f"reach on the followed path (n {reach['n_actor_frames']}): truth - nominal "
            f"{_cell(reach['signed_error_m'])} m, |error| {_cell(reach['abs_error_m'])} m, "
            f"within late..early {_cell(reach['bracket_coverage'], 3)} (beyond early "
            f"{reach['share_beyond_early']:.3f}, short of late {reach['share_short_of_late']:.3f})"
        )
        curve = reach["level_curve"]
        shares = ", ".join(
            f"{lvl:.2f}: {sh:.2f}"
            for lvl, sh in zip(curve["levels"], curve["share_beyond"], strict=True)
            if abs(lvl * 10 - round(lvl * 10)) < 1e-9  # every 0.1
        )
        cal = reach["calibrated_levels"]
        lines.append(
            f"reach levels: share of recorded positions beyond the reach read at a level "
            f"(calibrated: the level) {shares}; calibrated levels nominal {cal['nominal']:.2f}, "
            f"late {cal['late']:.2f}, early {cal['early']:.2f} "
            f"(--reach-levels {cal['nominal']:.2f},{cal['late']:.2f},{cal['early']:.2f})"
        )
    return "\n".join(lines)


__all__ = [
    "K_METRICS",
    "MANIFEST",
    "PARTS",
    "RESULTS",
    "Examples",
    "ForecastScores",
    "TrajectoryEvalConfig",
    "TrajectoryPart",
    "TrajectoryRun",
    "TrajectoryScores",
    "aggregate",
    "displacement_errors",
    "evaluate_scene",
    "evaluate_trajectories",
    "final_error_lon_lat",
    "latlon_thresholds",
    "load_parts",
    "min_at_k",
    "path_followed",
    "project_arc_length",
    "read_manifest",
    "read_part",
    "running_min_lowered",
    "summarize",
    "trajectory_table",
    "write_part",
]
