"""The benchmarks' straightforward references compute what lonplan computes (no timings)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from benchmarks.common import actor_frames, evenly, reader_missing, real_sources
from benchmarks.harness import Budget, Row, Timing, format_table, measure, write_results
from benchmarks.paths_cells_labels import assert_same, lonplan_run, reference_run
from benchmarks.reference import assert_scene_agrees, ref_load, ref_paths_and_labels
from lonplan.config import PATHS_PAPER, PathConfig
from lonplan.io.sources import Layout, find_sources
from lonplan.labels import occupancy_labels
from lonplan.paths import candidate_paths
from lonplan.scene import Scene

DATA = Path(__file__).resolve().parents[1] / "data"
AV2_MOTION = DATA / "av2" / "motion_forecasting"


@pytest.fixture(scope="module")
def av2_scene() -> Scene:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return find_sources(AV2_MOTION)[0].read()


# A moving actor with five paths, one whose track ends within the horizon (-1 labels), the
# SDV, and a stopped vehicle.
NAMED_FRAMES = [("139400", 49), ("139544", 60), ("AV", 50), ("139208", 49)]


def test_paths_and_labels_agree_on_av2(av2_scene: Scene) -> None:
    frames = NAMED_FRAMES + evenly(actor_frames(av2_scene), 8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ours = lonplan_run(av2_scene, frames)
    theirs = reference_run(av2_scene, frames)
    assert_same(frames, ours, theirs, "av2")
    labels = np.concatenate([lab.reshape(-1) for _, lab in ours])
    assert {-1, 0, 1} <= set(labels.tolist())  # every label value was compared


def test_reference_cells_match_lonplan_cells(av2_scene: Scene) -> None:
    paths = candidate_paths(av2_scene, "139400", 49)
    ref_paths, _ = ref_paths_and_labels(av2_scene, "139400", 49, PATHS_PAPER, 6.0)
    for path, ref in zip(paths, ref_paths, strict=True):
        np.testing.assert_array_equal(path.cell_valid, ref.cell_valid)
        for cell, ref_cell in zip(path.cell_polygons[path.cell_valid], ref.cells, strict=False):
            assert abs(cell.area - ref_cell.area) < 1e-9
            assert cell.symmetric_difference(ref_cell).area < 1e-9


@pytest.mark.parametrize(
    "config",
    [
        PathConfig(num_cells=12, cell_length_m=3.0, vertices_per_cell_side=3),
        PathConfig(search_radius_m=4.0, max_paths=3),
    ],
    ids=["short-cells", "wide-radius-few-paths"],
)
@pytest.mark.parametrize("horizon_s", [3.0, 9.0])
def test_agreement_under_other_settings(av2_scene: Scene, config: PathConfig, horizon_s) -> None:
    for actor_id, t in NAMED_FRAMES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            paths = candidate_paths(av2_scene, actor_id, t, config)
        labels = occupancy_labels(av2_scene, actor_id, t, paths, horizon_s)
        ref_paths, ref_labels = ref_paths_and_labels(av2_scene, actor_id, t, config, horizon_s)
        assert [p.lane_ids for p in paths] == [p.lane_ids for p in ref_paths]
        np.testing.assert_array_equal(labels, ref_labels)


def _sources():
    sources = find_sources(DATA)
    return [s for s in sources if s.layout is not Layout.COMMONROAD]  # those take ~1 s each


@pytest.mark.parametrize("source", _sources(), ids=lambda s: s.path.name[:8])
def test_reference_loader_agrees(source) -> None:
    if reader_missing(source):
        pytest.skip(reader_missing(source))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = source.read()
    assert_scene_agrees(ref_load(source), scene)


def test_reference_loader_agrees_on_commonroad() -> None:
    source = next(s for s in find_sources(DATA) if s.layout is Layout.COMMONROAD)
    if reader_missing(source):
        pytest.skip(reader_missing(source))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = source.read()
    assert_scene_agrees(ref_load(source), scene)


def test_agreement_check_catches_a_difference(av2_scene: Scene) -> None:
    ref = ref_load(find_sources(AV2_MOTION)[0])
    track = next(iter(ref.tracks.values()))
    k = track.valid.index(True)
    track.xy[k] = (track.xy[k][0] + 0.01, track.xy[k][1])
    with pytest.raises(AssertionError, match="xy"):
        assert_scene_agrees(ref, av2_scene)


def test_harness_statistics_table_and_json(tmp_path: Path) -> None:
    timing = Timing((1.0, 2.0, 3.0, 4.0, 5.0), warmup=1)
    assert timing.median_s == 3.0 and timing.quartiles_s == (2.0, 4.0) and timing.iqr_s == 2.0
    calls = []
    measured, result = measure(lambda: calls.append(1) or len(calls), Budget(2, 3, 3, 1e9))
    assert len(measured.samples_s) == 3 and result == 5 and len(calls) == 5
    row = Row("bench", "case", "ms / item", 4, 1e3, timing, Timing((6.0,), 0))
    assert row.ratio == pytest.approx(2.0)
    table = format_table([row])
    assert "bench[case]" in table and "2.0x" in table and "750 (IQR 500)" in table
    out = tmp_path / "r" / "latest.json"
    write_results([row], out, {"quick": True})
    data = json.loads(out.read_text())
    assert data["results"][0]["lonplan"]["median"] == pytest.approx(750.0)
    assert data["results"][0]["ratio"] == pytest.approx(2.0)


def test_real_sources_are_found() -> None:
    sources, skipped = real_sources(DATA)
    assert len(sources) + len(skipped) == 5
    assert any(s.layout is Layout.AV2_MOTION for s in sources)
