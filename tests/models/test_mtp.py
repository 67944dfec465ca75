import math
import warnings

import numpy as np
import pytest
import torch

from lonplan import CheckpointError, ConfigError, load_scenes
from lonplan.config import MTP_LITE
from lonplan.models.mtp import MTPNet, assign_modes, decode, gaussian_nll, mtp_loss
from lonplan.models.mtp_inference import load_mtp, predict_mtp_all
from lonplan.training.samples import future_in_actor_frame
from lonplan.training.trainer import train
from tests.synthetic import scene_with, track_along, two_lane_road
from tests.training.test_trainer import SMALL

T = 5


def _modes(*ends: tuple[float, float]) -> torch.Tensor:
    """(1, M, T, 2) straight-line modes from the origin to each end point."""
    frac = torch.linspace(0.2, 1.0, T).view(1, T, 1)
    return torch.stack([frac * torch.tensor(e).view(1, 1, 2) for e in ends], dim=1)


def test_mode_is_chosen_by_final_angle_before_distance():
    # The straight mode is closer on average, but its end points the wrong way.
    mean = _modes((30.0, 0.0), (10.0, 10.0), (10.0, -10.0))
    future = (torch.linspace(0.2, 1.0, T).view(T, 1) * torch.tensor([25.0, 14.0])).unsqueeze(0)
    valid = torch.ones(1, T, dtype=torch.bool)
    assert assign_modes(mean, future, valid, math.radians(10)).item() == 1
    # With a wide window both the straight and the left mode qualify: the nearer one wins.
    assert assign_modes(mean, future, valid, math.radians(40)).item() == 0


def test_mode_of_a_still_actor_is_chosen_by_distance_and_last_valid_step_counts():
    mean = _modes((0.3, 0.0), (20.0, 0.0), (0.0, -0.5))
    still = torch.zeros(1, T, 2)
    valid = torch.ones(1, T, dtype=torch.bool)
    assert assign_modes(mean, still, valid, math.radians(10)).item() == 0
    # Only the first two steps observed: the end that counts is step 1's.
    future = _modes((10.0, -10.0))[:, 0]
    future[:, 2:] = 0.0
    partial = torch.tensor([[True, True, False, False, False]])
    assert assign_modes(mean, future, partial, math.radians(10)).item() == 2


def test_gaussian_nll_matches_torch_distributions():
    gen = torch.Generator().manual_seed(0)
    mean = torch.randn(7, 2, generator=gen)
    sigma = torch.rand(7, 2, generator=gen) + 0.2
    rho = torch.rand(7, generator=gen) * 1.8 - 0.9
    x = torch.randn(7, 2, generator=gen)
    cov = torch.stack(
        [
            torch.stack([sigma[:, 0] ** 2, rho * sigma[:, 0] * sigma[:, 1]], -1),
            torch.stack([rho * sigma[:, 0] * sigma[:, 1], sigma[:, 1] ** 2], -1),
        ],
        -2,
    )
    ref = -torch.distributions.MultivariateNormal(mean, covariance_matrix=cov).log_prob(x)
    torch.testing.assert_close(gaussian_nll(mean, sigma, rho, x), ref, atol=1e-5, rtol=1e-5)


def test_loss_trains_only_the_chosen_mode_and_skips_unobserved_samples():
    cfg = MTP_LITE
    t = cfg.num_steps
    raw = torch.zeros(2, cfg.num_modes, t, 5, requires_grad=True)
    with torch.no_grad():
        raw[:, 1, :, 0] = torch.linspace(0.1, 3.0, t)  # mode 1 drives ahead (x 1..30 m)
    logits = torch.zeros(2, cfg.num_modes, requires_grad=True)
    future = torch.zeros(2, t, 2)
    future[:, :, 0] = torch.linspace(1.0, 30.0, t)
    valid = torch.ones(2, t, dtype=torch.bool)
    valid[1] = False  # the second sample has no observed future
    loss, nll, modes = mtp_loss(raw, logits, future, valid, cfg)
    loss.backward()
    assert modes[0].item() == 1
    assert raw.grad is not None and logits.grad is not None
    assert raw.grad[0, 1].abs().sum() > 0
    assert raw.grad[0, [0, 2]].abs().sum() == 0
    assert raw.grad[1].abs().sum() == 0 and logits.grad[1].abs().sum() == 0
    # The mode term pushes the chosen logit up.
    assert logits.grad[0, 1] < 0
    mean, sigma, _ = decode(raw.detach(), cfg)
    assert (sigma >= cfg.min_sigma_m).all() and mean.shape == (2, 3, t, 2)
    assert torch.isfinite(loss) and nll[0] > 0


def test_future_targets_are_in_the_actor_frame():
    steps = 120
    # Driving north (+y) at 10 m/s: forward in the actor frame is +x.
    xy = np.stack([np.full(steps, 5.0), 10.0 * 0.1 * np.arange(steps)], axis=1)
    scene = scene_with(two_lane_road(), [track_along("a", xy)])
    pos, valid = future_in_actor_frame(scene, "a", 10, 9.0)
    assert pos.shape == (90, 2) and valid.all()
    np.testing.assert_allclose(pos[:, 0], 1.0 * np.arange(1, 91), atol=1e-6)
    np.testing.assert_allclose(pos[:, 1], 0.0, atol=1e-6)
    pos, valid = future_in_actor_frame(scene, "a", 100, 9.0)  # 1.9 s left in the scene
    assert valid.sum() == 19 and (pos[~valid] == 0).all()


@pytest.fixture(scope="module")
def tiny_mtp(tiny_samples, tmp_path_factory):
    run = tmp_path_factory.mktemp("mtp_run")
    result = train(tiny_samples, run, steps=3, train_config=SMALL, progress=False, model="mtp")
    assert np.isfinite(result.final_val_loss)
    return load_mtp(run / "model.pt"), run


def test_trained_mtp_predicts_world_frame_mixtures(tiny_mtp, tiny_scenes):
    model, _ = tiny_mtp
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scene = load_scenes(tiny_scenes)[0]
    t = scene.num_steps // 2
    out = predict_mtp_all(scene, t, model, horizon_s=6.0)
    assert out
    for actor_id, mix in out.items():
        assert mix.num_modes == 3 and mix.mean_m.shape == (3, 60, 2)
        np.testing.assert_allclose(mix.times_s[[0, -1]], [0.1, 6.0])
        np.testing.assert_allclose(mix.start_xy_m, scene.tracks[actor_id].xy_m[t])
    with pytest.raises(ConfigError):
        predict_mtp_all(scene, t, model, horizon_s=12.0)


def test_mtp_output_is_rotated_into_the_world(tiny_mtp, monkeypatch):
    model, _ = tiny_mtp
    steps = 40
    xy = np.stack([np.full(steps, 5.0), 8.0 * 0.1 * np.arange(steps)], axis=1)  # heading north
    scene = scene_with(two_lane_road(), [track_along("a", xy)])
    cfg = model.config

    def fake_forward(raster, features):
        raw = torch.zeros(len(raster), cfg.num_modes, cfg.num_steps, 5)
        raw[..., 0] = 1.0  # 10 m straight ahead at every step (position_scale_m)
        raw[..., 3] = 3.0  # sigma_y > sigma_x in the actor frame
        return raw, torch.tensor([[0.0, math.log(3.0), 0.0]]).expand(len(raster), -1)

    monkeypatch.setattr(model.inference_net, "forward", fake_forward)
    mix = predict_mtp_all(scene, 20, model, horizon_s=3.0)["a"]
    np.testing.assert_allclose(mix.mean_m[:, -1], [[5.0, 16.0 + 10.0]] * 3, atol=1e-6)
    np.testing.assert_allclose(mix.mode_prob, [0.2, 0.6, 0.2], atol=1e-9)
    # Actor-frame lateral (sigma_y) is world x when the actor faces north.
    cov = mix.cov_m2[0, -1]
    assert cov[0, 0] > cov[1, 1]


def test_bad_checkpoints_are_refused(tiny_mtp, tmp_path):
    _, run = tiny_mtp
    broken = tmp_path / "broken.pt"
    broken.write_bytes((run / "model.pt").read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_mtp(broken)
    from lonplan.models.checkpoint import save_checkpoint

    lon_like = tmp_path / "lon.pt"
    model, _ = tiny_mtp
    save_checkpoint(lon_like, "lon", MTPNet(MTP_LITE), MTP_LITE, model.normalizer)
    with pytest.raises(CheckpointError, match="expected 'mtp'"):
        load_mtp(lon_like)


def test_mtp_training_resumes_exactly(tiny_samples, tmp_path):
    whole = train(
        tiny_samples, tmp_path / "a", steps=4, train_config=SMALL, progress=False, model="mtp"
    )
    train(tiny_samples, tmp_path / "b", steps=2, train_config=SMALL, progress=False, model="mtp")
    resumed = train(
        tiny_samples,
        tmp_path / "b",
        steps=4,
        train_config=SMALL,
        progress=False,
        model="mtp",
        resume=True,
    )
    a = load_mtp(whole.run_dir / "model.pt").net.state_dict()
    b = load_mtp(resumed.run_dir / "model.pt").net.state_dict()
    for k in a:
        torch.testing.assert_close(a[k], b[k])
