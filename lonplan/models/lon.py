"""LaneOccupancyNet (paper III-D-2, DESIGN section 6).

Scene features from a MobileNetV2-style backbone over the BEV raster (with the candidate path
in dark green); the concatenated [actor, path] features go through FC -> reshape to the
scene features' shape -> 1x1 conv and are *added* to them (the 2D fusion of FastMobileNet);
a second convolutional block and an FC block (2048, 1024 in ``PAPER``) give
``len(horizons_s) x K`` logits: K cells for each horizon, from one trunk.

Shapes: B batch, K cells, R = len(horizons_s), F = F_a + F_p feature count.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from lonplan.config import ModelConfig
from lonplan.features import ACTOR_FEATURES, PATH_FEATURES
from lonplan.models.mobilenet import ConvBNReLU, init_weights, make_divisible, stages

RASTER_PX = {"paper": 300, "lite": 120}


class LaneOccupancyNet(nn.Module):
    """Per-cell occupancy logits along one candidate path for each horizon.

    Args:
        config: architecture preset (``MODEL_PAPER`` or ``MODEL_LITE``).
        num_features: F, the length of the concatenated [actor, path] feature vector.
    """

    def __init__(
        self, config: ModelConfig, num_features: int = len(ACTOR_FEATURES) + len(PATH_FEATURES)
    ):
        super().__init__()
        self.config = config
        self.num_features = num_features
        size = RASTER_PX[config.raster]
        stem = make_divisible(32 * config.width_mult)
        body, c_scene = stages(stem, config.backbone, config.width_mult)
        self.backbone = nn.Sequential(ConvBNReLU(3, stem, stride=2), body)
        with torch.no_grad():
            h, w = self.backbone(torch.zeros(1, 3, size, size)).shape[-2:]
        self.scene_shape = (c_scene, int(h), int(w))
        self.project = nn.Linear(num_features, c_scene * int(h) * int(w))
        self.fuse = nn.Conv2d(c_scene, c_scene, kernel_size=1)
        head, c_head = stages(c_scene, config.head, config.width_mult)
        layers: list[nn.Module] = [head]
        if config.reduce_channels:
            layers.append(ConvBNReLU(c_head, config.reduce_channels, kernel=1))
            c_head = config.reduce_channels
        self.head = nn.Sequential(*layers)
        with torch.no_grad():
            out = self.head(torch.zeros(1, *self.scene_shape))
        flat = c_head if config.global_pool else int(out.numel())
        fc: list[nn.Module] = []
        for hidden in config.fc:
            fc += [nn.Dropout(config.dropout), nn.Linear(flat, hidden), nn.ReLU(inplace=True)]
            flat = hidden
        self.fc = nn.Sequential(*fc)
        self.out = nn.Linear(flat, len(config.horizons_s) * config.num_cells)
        init_weights(self)

    def forward(self, raster: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """Logits (B, R, K) from rasters (B, 3, H, W) in [0, 1] and features (B, F)."""
        return self.head_logits(self.encode(raster), features)

    def encode(self, raster: torch.Tensor) -> torch.Tensor:
        """Scene features (B, C, h, w) of rasters (B, 3, H, W): the backbone alone.

        Most of the network's work. Paths whose rasters are equal (they part beyond its
        view) share one encoding in inference; see :meth:`head_logits`.
        """
        return self.backbone(raster)

    def head_logits(self, scene: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """Logits (B, R, K) from scene features (B, C, h, w) (:meth:`encode`) and (B, F)."""
        projected = self.project(features).view(-1, *self.scene_shape)
        x = self.head(scene + self.fuse(projected))
        x = x.mean(dim=(2, 3)) if self.config.global_pool else x.flatten(1)
        logits = self.out(self.fc(x))
        return logits.view(-1, len(self.config.horizons_s), self.config.num_cells)


def masked_bce(
    logits: torch.Tensor, labels: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Sigmoid cross entropy averaged over cells with label >= 0 (paper III-D-3).

    Args:
        logits: (B, R, K) model outputs.
        labels: (B, R, K) in {-1, 0, 1}; -1 cells are ignored.
        weights: optional (B,) per-sample weights (stopped actors are down-weighted).

    Returns:
        The scalar loss: sum of weighted per-cell losses over the sum of their weights.
    """
    mask = (labels >= 0).to(logits.dtype)
    target = labels.clamp(min=0).to(logits.dtype)
    loss = F.binary_cross_entropy_with_logits(logits, target, reduction="none") * mask
    if weights is not None:
        w = weights.to(logits.dtype).view(-1, 1, 1)
        loss, mask = loss * w, mask * w
    return loss.sum() / mask.sum().clamp(min=1e-6)
