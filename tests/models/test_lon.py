import numpy as np
import pytest
import torch

from lonplan import CheckpointError
from lonplan.config import MODEL_LITE
from lonplan.features import ACTOR_FEATURES, PATH_FEATURES, FeatureNormalizer
from lonplan.models import LaneOccupancyNet, masked_bce
from lonplan.models.checkpoint import (
    config_from_dict,
    config_to_dict,
    read_checkpoint,
    save_checkpoint,
)
from lonplan.models.inference import load_model

F = len(ACTOR_FEATURES) + len(PATH_FEATURES)


def _normalizer() -> FeatureNormalizer:
    rng = np.random.default_rng(0)
    return FeatureNormalizer.fit(
        rng.normal(size=(10, len(ACTOR_FEATURES))).astype(np.float32),
        rng.normal(size=(10, len(PATH_FEATURES))).astype(np.float32),
    )


def test_output_shape_is_horizons_by_cells():
    net = LaneOccupancyNet(MODEL_LITE).eval()
    out = net(torch.rand(2, 3, 120, 120), torch.randn(2, F))
    assert out.shape == (2, 3, 40)
    assert sum(p.numel() for p in net.parameters()) * 4 < 5e6  # ships within 5 MB


def test_features_change_the_output_through_the_fusion():
    torch.manual_seed(0)
    net = LaneOccupancyNet(MODEL_LITE).eval()
    x = torch.rand(1, 3, 120, 120)
    with torch.no_grad():
        for p in net.project.parameters():
            p.normal_(0, 0.5)
        a, b = net(x, torch.zeros(1, F)), net(x, torch.ones(1, F))
    assert not torch.allclose(a, b)


@pytest.mark.parametrize("loader", ["lon", "mtp"])
def test_inference_net_is_the_checkpoint_net_with_batch_norms_folded(loader):
    if loader == "lon":
        model = load_model()
    else:
        from lonplan.models.mtp_inference import load_mtp

        model = load_mtp()
    kinds = {type(m) for m in model.inference_net.modules()}
    assert torch.nn.BatchNorm2d not in kinds
    assert torch.nn.BatchNorm2d in {type(m) for m in model.net.modules()}  # left as loaded
    torch.manual_seed(0)
    x = torch.rand(8, 3, 120, 120).contiguous(memory_format=torch.channels_last)
    f = torch.randn(8, model.net.num_features)
    with torch.inference_mode():
        want, got = model.net(x, f), model.inference_net(x, f)
    if not isinstance(want, tuple):  # MTP gives (trajectories, mode logits)
        want, got = (want,), (got,)
    for a, b in zip(want, got, strict=True):
        assert b.shape == a.shape
        assert float((a - b).abs().max()) < 1e-4 * max(1.0, float(a.abs().max()))


def test_predict_all_is_one_plain_forward_per_path_on_a_real_scene():
    """predict_all folds batch norms, encodes each distinct raster once and batches: the
    same probabilities as the checkpoint net run on each path's own raster."""
    from lonplan.features import actor_features, path_features
    from lonplan.models.inference import _occupancy, predict_all
    from lonplan.paths import candidate_paths
    from lonplan.pipeline import AV2_T_INDEX, bundled_scene
    from lonplan.predictors.path_occupancy import actor_state
    from lonplan.raster import composite_path, path_mask, render_scene

    model, scene, t = load_model(), bundled_scene(), AV2_T_INDEX
    got = predict_all(scene, t, model, batch_size=16)  # several batches
    shared = 0
    for actor_id, occ in got.items():
        paths = candidate_paths(scene, actor_id, t)
        base = render_scene(scene, actor_id, t, model.raster)
        a = model.normalizer.actor(actor_features(scene, actor_id, t))
        pf = model.normalizer.path(path_features(scene, actor_id, t, paths))
        rasters = [
            composite_path(base, path_mask(p, scene, actor_id, t, model.raster)) for p in paths
        ]
        shared += len(rasters) - len({r.tobytes() for r in rasters})
        with torch.inference_mode():
            x = torch.from_numpy(np.stack(rasters)).permute(0, 3, 1, 2).float() / 255.0
            f = torch.from_numpy(np.concatenate([np.tile(a, (len(paths), 1)), pf], axis=1))
            p = torch.sigmoid(model.net(x, f)).double().numpy()
        want = _occupancy(
            actor_id, t, 9.0, paths, p, model.horizons_s, 2, actor_state(scene, actor_id, t)
        )
        np.testing.assert_allclose(occ.p_by_horizon, want.p_by_horizon, atol=1e-5)
    assert shared > 0  # some paths part beyond the raster's view and share an encoding


def test_masked_bce_ignores_unknown_cells_and_weights_samples():
    logits = torch.tensor([[[2.0, -1.0, 5.0]]])
    labels = torch.tensor([[[1, 0, -1]]])
    expected = (np.log1p(np.exp(-2.0)) + np.log1p(np.exp(-1.0))) / 2
    assert float(masked_bce(logits, labels)) == pytest.approx(expected, rel=1e-6)
    # Changing an ignored cell's logit changes nothing.
    logits2 = logits.clone()
    logits2[0, 0, 2] = -50.0
    assert float(masked_bce(logits2, labels)) == pytest.approx(expected, rel=1e-6)
    two = torch.cat([logits, torch.zeros(1, 1, 3)])
    lab2 = torch.cat([labels, torch.tensor([[[1, 1, 1]]])])
    w = torch.tensor([1.0, 0.0])
    assert float(masked_bce(two, lab2, w)) == pytest.approx(expected, rel=1e-6)


def test_masked_bce_gradient_is_zero_on_unknown_cells():
    logits = torch.zeros(1, 1, 3, requires_grad=True)
    masked_bce(logits, torch.tensor([[[1, -1, 0]]])).backward()
    assert logits.grad is not None and logits.grad[0, 0, 1] == 0 and logits.grad[0, 0, 0] < 0


def test_checkpoint_round_trip(tmp_path):
    net = LaneOccupancyNet(MODEL_LITE)
    path = save_checkpoint(
        tmp_path / "m.pt", "lon", net, MODEL_LITE, _normalizer(), {"card": {"steps": 3}}
    )
    model = load_model(path)
    assert model.config == MODEL_LITE and model.card == {"steps": 3}
    for a, b in zip(net.state_dict().values(), model.net.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    assert config_from_dict(config_to_dict(MODEL_LITE)) == MODEL_LITE


def _corrupt(tmp_path, kind):
    good = save_checkpoint(
        tmp_path / "good.pt", "lon", LaneOccupancyNet(MODEL_LITE), MODEL_LITE, _normalizer()
    )
    bad = tmp_path / "bad.pt"
    if kind == "truncated":
        bad.write_bytes(good.read_bytes()[:1000])
    elif kind == "garbage":
        bad.write_bytes(b"not a checkpoint at all")
    elif kind == "missing":
        return tmp_path / "nope.pt"
    else:
        payload = torch.load(good, weights_only=True)
        if kind == "version":
            payload["format_version"] = 99
        elif kind == "kind":
            payload["kind"] = "mtp"
        elif kind == "features":
            payload["path_features"] = payload["path_features"][:-1]
        elif kind == "weights":
            payload["state_dict"].pop("out.weight")
        elif kind == "code":
            payload["extra"] = {"obj": object()}
        torch.save(payload, bad)
    return bad


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("truncated", "corrupt or truncated"),
        ("garbage", "corrupt|not a lonplan checkpoint"),
        ("missing", "not found"),
        ("version", "format 99"),
        ("kind", "a 'mtp' checkpoint"),
        ("features", "other features"),
        ("weights", "weights do not match"),
        ("code", "not a lonplan checkpoint"),
    ],
    ids=lambda v: v if isinstance(v, str) and " " not in v else "",
)
def test_bad_checkpoints_raise_checkpoint_error(tmp_path, kind, message):
    with pytest.raises(CheckpointError, match=message):
        load_model(_corrupt(tmp_path, kind))


def test_read_checkpoint_names_the_file(tmp_path):
    with pytest.raises(CheckpointError, match=r"nope\.pt"):
        read_checkpoint(tmp_path / "nope.pt", "lon")
