"""Open-loop planning on recorded logs: the planner's plans checked against what happened.

At each chosen step the SDV's planner (:func:`lonplan.planning.plan`, route from the SDV's
recorded future, cost map from the chosen predictor) plans from the SDV's *recorded* state;
the plan is then checked against the recorded futures of the other actors over the part of
the plan horizon that the log covers:

- overlaps: the ego's box along its plan against each actor's recorded box at the same
  scene times (:func:`lonplan.sim.boxes.boxes_overlap`); the actors that overlap, and the
  first time. ``overlaps_ahead`` leaves out actors whose center lies behind the planned
  ego's rear axle at the first contact (a recorded follower that reacted to the recorded
  SDV, not to the plan: the usual open-loop artefact);
- clearance: the smallest distance between the ego's planned box and a recorded box (0 on
  overlap; only actors whose centers come within ``CLEARANCE_RADIUS_M``);
- TTC: every actor valid now moving at its current constant velocity and heading, the ego
  along its plan (:func:`lonplan.sim.boxes.time_to_collision`); actors behind the ego's
  rear axle now are skipped, as in nuPlan;
- progress: the plan's distance travelled against the SDV's recorded distance over the same
  time (the shorter of the plan horizon and the SDV's recorded future);
- comfort: the plan's samples against nuPlan's bounds (:func:`lonplan.sim.comfort.comfort_signals`);
- status and solve time (:attr:`lonplan.planning.PlanResult.solve_time_s`, the cost map
  excluded) and the cycle time (cost map included).

Open loop: the recorded actors react to the recorded SDV, never to the plan, so these are
consistency checks, not closed-loop safety metrics. Shapes: J compared scene steps, A actors.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import shapely

from lonplan.errors import ConfigError, SceneError
from lonplan.geometry import box_corners
from lonplan.planning import PLAN_DEFAULT, PlanConfig, Planner, PlanResult, plan
from lonplan.predictors.registry import Predictor, as_predictor
from lonplan.scene import Scene
from lonplan.sim.boxes import boxes_overlap, time_to_collision
from lonplan.sim.comfort import NUPLAN_COMFORT, comfort_signals
from lonplan.sim.safety import is_behind_rear_axle

CLEARANCE_RADIUS_M = 40.0
"""Actors whose centers stay farther than this from the planned ego are not measured."""

NEAR_MISS_TTC_S = 1.5
"""A step is a near miss when its constant-velocity TTC is below this (and > 0)."""

MIN_HISTORY_S = 1.0
"""Default first step: this much history before it."""

MIN_FUTURE_S = 2.0
"""Default last step: this much recorded SDV future after it (for the route)."""


@dataclass(frozen=True)
class OpenLoopStep:
    """One planning step's checks (times in s from the step, distances in m).

    Attributes:
        t_index / time_s: the step and its timestamp.
        status: the plan's :class:`~lonplan.planning.PlanStatus` value.
        violations: the plan's unmet hard constraints (empty when ok).
        solve_time_s: the planner's own time (QPs and bookkeeping, cost map excluded).
        cycle_time_s: the whole cycle, cost map included.
        compared_s: the plan horizon covered by the log (the compared scene steps' span).
        actors_checked: actors with a recorded box at some compared time.
        overlap_actors: ids of the actors whose recorded box overlaps the planned ego box.
        overlap_actors_ahead: those not behind the planned ego's rear axle at first contact.
        first_overlap_s: the earliest overlap time (None without overlap).
        min_clearance_m: the smallest box distance (None: no actor within the radius).
        min_ttc_s: the constant-velocity TTC minimum along the plan (None: no contact).
        plan_progress_m / log_progress_m: distance travelled by the plan and by the SDV in
            the log over ``progress_horizon_s``.
        progress_horizon_s: the shorter of the plan horizon and the SDV's recorded future.
        comfort_share: the share of plan samples within nuPlan's comfort bounds.
    """

    t_index: int
    time_s: float
    status: str
    violations: tuple[str, ...]
    solve_time_s: float
    cycle_time_s: float
    compared_s: float
    actors_checked: int
    overlap_actors: tuple[str, ...]
    overlap_actors_ahead: tuple[str, ...]
    first_overlap_s: float | None
    min_clearance_m: float | None
    min_ttc_s: float | None
    plan_progress_m: float
    log_progress_m: float
    progress_horizon_s: float
    comfort_share: float


@dataclass(frozen=True)
class OpenLoopResult:
    """Open-loop planning on one scene with one predictor.

    Attributes:
        scene_id / predictor: what ran.
        steps: the per-step checks, in the order of ``t_indices``.
    """

    scene_id: str
    predictor: str
    steps: tuple[OpenLoopStep, ...] = field(repr=False)

    def summary(self) -> dict[str, Any]:
        """Aggregates over the steps (JSON-ready; None where nothing was measured)."""
        s = self.steps
        clear = [x.min_clearance_m for x in s if x.min_clearance_m is not None]
        ttc = [x.min_ttc_s for x in s if x.min_ttc_s is not None]
        first = [x.first_overlap_s for x in s if x.first_overlap_s is not None]
        solve = [x.solve_time_s for x in s]
        plan_m = sum(x.plan_progress_m for x in s)
        log_m = sum(x.log_progress_m for x in s)
        return {
            "steps": len(s),
            "status_counts": dict(Counter(x.status for x in s)),
            "ok_share": _r(np.mean([not x.violations for x in s])) if s else None,
            "overlap_steps": sum(bool(x.overlap_actors) for x in s),
            "overlap_events": sum(len(x.overlap_actors) for x in s),
            "overlap_events_ahead": sum(len(x.overlap_actors_ahead) for x in s),
            "first_overlap_s_min": _r(min(first)) if first else None,
            "min_clearance_m": _r(min(clear)) if clear else None,
            "min_clearance_m_median": _r(float(np.median(clear))) if clear else None,
            "min_ttc_s": _r(min(ttc)) if ttc else None,
            "near_miss_steps": sum(0 < t < NEAR_MISS_TTC_S for t in ttc),
            "plan_progress_m": _r(plan_m),
            "log_progress_m": _r(log_m),
            "progress_ratio": _r(plan_m / log_m) if log_m > 0 else None,
            "comfort_step_share": _r(np.mean([x.comfort_share == 1.0 for x in s])) if s else None,
            "comfort_sample_share": _r(np.mean([x.comfort_share for x in s])) if s else None,
            "solve_time_s_p50": _r(float(np.percentile(solve, 50)), 5) if s else None,
            "solve_time_s_p99": _r(float(np.percentile(solve, 99)), 5) if s else None,
            "cycle_time_s_p50": _r(float(np.median([x.cycle_time_s for x in s])), 4) if s else None,
        }

    def to_json(self) -> dict[str, Any]:
        """The summary and every step, JSON-ready."""
        return {
            "scene_id": self.scene_id,
            "predictor": self.predictor,
            "summary": self.summary(),
            "steps": [asdict(x) for x in self.steps],
        }


def _r(x: float | np.floating[Any], nd: int = 3) -> float | None:
    v = float(x)
    return round(v, nd) if math.isfinite(v) else None


def default_steps(
    scene: Scene,
    stride_s: float = 1.0,
    min_history_s: float = MIN_HISTORY_S,
    min_future_s: float = MIN_FUTURE_S,
) -> list[int]:
    """Steps every ``stride_s`` where the SDV is observed with enough history and future.

    Raises:
        SceneError: the scene has no SDV.
        ConfigError: ``stride_s <= 0``.
    """
    if scene.sdv_id is None:
        raise SceneError(f"scene {scene.scene_id}: open loop needs an SDV")
    if not stride_s > 0:
        raise ConfigError(f"stride_s must be > 0, got {stride_s}")
    sdv = scene.track(scene.sdv_id)
    ts = scene.timestamps_s
    stride = max(1, round(stride_s / scene.dt_s))
    first = int(np.searchsorted(ts, ts[0] + min_history_s - 1e-6))
    valid_idx = sdv.valid_indices()
    last_valid = int(valid_idx[-1]) if len(valid_idx) else -1
    last = int(np.searchsorted(ts, ts[last_valid] - min_future_s + 1e-6, side="right")) - 1
    return [t for t in range(first, last + 1, stride) if sdv.valid[t]]


def open_loop(
    scene: Scene,
    t_indices: Sequence[int],
    predictor: str | Predictor = "lon",
    config: PlanConfig | None = None,
) -> OpenLoopResult:
    """Plan at each of ``t_indices`` from the SDV's recorded state; check each plan.

    Args:
        scene: a recorded scene with an SDV (route from its recorded future).
        t_indices: the planning steps (each needs the SDV observed and a recorded future).
        predictor: the cost map's predictor: a name ("lon", "mtp", "ukf", "cv", ...) or a
            :class:`~lonplan.predictors.registry.Predictor` (built once for all steps).
        config: the planner's configuration (None: ``PLAN_DEFAULT``).

    Returns:
        The :class:`OpenLoopResult` (one :class:`OpenLoopStep` per index).

    Raises:
        SceneError: no SDV, or it is not observed at a step.
    """
    if scene.sdv_id is None:
        raise SceneError(f"scene {scene.scene_id}: open loop needs an SDV")
    pred = as_predictor(predictor)
    planner = Planner(config or PLAN_DEFAULT)
    steps = []
    for t in t_indices:
        t = scene.check_t_index(int(t))
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            result = plan(scene, t, predictor=pred, planner=planner)
        cycle_s = time.perf_counter() - start
        steps.append(check_plan(scene, result, cycle_s))
    return OpenLoopResult(scene_id=scene.scene_id, predictor=pred.name, steps=tuple(steps))


def check_plan(scene: Scene, result: PlanResult, cycle_time_s: float = math.nan) -> OpenLoopStep:
    """The open-loop checks of one plan against the scene's recorded futures."""
    assert scene.sdv_id is not None
    t = result.t_index
    tr = result.trajectory
    sdv = scene.track(scene.sdv_id)
    ego_l, ego_w = sdv.length_m, sdv.width_m
    others = [tk for tid, tk in scene.tracks.items() if tid != scene.sdv_id]

    # Scene steps within the plan horizon; the plan interpolated at their times.
    rel = scene.timestamps_s - scene.timestamps_s[t]
    js = np.flatnonzero((rel > 1e-9) & (rel <= tr.t_s[-1] + 1e-9))
    tq = rel[js]
    heading_unwrapped = np.unwrap(tr.heading_rad)
    ego_xy = np.stack([np.interp(tq, tr.t_s, tr.xy_m[:, i]) for i in range(2)], axis=-1)
    ego_h = np.interp(tq, tr.t_s, heading_unwrapped)

    overlap_ids: list[str] = []
    ahead_ids: list[str] = []
    first_overlap = math.inf
    min_clear = math.inf
    checked = 0
    ego_poly = shapely.polygons(box_corners(ego_xy, ego_h, ego_l, ego_w)) if len(js) else None
    for tk in others:
        valid = tk.valid[js]
        if not valid.any():
            continue
        checked += 1
        k = np.flatnonzero(valid)
        oxy, oh = tk.xy_m[js[k]], tk.heading_rad[js[k]]
        hit = boxes_overlap(ego_xy[k], ego_h[k], ego_l, ego_w, oxy, oh, tk.length_m, tk.width_m)
        if hit.any():
            i = int(np.argmax(hit))
            overlap_ids.append(tk.track_id)
            first_overlap = min(first_overlap, float(tq[k[i]]))
            behind = is_behind_rear_axle(ego_xy[k[i]], float(ego_h[k[i]]), ego_l, oxy[i][None])
            if not behind[0]:
                ahead_ids.append(tk.track_id)
            min_clear = 0.0
            continue
        near = np.linalg.norm(oxy - ego_xy[k], axis=1) <= CLEARANCE_RADIUS_M
        if near.any() and ego_poly is not None:
            kk = k[near]
            other_poly = shapely.polygons(box_corners(oxy[near], oh[near], tk.length_m, tk.width_m))
            min_clear = min(min_clear, float(np.min(shapely.distance(ego_poly[kk], other_poly))))

    # Constant-velocity TTC of the actors observed now, the ego along its plan.
    now = [tk for tk in others if tk.valid[t]]
    min_ttc = math.inf
    if now:
        centers = np.array([tk.xy_m[t] for tk in now])
        keep = ~is_behind_rear_axle(tr.xy_m[0], float(tr.heading_rad[0]), ego_l, centers)
        if keep.any():
            sel = [tk for tk, kp in zip(now, keep, strict=True) if kp]
            ttc = time_to_collision(
                tr.xy_m, heading_unwrapped, ego_l, ego_w,
                centers[keep],
                np.array([tk.heading_rad[t] for tk in sel]),
                np.array([tk.velocity_mps[t] for tk in sel]),
                np.array([tk.length_m for tk in sel]),
                np.array([tk.width_m for tk in sel]),
                float(tr.t_s[1] - tr.t_s[0]),
            )  # fmt: skip
            min_ttc = float(np.min(ttc))

    # Progress over the common horizon: the plan against the SDV's recorded future.
    fut = np.flatnonzero((rel >= -1e-9) & (rel <= tr.t_s[-1] + 1e-9) & sdv.valid)
    fut = fut[fut >= t]
    # Keep the contiguous observed run from t.
    if len(fut) > 1:
        gaps = np.flatnonzero(np.diff(fut) > 1)
        fut = fut[: gaps[0] + 1] if len(gaps) else fut
    horizon = float(rel[fut[-1]]) if len(fut) else 0.0
    log_m = float(np.linalg.norm(np.diff(sdv.xy_m[fut], axis=0), axis=1).sum())
    plan_m = float(np.interp(horizon, tr.t_s, tr.s_m))

    dt = float(tr.t_s[1] - tr.t_s[0])
    comfort = comfort_signals(tr.v_mps, tr.heading_rad, dt, NUPLAN_COMFORT).comfortable
    return OpenLoopStep(
        t_index=t,
        time_s=float(scene.timestamps_s[t]),
        status=result.status.value,
        violations=tuple(result.violations),
        solve_time_s=float(result.solve_time_s.total_s),
        cycle_time_s=float(cycle_time_s),
        compared_s=float(tq[-1]) if len(tq) else 0.0,
        actors_checked=checked,
        overlap_actors=tuple(overlap_ids),
        overlap_actors_ahead=tuple(ahead_ids),
        first_overlap_s=first_overlap if math.isfinite(first_overlap) else None,
        min_clearance_m=min_clear if math.isfinite(min_clear) else None,
        min_ttc_s=min_ttc if math.isfinite(min_ttc) else None,
        plan_progress_m=plan_m,
        log_progress_m=log_m,
        progress_horizon_s=horizon,
        comfort_share=float(np.mean(comfort)),
    )
