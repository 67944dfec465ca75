"""End-to-end jobs that wire every stage together (with :mod:`lonplan.cli`, the only place).

``run_demo`` is the main job: today the most complete pipeline that exists, on the bundled
real Argoverse 2 scene and a freshly simulated SUMO scene: candidate paths, cells, labels,
coverage statistics, and the paper's Figure 3 for one actor per scene.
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
        entry = {
            "label": label,
            "scene_id": scene.scene_id,
            "tracks": len(scene.tracks),
            "lanes": len(scene.map),
            "duration_s": round(scene.duration_s, 2),
            "coverage": coverage.to_json(),
            "figure": str(figure),
            "seconds": round(time.perf_counter() - start, 2),
        }
        summary["scenes"].append(entry)  # type: ignore[attr-defined]
        print(
            f"\n== {label}: {scene.scene_id} ({len(scene.tracks)} tracks, {len(scene.map)} lanes)"
        )
        print(coverage.table())
        print(f"figure: {figure}")
    write_text_atomic(out_dir / "summary.json", json.dumps(summary, indent=2))
    print(f"\nsummary: {out_dir / 'summary.json'}")
    return summary
