"""A tiny SUMO dataset, generated once per session: two grid scenes of 3 s after 20 s."""

from __future__ import annotations

from pathlib import Path

import pytest

TINY = {"duration_s": 3.0, "warmup_s": 20.0, "seed": 7, "network": "grid", "progress": False}


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder of a generated two-scene dataset (settings in ``TINY``)."""
    from lonplan.datagen import generate_dataset

    return generate_dataset(tmp_path_factory.mktemp("tiny") / "ds", 2, **TINY)


@pytest.fixture(scope="session")
def tiny_scenes(tiny_dataset: Path) -> list:
    """The tiny dataset's scenes, read back with ``lonplan.io.load_scenes``."""
    from lonplan.io import load_scenes

    return load_scenes(tiny_dataset)
