"""Shared pytest fixtures. Keep each group together under its own comment."""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from pathlib import Path

import pytest

# --- Real data samples (tests/data; provenance in tests/data/NOTICE.md) ------------------------
# `data_dir` points at the committed fixtures; `real_scene(relative_path)` loads one sample
# through `lonplan.io.load_scenes` once per session and returns (scenes, load time in s).
# Cropped AV2 maps reference lanes outside the crop: that MapWarning is expected there.

DATA_DIR = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The folder of the real data fixtures."""
    return DATA_DIR


@pytest.fixture(scope="session")
def real_scene() -> Callable[[str], tuple[list, float]]:
    """Load a sample under tests/data (cached for the session): (scenes, seconds to load)."""
    from lonplan.errors import MapWarning
    from lonplan.io import load_scenes

    cache: dict[str, tuple[list, float]] = {}

    def load(relative_path: str) -> tuple[list, float]:
        if relative_path not in cache:
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", MapWarning)
                scenes = load_scenes(DATA_DIR / relative_path)
            cache[relative_path] = (scenes, time.perf_counter() - start)
        return cache[relative_path]

    return load


# --- end of the real data samples ------------------------------------------------------------


# --- Tiny simulated data (SUMO, built once per session) ----------------------------------------
# `tiny_scenes`: three 8 s SUMO grid scenes; `tiny_samples`: their training shards (LITE
# rasters, 3 frames per step), shared by the training, model, evaluation and planning tests.


def _tiny_config():
    from lonplan.training.samples import SampleConfig

    return SampleConfig(raster="lite", max_frames_per_step=3, val_fraction=0.34)


@pytest.fixture(scope="session")
def tiny_scenes(tmp_path_factory):
    """Three short simulated scenes (a few seconds of SUMO)."""
    from lonplan.datagen.generate import generate_dataset

    out = tmp_path_factory.mktemp("scenes")
    generate_dataset(out, 3, duration_s=8.0, warmup_s=30.0, seed=3, network="grid", progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_samples(tiny_scenes, tmp_path_factory):
    """Training shards of the tiny scenes."""
    from lonplan.training.samples import build_samples

    out = tmp_path_factory.mktemp("samples")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_samples(tiny_scenes, out, _tiny_config(), progress=False)


# --- end of the tiny simulated data -------------------------------------------------------------
