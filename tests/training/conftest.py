import warnings

import pytest

from lonplan.datagen.generate import generate_dataset
from lonplan.training.samples import SampleConfig, build_samples

TINY = SampleConfig(raster="lite", max_frames_per_step=3, val_fraction=0.34)


@pytest.fixture(scope="session")
def tiny_scenes(tmp_path_factory):
    """Three short simulated scenes (a few seconds of SUMO)."""
    out = tmp_path_factory.mktemp("scenes")
    generate_dataset(out, 3, duration_s=8.0, warmup_s=30.0, seed=3, network="grid", progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_samples(tiny_scenes, tmp_path_factory):
    out = tmp_path_factory.mktemp("samples")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_samples(tiny_scenes, out, TINY, progress=False)
