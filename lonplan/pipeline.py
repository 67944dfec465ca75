"""End-to-end jobs that wire every stage together (with :mod:`lonplan.cli`, the only place).

``run_demo`` is the main job: today the most complete pipeline that exists, on the bundled
real Argoverse 2 scene and a freshly simulated SUMO scene: candidate paths, cells, labels,
coverage statistics, the paper's Figure 3 for one actor per scene, and the shipped
LaneOccupancyNet's predictions for every vehicle (one batch per scene) with their figure.
"""

from __future__ import annotations

import json
import time
import warnings
from importlib import resources
from pathlib import Path

from lonplan.errors import SceneWarning
from lonplan.io import load_scenes
from lonplan.io.atomic import write_text_atomic
from lonplan.path_stats import path_coverage
from lonplan.scene import Scene


def bundled_scene_path() -> Path:
    """Folder of the real AV2 scene shipped inside the package."""
    root = resources.files("lonplan") / "data" / "scenes" / "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
    return Path(str(root))


def run_demo(out_dir: Path, simulate: bool = True, horizon_s: float = 6.0) -> dict[str, object]:
    """Run the demo into ``out_dir``; returns (and writes) its summary."""
    from lonplan.models.inference import load_model, predict_all, shipped_model_path
    from lonplan.viz.occupancy_plot import plot_predictions
    from lonplan.viz.scene_plot import plot_scene, save_figure

    out_dir.mkdir(parents=True, exist_ok=True)
    scenes: list[tuple[str, Scene]] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=UserWarning)  # cropped real maps dangle
        scenes += [("real (Argoverse 2)", s) for s in load_scenes(bundled_scene_path())]
    if simulate:
        from lonplan.datagen.generate import generate_dataset

        sim_dir = out_dir / "simulated"
        generate_dataset(sim_dir, 1, duration_s=15.0, warmup_s=60.0, seed=0, network="spider")
        scenes += [("simulated (SUMO)", s) for s in load_scenes(sim_dir)]
    summary: dict[str, object] = {"horizon_s": horizon_s, "scenes": []}
    for label, scene in scenes:
        start = time.perf_counter()
        coverage = path_coverage([scene], horizon_s=horizon_s)
        t_index = scene.num_steps // 2
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", SceneWarning)
            fig = plot_scene(scene, actor_id=None, t_index=t_index, horizon_s=horizon_s)
        figure = out_dir / f"paths_{scene.scene_id}.png"
        save_figure(fig, figure)
        prediction: dict[str, object] = {}
        if shipped_model_path().exists():
            model = load_model()
            t_pred = time.perf_counter()
            preds = predict_all(scene, t_index, model, horizon_s=9.0)
            elapsed = time.perf_counter() - t_pred
            pred_fig = out_dir / f"occupancy_{scene.scene_id}.png"
            save_figure(plot_predictions(scene, t_index, preds), pred_fig)
            paths = sum(len(o.paths) for o in preds.values())
            prediction = {
                "actors": len(preds),
                "paths": paths,
                "seconds": round(elapsed, 3),
                "max_p": round(
                    max((float(o.p.max()) for o in preds.values() if o.paths), default=0.0), 3
                ),
                "figure": str(pred_fig),
            }
        entry = {
            "label": label,
            "scene_id": scene.scene_id,
            "tracks": len(scene.tracks),
            "lanes": len(scene.map),
            "duration_s": round(scene.duration_s, 2),
            "coverage": coverage.to_json(),
            "figure": str(figure),
            "prediction_9s": prediction,
            "seconds": round(time.perf_counter() - start, 2),
        }
        summary["scenes"].append(entry)  # type: ignore[attr-defined]
        print(
            f"\n== {label}: {scene.scene_id} ({len(scene.tracks)} tracks, {len(scene.map)} lanes)"
        )
        print(coverage.table())
        print(f"figure: {figure}")
        if prediction:
            print(
                f"LON (9 s): {prediction['actors']} vehicles, {prediction['paths']} paths in "
                f"{prediction['seconds']} s; figure: {prediction['figure']}"
            )
    write_text_atomic(out_dir / "summary.json", json.dumps(summary, indent=2))
    print(f"\nsummary: {out_dir / 'summary.json'}")
    return summary
