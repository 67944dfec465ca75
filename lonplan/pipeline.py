"""End-to-end jobs that wire every stage together (with :mod:`lonplan.cli`, the only place).

``run_demo`` is the main job, on the bundled real Argoverse 2 scene and a freshly simulated
SUMO scene. Per scene, at one step ("now": step 49 of the AV2 scenario, the end of its 5 s
of history; the middle of the simulated one):

1. candidate paths, cells, labels and coverage statistics, and the paper's Figure 3 for one
   actor (``paths_<scene>.png``);
2. the shipped LaneOccupancyNet's 9 s occupancy for every vehicle, in one batch
   (``occupancy_<scene>.png``);
3. the most likely paths of the moving vehicles, timed with ruckig, scored against the
   recorded future (``most_likely_paths_<scene>.png``, ``timing_<scene>.png``; DESIGN 9);
4. the cost map around the SDV from those predictions (the UKF for the actors LON leaves
   out): occupancy, one time bin, off-road (``cost_map_<scene>.png``);
5. one planning cycle of the QP ego planner on it (``plan_<scene>.png``; DESIGN 10);
6. with the shipped MTP model (where the package carries one), the cost map and the plan
   again from MTP's predictions, for comparison;

and ``summary.json`` with the numbers of every stage.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from lonplan.errors import MapWarning, SceneWarning
from lonplan.io import load_scenes
from lonplan.io.atomic import write_text_atomic
from lonplan.path_stats import path_coverage
from lonplan.predictors.registry import LONPredictor, Prediction, Predictor, get_predictor
from lonplan.scene import Scene

AV2_T_INDEX = 49
""""Now" in an Argoverse 2 motion-forecasting scenario: the last of its 50 observed steps
(5 s at 10 Hz); the 60 steps after it are the recorded future."""
MOVING_MPS = 1.0
"""Actors faster than this get their most likely paths timed in the demo."""
BUNDLED_SCENE_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"


def bundled_scene_path() -> Path:
    """Folder of the real AV2 scene shipped inside the package."""
    root = resources.files("lonplan") / "data" / "scenes" / BUNDLED_SCENE_ID
    return Path(str(root))


def bundled_scene() -> Scene:
    """The real AV2 scene shipped inside the package (its cropped map's warnings silenced).

    The map is cropped around the scenario, so lanes at its edge name successors outside
    it (``MapWarning``); that is expected here.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        return load_scenes(bundled_scene_path())[0]


class _Predicted(Predictor):
    """LON whose predictions at one step are already made: the cost map reuses them.

    Other steps or horizons are predicted afresh by :class:`LONPredictor`.
    """

    name = "lon"

    def __init__(self, predictions: dict[str, Any], t_index: int, horizon_s: float) -> None:
        self._predictions = predictions
        self._t_index = t_index
        self._horizon_s = horizon_s

    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Prediction]:
        """The stored predictions (restricted to ``actor_ids``) at their step and horizon."""
        if scene.check_t_index(t_index) != self._t_index or horizon_s != self._horizon_s:
            return LONPredictor().predict_all(scene, t_index, actor_ids, horizon_s)
        if actor_ids is None:
            return dict(self._predictions)
        return {a: self._predictions[a] for a in actor_ids if a in self._predictions}


def _round(value: Any, digits: int = 3) -> float:
    return round(float(value), digits)


def _most_likely_paths(
    scene: Scene, t: int, preds: dict[str, Any], out_dir: Path
) -> dict[str, object]:
    """Step 3: most likely paths of the moving vehicles, timed, against the recorded future."""
    from lonplan.search import most_likely_paths
    from lonplan.viz.planning_plot import plot_most_likely_paths, plot_timed_trajectories
    from lonplan.viz.scene_plot import save_figure

    start = time.perf_counter()
    moving = {
        a: occ
        for a, occ in preds.items()
        if occ.paths and a != scene.sdv_id and scene.track(a).speed_mps[t] > MOVING_MPS
    }
    paths = {a: most_likely_paths(occ, k=3) for a, occ in moving.items()}
    paths = {a: ps for a, ps in paths.items() if ps}
    timed = {a: [p.timed() for p in ps] for a, ps in paths.items()}
    elapsed = time.perf_counter() - start
    if not paths:
        return {"actors": 0, "seconds": _round(elapsed)}
    figure = out_dir / f"most_likely_paths_{scene.scene_id}.png"
    save_figure(plot_most_likely_paths(scene, t, paths), figure)
    actor = max(timed, key=lambda a: float(scene.track(a).speed_mps[t]))
    timing_figure = out_dir / f"timing_{scene.scene_id}.png"
    save_figure(plot_timed_trajectories(timed[actor]), timing_figure)
    ade, fde, min_ade = [], [], []
    for a, trajs in timed.items():
        track = scene.track(a)
        steps = np.arange(t, min(t + scene.horizon_steps(6.0), scene.num_steps - 1) + 1)
        steps = steps[track.valid[steps]]
        if len(steps) < 2:
            continue
        errors = [
            np.linalg.norm(
                tr.xy_m[np.minimum(steps - t, len(tr.t_s) - 1)] - track.xy_m[steps], axis=1
            )
            for tr in trajs
        ]
        ade.append(float(errors[0].mean()))
        fde.append(float(errors[0][-1]))
        min_ade.append(min(float(e.mean()) for e in errors))
    trajs = [tr for ts in timed.values() for tr in ts]
    return {
        "actors": len(paths),
        "paths": sum(len(ps) for ps in paths.values()),
        "seconds": _round(elapsed),
        "probability_sum_max": _round(max(sum(p.probability for p in ps) for ps in paths.values())),
        "top_probability_mean": _round(np.mean([ps[0].probability for ps in paths.values()])),
        "reach_clamped": sum(tr.reach_clamped for tr in trajs),
        "speed_range_mps": [
            _round(min(tr.v_mps.min() for tr in trajs)),
            _round(max(tr.v_mps.max() for tr in trajs)),
        ],
        "recorded_future_s": 6.0,
        "ade_top_m": _round(np.mean(ade)) if ade else None,
        "fde_top_m": _round(np.mean(fde)) if fde else None,
        "min_ade_k3_m": _round(np.mean(min_ade)) if min_ade else None,
        "figure": str(figure),
        "timing_figure": str(timing_figure),
        "timing_actor": actor,
    }


def _cost_map_entry(cost_map: Any, seconds: float) -> dict[str, object]:
    served: dict[str, int] = {}
    for name in cost_map.served_by.values():
        served[name] = served.get(name, 0) + 1
    return {
        "predictor": cost_map.predictor,
        "grid": list(cost_map.spec.shape),
        "resolution_m": cost_map.spec.resolution_m,
        "time_bins": cost_map.num_bins,
        "served_by": served,
        "occupancy_max": _round(cost_map.occupancy.max()),
        "cells_p_ge_0_5": int((cost_map.occupancy >= 0.5).sum()),
        "offroad_share": _round(cost_map.offroad.mean()),
        "seconds": _round(seconds),
    }


def _plan_entry(result: Any) -> dict[str, object]:
    by_decision: dict[str, list[str]] = {}
    for actor_id, decision in result.decisions.items():
        by_decision.setdefault(decision.value, []).append(actor_id)
    traj = result.trajectory
    return {
        "status": result.status.value,
        "ok": result.ok,
        "violations": list(result.violations),
        "fallback_reason": result.fallback_reason,
        "path_qp_ms": _round(result.solve_time_s.path_s * 1e3, 2),
        "speed_qp_ms": _round(result.solve_time_s.speed_s * 1e3, 2),
        "cycle_ms": _round(result.solve_time_s.total_s * 1e3, 2),
        "iterations": list(result.iterations),
        "distance_m": _round(traj.s_m[-1], 2),
        "max_abs_offset_m": _round(np.abs(traj.l_m).max()),
        "speed_range_mps": [_round(traj.v_mps.min()), _round(traj.v_mps.max())],
        "accel_range_mps2": [_round(traj.a_mps2.min()), _round(traj.a_mps2.max())],
        "jerk_range_mps3": [_round(traj.jerk_mps3.min()), _round(traj.jerk_mps3.max())],
        "decisions": {d: sorted(ids) for d, ids in sorted(by_decision.items())},
    }


def _plan_stages(
    scene: Scene, t: int, preds: dict[str, Any], out_dir: Path, mtp_model: Path | None = None
) -> dict[str, object]:
    """Steps 4-6: cost maps and plans (LON, from the predictions made; MTP where shipped).

    ``mtp_model``: an MTP checkpoint; None: the shipped one, skipped where there is none.
    """
    from lonplan.costmap import costmap
    from lonplan.models.mtp_inference import shipped_mtp_path
    from lonplan.planning import PLAN_DEFAULT, Planner
    from lonplan.viz.planning_plot import plot_cost_map_layers, plot_plan
    from lonplan.viz.scene_plot import save_figure

    out: dict[str, object] = {}
    start = time.perf_counter()
    cost_map = costmap(scene, t, predictor=_Predicted(preds, t, 9.0))
    cost_seconds = time.perf_counter() - start
    cost_figure = out_dir / f"cost_map_{scene.scene_id}.png"
    save_figure(plot_cost_map_layers(cost_map), cost_figure)
    out["cost_map"] = {**_cost_map_entry(cost_map, cost_seconds), "figure": str(cost_figure)}

    result = Planner(PLAN_DEFAULT).plan(scene, t, cost_map=cost_map)
    plan_figure = out_dir / f"plan_{scene.scene_id}.png"
    save_figure(plot_plan(scene, result, cost_map.trajectories, cost_map=cost_map), plan_figure)
    out["plan"] = {**_plan_entry(result), "predictor": "lon", "figure": str(plan_figure)}

    mtp_path = shipped_mtp_path() if mtp_model is None else Path(mtp_model)
    if mtp_path.exists():
        start = time.perf_counter()
        mtp = get_predictor("mtp", model_path=mtp_path)
        mtp_map = costmap(scene, t, predictor=mtp)
        mtp_seconds = time.perf_counter() - start
        mtp_plan = Planner(PLAN_DEFAULT).plan(scene, t, cost_map=mtp_map)
        out["mtp"] = {
            "model": mtp_path.name,
            "cost_map": _cost_map_entry(mtp_map, mtp_seconds),
            "plan": {**_plan_entry(mtp_plan), "predictor": "mtp"},
        }
    else:
        out["mtp"] = {"skipped": f"no MTP model at {mtp_path}"}
    return out


def _print_entry(entry: dict[str, Any]) -> None:
    pred = entry["prediction_9s"]
    if pred:
        print(
            f"LON (9 s): {pred['actors']} vehicles, {pred['paths']} paths in "
            f"{pred['seconds']} s; figure: {pred['figure']}"
        )
    mlp = entry.get("most_likely_paths") or {}
    if mlp.get("actors"):
        print(
            f"most likely paths: {mlp['actors']} moving vehicles, {mlp['paths']} paths timed in "
            f"{mlp['seconds']} s; top path ADE/FDE over the recorded 6 s {mlp['ade_top_m']} / "
            f"{mlp['fde_top_m']} m, minADE(k=3) {mlp['min_ade_k3_m']} m; figure: {mlp['figure']}"
        )
    cm = entry.get("cost_map")
    if cm:
        print(
            f"cost map: {cm['grid']} cells, {cm['time_bins']} time bins, served by "
            f"{cm['served_by']}, max p {cm['occupancy_max']}, in {cm['seconds']} s; "
            f"figure: {cm['figure']}"
        )
    plan = entry.get("plan")
    if plan:
        print(
            f"plan: {plan['status']} (violations {len(plan['violations'])}), path QP "
            f"{plan['path_qp_ms']} ms, speed QP {plan['speed_qp_ms']} ms, cycle "
            f"{plan['cycle_ms']} ms; {plan['distance_m']} m in 8 s, speed "
            f"{plan['speed_range_mps']} m/s; figure: {plan['figure']}"
        )
    mtp = entry.get("mtp") or {}
    if "plan" in mtp:
        print(
            f"MTP: cost map max p {mtp['cost_map']['occupancy_max']}, plan {mtp['plan']['status']}"
        )
    elif mtp:
        print(f"MTP: {mtp['skipped']}")


def run_demo(
    out_dir: Path,
    simulate: bool = True,
    horizon_s: float = 6.0,
    plan: bool = True,
    mtp_model: Path | None = None,
) -> dict[str, object]:
    """Run the demo into ``out_dir``; returns (and writes) its summary.

    Args:
        out_dir: output folder (created).
        simulate: also simulate a fresh SUMO scene (about 5 s) and run on it.
        horizon_s: horizon of the coverage statistics and of Figure 3.
        plan: run the planning stages (most likely paths, cost map, plan).
        mtp_model: an MTP checkpoint for the comparison; None: the shipped one (skipped
            where the package has none).
    """
    from lonplan.models.inference import load_model, predict_all, shipped_model_path
    from lonplan.viz.occupancy_plot import plot_predictions
    from lonplan.viz.scene_plot import plot_scene, save_figure

    begin = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    scenes: list[tuple[str, Scene, int]] = []
    real = bundled_scene()
    scenes.append(("real (Argoverse 2)", real, min(AV2_T_INDEX, real.num_steps - 1)))
    if simulate:
        from lonplan.datagen.generate import generate_dataset

        sim_dir = out_dir / "simulated"
        generate_dataset(sim_dir, 1, duration_s=15.0, warmup_s=60.0, seed=0, network="spider")
        scenes += [("simulated (SUMO)", s, s.num_steps // 2) for s in load_scenes(sim_dir)]
    summary: dict[str, Any] = {"horizon_s": horizon_s, "scenes": []}
    for label, scene, t_index in scenes:
        start = time.perf_counter()
        coverage = path_coverage([scene], horizon_s=horizon_s)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneWarning)
            fig = plot_scene(scene, actor_id=None, t_index=t_index, horizon_s=horizon_s)
        figure = out_dir / f"paths_{scene.scene_id}.png"
        save_figure(fig, figure)
        entry: dict[str, Any] = {
            "label": label,
            "scene_id": scene.scene_id,
            "t_index": t_index,
            "tracks": len(scene.tracks),
            "lanes": len(scene.map),
            "duration_s": round(scene.duration_s, 2),
            "coverage": coverage.to_json(),
            "figure": str(figure),
            "prediction_9s": {},
        }
        if shipped_model_path().exists():
            model = load_model()
            t_pred = time.perf_counter()
            preds = predict_all(scene, t_index, model, horizon_s=9.0)
            elapsed = time.perf_counter() - t_pred
            pred_fig = out_dir / f"occupancy_{scene.scene_id}.png"
            save_figure(plot_predictions(scene, t_index, preds), pred_fig)
            entry["prediction_9s"] = {
                "actors": len(preds),
                "paths": sum(len(o.paths) for o in preds.values()),
                "seconds": round(elapsed, 3),
                "max_p": round(
                    max((float(o.p.max()) for o in preds.values() if o.paths), default=0.0), 3
                ),
                "figure": str(pred_fig),
            }
            if plan and scene.sdv_id is not None:
                entry["most_likely_paths"] = _most_likely_paths(scene, t_index, preds, out_dir)
                entry.update(_plan_stages(scene, t_index, preds, out_dir, mtp_model))
        entry["seconds"] = round(time.perf_counter() - start, 2)
        summary["scenes"].append(entry)
        print(
            f"\n== {label}: {scene.scene_id} ({len(scene.tracks)} tracks, {len(scene.map)} lanes), "
            f"step {t_index}"
        )
        print(coverage.table())
        print(f"figure: {figure}")
        _print_entry(entry)
    summary["seconds"] = round(time.perf_counter() - begin, 2)
    write_text_atomic(out_dir / "summary.json", json.dumps(summary, indent=2))
    print(f"\nsummary: {out_dir / 'summary.json'} ({summary['seconds']} s)")
    return summary
