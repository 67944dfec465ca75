"""The raster benchmark's per-primitive reference draws what lonplan's raster draws."""

from __future__ import annotations

import pytest

from benchmarks.bench_raster import (
    MAX_DIFFERING_SHARE,
    MAX_MEAN_ABS_DIFF,
    MIN_ACTOR_IOU,
    agreement,
    ref_render_scene,
)
from lonplan.config import RASTER_LITE, RASTER_PAPER, RasterConfig
from lonplan.raster import render_scene

FRAMES = [("139400", 49), ("139544", 60), ("AV", 50), ("139208", 49)]


@pytest.mark.parametrize("config", [RASTER_LITE, RASTER_PAPER], ids=["lite", "paper"])
def test_reference_agrees_with_lonplan_on_av2(real_scene, config: RasterConfig) -> None:
    (scene,), _ = real_scene("av2/motion_forecasting")
    ours = [render_scene(scene, actor, t, config) for actor, t in FRAMES]
    theirs = [ref_render_scene(scene, actor, t, config) for actor, t in FRAMES]
    agree = agreement(ours, theirs)
    assert agree["map_mean_abs_diff"] <= MAX_MEAN_ABS_DIFF / 2
    assert agree["map_differing_share"] <= MAX_DIFFERING_SHARE / 2
    assert agree["actor_iou"] >= MIN_ACTOR_IOU
    # Both draw the actor of interest's box in its colour at the raster's center.
    for ours_raster, ref_raster in zip(ours, theirs, strict=True):
        row = int(config.ahead_m / config.resolution_m)
        col = int(config.side_m / config.resolution_m)
        assert tuple(ours_raster[row, col]) == tuple(ref_raster[row, col]) == (255, 0, 0)
