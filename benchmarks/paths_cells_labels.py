"""Candidate paths, cells and 6 s labels per actor-frame against the loop-based reference."""

from __future__ import annotations

from functools import partial

import numpy as np

from benchmarks.common import HORIZON_S, Settings, actor_frames, case_name, evenly, real_sources
from benchmarks.harness import Row, measure
from benchmarks.reference import ref_paths_and_labels
from lonplan.config import PATHS_PAPER
from lonplan.labels import occupancy_labels
from lonplan.paths import candidate_paths
from lonplan.scene import Scene

NAME = "paths_cells_labels"


def lonplan_run(scene: Scene, frames: list[tuple[str, int]]) -> list[tuple[list, np.ndarray]]:
    """lonplan's paths (lane ids) and labels (P,K) for each actor-frame."""
    out = []
    for actor_id, t in frames:
        paths = candidate_paths(scene, actor_id, t, PATHS_PAPER)
        labels = occupancy_labels(scene, actor_id, t, paths, HORIZON_S)
        out.append(([p.lane_ids for p in paths], labels))
    return out


def reference_run(scene: Scene, frames: list[tuple[str, int]]) -> list[tuple[list, np.ndarray]]:
    """The reference's paths (lane ids) and labels (P,K) for each actor-frame."""
    out = []
    for actor_id, t in frames:
        paths, labels = ref_paths_and_labels(scene, actor_id, t, PATHS_PAPER, HORIZON_S)
        out.append(([p.lane_ids for p in paths], labels))
    return out


def assert_same(
    frames: list[tuple[str, int]],
    ours: list[tuple[list, np.ndarray]],
    theirs: list[tuple[list, np.ndarray]],
    where: str,
) -> None:
    """Raise AssertionError at the first actor-frame whose paths or labels differ."""
    for (actor_id, t), (ids, labels), (ref_ids, ref_labels) in zip(
        frames, ours, theirs, strict=True
    ):
        at = f"{where}: actor {actor_id!r} at t_index {t}"
        assert ids == ref_ids, f"{at}: paths differ, {ids} vs {ref_ids}"
        assert labels.shape == ref_labels.shape and np.array_equal(labels, ref_labels), (
            f"{at}: labels differ in {int((labels != ref_labels).sum())} cells"
        )


def run(settings: Settings, log: list[str]) -> list[Row]:
    """One row per readable source; a note in ``log`` for each one skipped."""
    sources, skipped = real_sources(settings.data_dir)
    log.extend(skipped)
    rows = []
    for source in sources:
        scene = source.read()
        candidates = actor_frames(scene)
        frames = evenly(candidates, settings.max_actor_frames)
        lon_timing, ours = measure(partial(lonplan_run, scene, frames), settings.lonplan)
        ref_timing, theirs = measure(partial(reference_run, scene, frames), settings.reference)
        assert_same(frames, ours, theirs, case_name(source))
        labels = [lab for _, lab in ours]
        rows.append(
            Row(
                benchmark=NAME,
                case=case_name(source),
                unit="ms / actor-frame",
                items=len(frames),
                scale=1e3,
                lonplan=lon_timing,
                reference=ref_timing,
                check=f"paths and labels equal on all {len(frames)} actor-frames",
                notes={
                    "actor_frames": len(frames),
                    "candidate_actor_frames": len(candidates),
                    "paths": int(sum(len(ids) for ids, _ in ours)),
                    "labelled_cells": int(sum(int((lab >= 0).sum()) for lab in labels)),
                    "positive_cells": int(sum(int((lab == 1).sum()) for lab in labels)),
                    "horizon_s": HORIZON_S,
                },
            )
        )
    return rows
