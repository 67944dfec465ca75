"""MTP: multimodal trajectory prediction with per-step Gaussians (Cui et al. 2019), the baseline.

The paper compares LaneOccupancyNet with MTP trained on the same data (section IV-B). Ours
reads the same BEV raster as LON *without* the candidate path, concatenates the actor
features after global pooling, and predicts for each of M modes a bivariate Gaussian per
future step (mean, sigma_x, sigma_y, rho; actor frame) plus a logit per mode, so that the
Monte Carlo occupancy of DESIGN section 8 has covariances and learned mode probabilities.

Loss (Cui et al. with the NLL of the follow-up work): the mode to train is chosen per sample
by the angle of its final point against the true final point, seen from the actor (the
candidates within ``mode_angle_rad``; none within it: the smallest angle), then by mean
displacement among the candidates. The loss is the Gaussian negative log-likelihood of that
mode over the valid future steps plus ``mode_loss_weight`` times the cross entropy of the
mode logits against it. An actor that moves less than ``_STILL_M`` has no reliable final
direction: its mode is chosen by displacement alone.

Shapes: B batch, M modes, T future steps, F_a actor features.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from lonplan.config import MTPConfig
from lonplan.features import ACTOR_FEATURES
from lonplan.models.mobilenet import ConvBNReLU, init_weights, make_divisible, stages

_STILL_M = 1.0
_RHO_MAX = 0.95
_LOG_2PI = math.log(2 * math.pi)


class MTPNet(nn.Module):
    """M trajectory modes with per-step Gaussians and mode logits from a raster and features.

    Args:
        config: architecture and output layout (``MTP_LITE`` or ``MTP_PAPER``).
        num_features: F_a, the length of the actor feature vector.
    """

    def __init__(self, config: MTPConfig, num_features: int = len(ACTOR_FEATURES)):
        super().__init__()
        self.config = config
        self.num_features = num_features
        stem = make_divisible(32 * config.width_mult)
        body, c_scene = stages(stem, config.backbone, config.width_mult)
        head, c_head = stages(c_scene, config.head, config.width_mult)
        self.backbone = nn.Sequential(ConvBNReLU(3, stem, stride=2), body, head)
        flat = c_head + num_features
        fc: list[nn.Module] = []
        for hidden in config.fc:
            fc += [nn.Dropout(config.dropout), nn.Linear(flat, hidden), nn.ReLU(inplace=True)]
            flat = hidden
        self.fc = nn.Sequential(*fc)
        m, t = config.num_modes, config.num_steps
        self.trajectories = nn.Linear(flat, m * t * 5)
        self.mode_logits = nn.Linear(flat, m)
        init_weights(self)

    def forward(
        self, raster: torch.Tensor, features: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Raw trajectory outputs (B, M, T, 5) and mode logits (B, M).

        Args:
            raster: (B, 3, H, W) in [0, 1].
            features: (B, F_a) normalized actor features.
        """
        x = self.backbone(raster).mean(dim=(2, 3))
        x = self.fc(torch.cat([x, features], dim=1))
        m, t = self.config.num_modes, self.config.num_steps
        return self.trajectories(x).view(-1, m, t, 5), self.mode_logits(x)


def decode(raw: torch.Tensor, config: MTPConfig) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Means (B, M, T, 2) in metres, sigmas (B, M, T, 2) in metres and rho (B, M, T)."""
    mean = raw[..., :2] * config.position_scale_m
    sigma = F.softplus(raw[..., 2:4]) + config.min_sigma_m
    rho = torch.tanh(raw[..., 4]) * _RHO_MAX
    return mean, sigma, rho


def gaussian_nll(
    mean: torch.Tensor, sigma: torch.Tensor, rho: torch.Tensor, target: torch.Tensor
) -> torch.Tensor:
    """Negative log-density of ``target`` under bivariate Gaussians, elementwise.

    Args:
        mean: (..., 2) means.
        sigma: (..., 2) standard deviations (> 0).
        rho: (...,) correlations in (-1, 1).
        target: (..., 2) points.

    Returns:
        (...,) the NLL in nats.
    """
    d = (target - mean) / sigma
    one_m = 1 - rho**2
    quad = (d[..., 0] ** 2 + d[..., 1] ** 2 - 2 * rho * d[..., 0] * d[..., 1]) / one_m
    return _LOG_2PI + torch.log(sigma).sum(-1) + 0.5 * torch.log(one_m) + 0.5 * quad


def _last_valid(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """(B, ..., 2) values at each sample's last valid step of (B, T) ``valid``."""
    t = valid.shape[1]
    last = (valid.long() * torch.arange(1, t + 1, device=valid.device)).argmax(dim=1)
    if values.dim() == 4:  # (B, M, T, 2)
        idx = last.view(-1, 1, 1, 1).expand(-1, values.shape[1], 1, 2)
        return values.gather(2, idx).squeeze(2)
    return values.gather(1, last.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(1)


def assign_modes(
    mean: torch.Tensor, future: torch.Tensor, valid: torch.Tensor, angle_rad: float
) -> torch.Tensor:
    """The mode each sample trains (module docstring): angle of the final point, then distance.

    Args:
        mean: (B, M, T, 2) predicted means (actor frame).
        future: (B, T, 2) true future positions (actor frame).
        valid: (B, T) validity; each sample needs at least one valid step.
        angle_rad: candidate window around the smallest final-point angle.

    Returns:
        (B,) mode indices.
    """
    w = valid.to(mean.dtype)
    dist = torch.linalg.norm(mean - future[:, None], dim=-1)  # (B, M, T)
    ade = (dist * w[:, None]).sum(-1) / w.sum(-1, keepdim=True).clamp(min=1)
    pred_end = _last_valid(mean, valid)  # (B, M, 2)
    true_end = _last_valid(future, valid)  # (B, 2)
    angle_true = torch.atan2(true_end[:, 1], true_end[:, 0])
    diff = torch.atan2(pred_end[..., 1], pred_end[..., 0]) - angle_true[:, None]
    angle = torch.remainder(diff + math.pi, 2 * math.pi).sub(math.pi).abs()  # (B, M)
    within = angle <= angle_rad
    within |= ~within.any(dim=1, keepdim=True) & (angle == angle.min(dim=1, keepdim=True).values)
    still = torch.linalg.norm(true_end, dim=-1) < _STILL_M
    within |= still[:, None]
    return ade.masked_fill(~within, float("inf")).argmin(dim=1)


def mtp_loss(
    raw: torch.Tensor,
    logits: torch.Tensor,
    future: torch.Tensor,
    valid: torch.Tensor,
    config: MTPConfig,
    weights: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """MTP's training loss (module docstring).

    Args:
        raw: the network's trajectory output (B, M, T, 5).
        logits: its mode logits (B, M).
        future: (B, T, 2) true future positions in the actor frame.
        valid: (B, T) their validity; samples without a valid step contribute nothing.
        config: the output layout and loss settings.
        weights: optional (B,) sample weights (stopped actors are down-weighted).

    Returns:
        The scalar loss, the per-sample NLL (B,) (mean over valid steps) and the chosen
        modes (B,).
    """
    mean, sigma, rho = decode(raw, config)
    modes = assign_modes(mean.detach(), future, valid, config.mode_angle_rad)
    pick = modes.view(-1, 1, 1, 1)
    m_mean = mean.gather(1, pick.expand(-1, 1, *mean.shape[2:])).squeeze(1)
    m_sigma = sigma.gather(1, pick.expand(-1, 1, *sigma.shape[2:])).squeeze(1)
    m_rho = rho.gather(1, modes.view(-1, 1, 1).expand(-1, 1, rho.shape[2])).squeeze(1)
    w_t = valid.to(raw.dtype)
    nll = (gaussian_nll(m_mean, m_sigma, m_rho, future) * w_t).sum(-1)
    steps = w_t.sum(-1)
    nll = nll / steps.clamp(min=1)
    ce = F.cross_entropy(logits, modes, reduction="none")
    w = (steps > 0).to(raw.dtype)
    if weights is not None:
        w = w * weights.to(raw.dtype)
    per_sample = nll + config.mode_loss_weight * ce
    loss = (per_sample * w).sum() / w.sum().clamp(min=1e-6)
    return loss, nll.detach(), modes
