"""``load_scenes`` on each real source against the row-by-row reference loader."""

from __future__ import annotations

from functools import partial

from benchmarks.common import Settings, case_name, real_sources
from benchmarks.harness import Row, measure
from benchmarks.reference import assert_scene_agrees, ref_load
from lonplan.io.sources import load_scenes

NAME = "load_scenes"


def run(settings: Settings, log: list[str]) -> list[Row]:
    """One row per readable source; a note in ``log`` for each one skipped."""
    sources, skipped = real_sources(settings.data_dir)
    log.extend(skipped)
    rows = []
    for source in sources:
        lon_timing, scenes = measure(partial(load_scenes, source.path), settings.lonplan)
        ref_timing, ref_scene = measure(partial(ref_load, source), settings.reference)
        assert len(scenes) == 1, f"{source.path}: expected one scene, got {len(scenes)}"
        assert_scene_agrees(ref_scene, scenes[0])
        scene = scenes[0]
        rows.append(
            Row(
                benchmark=NAME,
                case=case_name(source),
                unit="ms / scene",
                items=1,
                scale=1e3,
                lonplan=lon_timing,
                reference=ref_timing,
                check="lanes (stations, boundaries, topology) and tracks agree within 1e-6",
                notes={
                    "lanes": len(scene.map),
                    "tracks": len(scene.tracks),
                    "steps": scene.num_steps,
                    "path": str(source.path),
                },
            )
        )
    return rows
