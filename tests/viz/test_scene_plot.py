"""Scene figures (paper Figure 3) on the real AV2 sample and, when their readers exist, the
sensor logs and CommonRoad files."""

from __future__ import annotations

import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.image import imread

from lonplan.errors import SceneError
from lonplan.io.sources import load_scenes
from lonplan.labels import occupancy_labels
from lonplan.paths import candidate_paths
from lonplan.scene import Scene
from lonplan.viz import choose_actor, plot_scene, plot_scene_to_file, save_figure
from lonplan.viz.scene_plot import CELL_LAYERS, MOVING_SPEED_MPS, VEHICLE_KINDS

DATA = Path(__file__).resolve().parents[1] / "data"
AV2_MOTION = DATA / "av2" / "motion_forecasting"
SENSOR_LOGS = sorted((DATA / "av2" / "sensor_logs").iterdir())
COMMONROAD = sorted((DATA / "commonroad").glob("*.xml"))
T_INDEX = 49  # AV2's "current" step: 5 s of history, 6 s of future


@pytest.fixture(scope="module")
def av2_scene() -> Scene:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the local map's dangling references
        return load_scenes(AV2_MOTION)[0]


def _layer(ax, gid: str) -> PolyCollection:
    found = [c for c in ax.collections if c.get_gid() == gid]
    assert len(found) == 1, f"expected one collection {gid!r}, got {len(found)}"
    return found[0]


def test_png_is_written_and_not_trivial(tmp_path: Path) -> None:
    out = tmp_path / "figs" / "scene.png"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        written = plot_scene_to_file(AV2_MOTION, None, 4.9, out)
    assert written == out and out.is_file()
    assert [p.name for p in out.parent.iterdir()] == ["scene.png"]  # no temporary file left
    image = imread(out)
    assert image.ndim == 3 and image.shape[0] >= 600 and image.shape[1] >= 600
    rgb = np.round(image[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    packed = (rgb[:, 0].astype(np.int64) << 16) | (rgb[:, 1].astype(np.int64) << 8) | rgb[:, 2]
    assert len(np.unique(packed)) > 50  # distinct colours
    # The actor of interest (dark blue) and occupied cells (green) are visible.
    for hex_colour in ("#0b2a6b", "#2e7d32"):
        want = np.round(np.array(to_rgb(hex_colour)) * 255)
        assert (np.abs(rgb.astype(int) - want).max(axis=1) <= 3).sum() > 20, hex_colour


def test_one_polygon_per_valid_cell(av2_scene: Scene) -> None:
    actor = choose_actor(av2_scene, T_INDEX)
    assert actor is not None
    fig = plot_scene(av2_scene, actor, T_INDEX, horizon_s=6.0)
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    paths = candidate_paths(av2_scene, actor, T_INDEX)
    labels = occupancy_labels(av2_scene, actor, T_INDEX, paths, 6.0)
    valid = np.stack([p.cell_valid for p in paths])
    drawn = {gid: len(_layer(ax, gid).get_paths()) for gid in CELL_LAYERS}
    assert sum(drawn.values()) == int(valid.sum())
    for gid, value in zip(CELL_LAYERS, (1, 0, -1), strict=True):
        assert drawn[gid] == int((valid & (labels == value)).sum()), gid
    assert drawn["cells_occupied"] > 0
    assert actor in ax.get_title()
    assert ax.get_aspect() == 1.0


def test_unknown_cells_are_drawn_when_the_track_ends(av2_scene: Scene) -> None:
    # 139544 is observed at step 60 but not 6 s later: its free cells are unknown (-1).
    ax = plot_scene(av2_scene, "139544", 60, horizon_s=6.0).axes[0]
    paths = candidate_paths(av2_scene, "139544", 60)
    labels = occupancy_labels(av2_scene, "139544", 60, paths, 6.0)
    assert (labels == -1).any() and not (labels == 0).any()
    assert len(_layer(ax, "cells_unknown").get_paths()) == int(
        (np.stack([p.cell_valid for p in paths]) & (labels == -1)).sum()
    )
    assert len(_layer(ax, "cells_free").get_paths()) == 0


def test_choose_actor_picks_the_moving_vehicle_with_most_paths(av2_scene: Scene) -> None:
    actor = choose_actor(av2_scene, T_INDEX)
    assert actor is not None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        counts = {
            tid: len(candidate_paths(av2_scene, tid, T_INDEX))
            for tid, tr in av2_scene.tracks.items()
            if tr.valid[T_INDEX]
            and tr.kind in VEHICLE_KINDS
            and tid != av2_scene.sdv_id
            and tr.speed_mps[T_INDEX] > MOVING_SPEED_MPS
        }
    assert counts[actor] == max(counts.values())
    assert actor == next(tid for tid, n in counts.items() if n == max(counts.values()))


def test_into_given_axes_with_extent(av2_scene: Scene, tmp_path: Path) -> None:
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot()
    out_ax = plot_scene(av2_scene, "139400", T_INDEX, extent_m=(-460, -400, 1295, 1355)).axes[0]
    assert out_ax.get_xlim() == (-460.0, -400.0) and out_ax.get_ylim() == (1295.0, 1355.0)
    got = plot_scene(av2_scene, "139400", T_INDEX, ax=ax)
    assert got is fig and len(ax.collections) > 5
    assert save_figure(got, tmp_path / "a.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"actor_id": "no-such-actor", "t_s": 4.9}, "no actor 'no-such-actor'"),
        ({"actor_id": "139592", "t_s": 0.0}, "not observed at t = 0 s"),
        ({"actor_id": "139400", "t_s": 60.0}, "outside the scene"),
        ({"actor_id": "139400", "t_s": 4.9, "scene_id": "nope"}, "no scene with id 'nope'"),
    ],
    ids=["unknown-actor", "actor-not-observed", "time-outside", "unknown-scene-id"],
)
def test_bad_requests_raise_scene_error(tmp_path: Path, kwargs: dict, match: str) -> None:
    out = tmp_path / "x.png"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(SceneError, match=match):
            plot_scene_to_file(AV2_MOTION, out_png=out, **kwargs)
    assert not out.exists()


def test_plot_scene_unknown_actor_raises(av2_scene: Scene) -> None:
    with pytest.raises(SceneError, match="no track 'nope'"):
        plot_scene(av2_scene, "nope", T_INDEX)


def _reader_available(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


@pytest.mark.parametrize(
    ("source", "module"),
    [(p, "lonplan.io.av2_sensor") for p in SENSOR_LOGS]
    + [(p, "lonplan.io.commonroad") for p in COMMONROAD],
    ids=[p.name[:8] for p in SENSOR_LOGS] + [p.stem for p in COMMONROAD],
)
def test_other_real_sources(source: Path, module: str, tmp_path: Path) -> None:
    if not _reader_available(module):
        pytest.skip(f"{module} is not written yet")
    if module.endswith("commonroad") and not _reader_available("commonroad"):
        pytest.skip("commonroad-io is not installed")
    out = tmp_path / "scene.png"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plot_scene_to_file(source, None, 2.0, out, horizon_s=3.0)
    assert imread(out).shape[0] >= 600
