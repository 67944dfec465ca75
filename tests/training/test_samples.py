import numpy as np
import pytest

from lonplan.errors import ConfigError
from lonplan.features import ACTOR_FEATURES, PATH_FEATURES
from lonplan.raster import unpack_mask
from lonplan.training.loader import StepBatches
from lonplan.training.samples import SampleConfig, build_samples, load_manifest, read_shard
from tests.training.conftest import TINY


def test_shards_hold_consistent_frames_and_samples(tiny_samples):
    manifest = load_manifest(tiny_samples)
    assert {s["split"] for s in manifest["shards"]} == {"train", "val"}
    total = 0
    for entry in manifest["shards"]:
        data = read_shard(tiny_samples / entry["file"])
        f, s = len(data["frame_actor"]), len(data["sample_frame"])
        assert (f, s) == (entry["frames"], entry["samples"])
        assert data["rasters"].shape == (f, 120, 120, 3) and data["rasters"].dtype == np.uint8
        assert data["actor_features"].shape == (f, len(ACTOR_FEATURES))
        assert data["path_features"].shape == (s, len(PATH_FEATURES))
        assert data["labels"].shape == (s, 3, 40)
        assert set(np.unique(data["labels"])) <= {-1, 0, 1}
        assert (
            np.isfinite(data["path_features"]).all() and np.isfinite(data["actor_features"]).all()
        )
        masks = [unpack_mask(m, (120, 120)) for m in data["masks"]]
        assert all(m.sum() > 50 for m in masks)  # every path is visible in its raster
        # Labels are monotone in the horizon: occupied within 3 s implies within 6 and 9 s.
        lab = data["labels"]
        assert not ((lab[:, 0] == 1) & (lab[:, 1] == 0)).any()
        assert not ((lab[:, 1] == 1) & (lab[:, 2] == 0)).any()
        total += s
    assert total > 20


def test_a_second_build_resumes_without_rewriting(tiny_scenes, tiny_samples):
    shards = sorted((tiny_samples / "shards").glob("*.npz"))
    before = {p: p.stat().st_mtime_ns for p in shards}
    build_samples(tiny_scenes, tiny_samples, TINY, progress=False)
    assert {p: p.stat().st_mtime_ns for p in shards} == before
    with pytest.raises(ConfigError, match="other settings"):
        build_samples(
            tiny_scenes, tiny_samples, SampleConfig(raster="lite", rate_hz=2.0), progress=False
        )


def test_step_batches_are_a_function_of_seed_and_step():
    counts = [7, 3, 11, 5]
    full = list(StepBatches(counts, 4, seed=1, num_steps=12))
    resumed = list(StepBatches(counts, 4, seed=1, start_step=5, num_steps=7))
    assert full[5:] == resumed
    assert all(len(b) == 4 for b in full)
    # One epoch (26 samples) visits every index once before any repeats.
    flat = [i for b in full for i in b]
    assert sorted(flat[:26]) == list(range(26))
    # Two ranks split each global batch.
    r0 = list(StepBatches(counts, 2, seed=1, rank=0, world_size=2, num_steps=6))
    r1 = list(StepBatches(counts, 2, seed=1, rank=1, world_size=2, num_steps=6))
    single = list(StepBatches(counts, 4, seed=1, num_steps=6))
    assert [a + b for a, b in zip(r0, r1, strict=True)] == single
