"""Fixtures of the evaluation tests: an untrained MTP checkpoint (no training run needed)."""

import numpy as np
import pytest


@pytest.fixture(scope="session")
def tiny_mtp(tmp_path_factory):
    """(checkpoint path, loaded MTP): LITE MTP with seeded random weights, identity normalizer.

    Its predictions are meaningless but have the real shapes and types, which is what the
    registry and runner tests check.
    """
    import torch

    from lonplan.config import MTP_LITE
    from lonplan.features import ACTOR_FEATURES, PATH_FEATURES, FeatureNormalizer
    from lonplan.models.checkpoint import save_checkpoint
    from lonplan.models.mtp import MTPNet
    from lonplan.models.mtp_inference import load_mtp

    torch.manual_seed(0)
    a, p = len(ACTOR_FEATURES), len(PATH_FEATURES)
    normalizer = FeatureNormalizer(
        np.zeros(a, np.float32),
        np.ones(a, np.float32),
        np.zeros(p, np.float32),
        np.ones(p, np.float32),
    )
    path = tmp_path_factory.mktemp("mtp") / "mtp_untrained.pt"
    save_checkpoint(path, "mtp", MTPNet(MTP_LITE).eval(), MTP_LITE, normalizer)
    return path, load_mtp(path)
