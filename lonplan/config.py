"""Frozen configuration dataclasses, with the paper's values as named presets.

Every stage reads its parameters from one of these; none takes loose keyword soups or
``dict[str, Any]``. ``PATHS_PAPER`` holds the values of paper section III-A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lonplan.errors import ConfigError


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


@dataclass(frozen=True)
class PathConfig:
    """Candidate lane paths and their cells (paper III-A, DESIGN section 4).

    Attributes:
        search_radius_m: lanes whose polygon lies within this distance of the actor's center
            start a candidate path (paper: 2 m).
        num_cells: cells per path, K (paper: 40).
        cell_length_m: arc length of one cell along the path's centerline (paper: 4.8 m).
        max_heading_diff_rad: a start lane whose direction at the actor's projection differs
            from the actor's heading by more than this is skipped (unless that leaves none).
        max_paths: cap on the number of paths per actor, so dense lane graphs stay bounded.
        vertices_per_cell_side: polygon vertices per cell side along the arc (curved cells).
    """

    search_radius_m: float = 2.0
    num_cells: int = 40
    cell_length_m: float = 4.8
    max_heading_diff_rad: float = math.pi / 2
    max_paths: int = 64
    vertices_per_cell_side: int = 5

    def __post_init__(self) -> None:
        _require(
            self.search_radius_m > 0, f"search_radius_m must be > 0, got {self.search_radius_m}"
        )
        _require(self.num_cells >= 1, f"num_cells must be >= 1, got {self.num_cells}")
        _require(self.cell_length_m > 0, f"cell_length_m must be > 0, got {self.cell_length_m}")
        _require(
            0 < self.max_heading_diff_rad <= math.pi,
            f"max_heading_diff_rad must be in (0, pi], got {self.max_heading_diff_rad}",
        )
        _require(self.max_paths >= 1, f"max_paths must be >= 1, got {self.max_paths}")
        _require(
            self.vertices_per_cell_side >= 2,
            f"vertices_per_cell_side must be >= 2, got {self.vertices_per_cell_side}",
        )

    @property
    def path_length_m(self) -> float:
        """Arc length covered by the K cells (192 m with the paper's values)."""
        return self.num_cells * self.cell_length_m


PATHS_PAPER = PathConfig()

HORIZONS_S: tuple[float, ...] = (3.0, 6.0, 9.0)
"""Prediction horizons of the paper (one model predicts all three)."""


@dataclass(frozen=True)
class ModelConfig:
    """LaneOccupancyNet architecture (paper III-D-2, DESIGN section 6).

    Attributes:
        name: preset name, stored in checkpoints.
        raster: raster preset the model reads (``"paper"`` or ``"lite"``).
        width_mult: MobileNetV2 channel multiplier of the backbone.
        backbone: inverted-residual stages (expansion, channels, repeats, stride) that give
            the scene features the 1D features are fused into.
        head: stages of the second convolutional block, after the fusion.
        reduce_channels: 1x1 convolution before flattening (0 = none); keeps the first FC
            layer of the ``PAPER`` preset at a trainable size.
        global_pool: average-pool the second block's output instead of flattening it.
        fc: hidden sizes of the fully connected block (paper: 2048, 1024).
        dropout: dropout before each hidden FC layer.
        num_cells: K, cells per path; the model outputs ``len(horizons_s) * K`` logits.
        horizons_s: horizons predicted by one trunk (3, 6 and 9 s).
    """

    name: str
    raster: str
    width_mult: float
    backbone: tuple[tuple[int, int, int, int], ...]
    head: tuple[tuple[int, int, int, int], ...]
    reduce_channels: int
    global_pool: bool
    fc: tuple[int, ...]
    dropout: float = 0.1
    num_cells: int = 40
    horizons_s: tuple[float, ...] = HORIZONS_S

    def __post_init__(self) -> None:
        _require(
            self.raster in ("paper", "lite"),
            f"raster must be 'paper' or 'lite', got {self.raster!r}",
        )
        _require(self.width_mult > 0, f"width_mult must be > 0, got {self.width_mult}")
        _require(len(self.backbone) > 0, "backbone needs at least one stage")
        _require(
            all(len(s) == 4 and min(s) >= 1 for s in (*self.backbone, *self.head)),
            "every stage is (expansion, channels, repeats, stride), each >= 1",
        )
        _require(0.0 <= self.dropout < 1.0, f"dropout must be in [0, 1), got {self.dropout}")
        _require(self.num_cells >= 1, f"num_cells must be >= 1, got {self.num_cells}")
        _require(len(self.horizons_s) >= 1 and min(self.horizons_s) > 0, "horizons_s must be > 0")


# MobileNetV2 (Sandler et al. 2018) stages up to stride 16, then the rest after the fusion.
MODEL_PAPER = ModelConfig(
    name="paper",
    raster="paper",
    width_mult=1.0,
    backbone=((1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 4, 2), (6, 96, 3, 1)),
    head=((6, 160, 3, 2), (6, 320, 1, 1)),
    reduce_channels=64,
    global_pool=False,
    fc=(2048, 1024),
)
MODEL_LITE = ModelConfig(
    name="lite",
    raster="lite",
    width_mult=0.5,
    backbone=((1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 2, 2), (6, 64, 2, 2)),
    head=((6, 96, 2, 2), (6, 160, 1, 1)),
    reduce_channels=0,
    global_pool=True,
    fc=(256, 128),
)


@dataclass(frozen=True)
class TrainConfig:
    """Optimization schedule (paper IV: Adam, 1e-4 decayed by 0.9 every 11,000 steps, 50k steps).

    Attributes:
        learning_rate: Adam's initial step size.
        decay_rate / decay_steps: the step size is multiplied by ``decay_rate`` every
            ``decay_steps`` steps (staircase, as in the paper).
        steps: default number of optimization steps.
        batch_size: samples (actor-frame x path) per step and process.
        weight_decay: L2 penalty (Adam's ``weight_decay``).
        stopped_weight: loss weight of samples whose actor is stopped (<= 0.5 m/s).
        val_every / checkpoint_every / log_every: in steps.
        grad_clip: maximum gradient norm.
    """

    learning_rate: float
    decay_rate: float
    decay_steps: int
    steps: int
    batch_size: int
    weight_decay: float = 0.0
    stopped_weight: float = 0.2
    val_every: int = 500
    checkpoint_every: int = 500
    log_every: int = 50
    grad_clip: float = 5.0

    def __post_init__(self) -> None:
        _require(self.learning_rate > 0, f"learning_rate must be > 0, got {self.learning_rate}")
        _require(0 < self.decay_rate <= 1, f"decay_rate must be in (0, 1], got {self.decay_rate}")
        _require(self.decay_steps >= 1 and self.steps >= 1, "decay_steps and steps must be >= 1")
        _require(self.batch_size >= 1, f"batch_size must be >= 1, got {self.batch_size}")
        _require(0 <= self.stopped_weight <= 1, "stopped_weight must be in [0, 1]")
        _require(
            min(self.val_every, self.checkpoint_every, self.log_every) >= 1,
            "intervals must be >= 1",
        )


TRAIN_PAPER = TrainConfig(
    learning_rate=1e-4, decay_rate=0.9, decay_steps=11_000, steps=50_000, batch_size=64
)
# Same staircase shape, compressed to what a CPU trains in well under an hour.
TRAIN_LITE = TrainConfig(
    learning_rate=1e-3, decay_rate=0.9, decay_steps=1_000, steps=8_000, batch_size=64
)


@dataclass(frozen=True)
class RasterConfig:
    """Bird's-eye-view scene rasters in the actor's frame (paper III-D-1a, DESIGN section 6).

    The raster is square: the actor faces up (towards row 0), ``ahead_m`` of road lie above
    its center and ``behind_m`` below, ``side_m`` on either side; so
    ``size_px * resolution_m == ahead_m + behind_m == 2 * side_m``.

    Attributes:
        resolution_m: metres per pixel (paper: 0.2).
        size_px: height and width of the raster in pixels, H = W (paper: 300).
        behind_m: extent behind the actor's center (paper: 10 m).
        ahead_m: extent ahead of the actor's center (paper: 50 m).
        side_m: extent to each side of the actor's center (paper: 30 m).
        history_s: other actors' boxes are drawn at every step of the last ``history_s``
            seconds, older ones dimmer (0 draws the current step only).
    """

    resolution_m: float = 0.2
    size_px: int = 300
    behind_m: float = 10.0
    ahead_m: float = 50.0
    side_m: float = 30.0
    history_s: float = 1.0

    def __post_init__(self) -> None:
        _require(
            math.isfinite(self.resolution_m) and self.resolution_m > 0,
            f"resolution_m must be > 0, got {self.resolution_m}",
        )
        _require(self.size_px >= 8, f"size_px must be >= 8, got {self.size_px}")
        _require(self.behind_m >= 0, f"behind_m must be >= 0, got {self.behind_m}")
        _require(self.ahead_m > 0, f"ahead_m must be > 0, got {self.ahead_m}")
        _require(self.side_m > 0, f"side_m must be > 0, got {self.side_m}")
        extent_m = self.size_px * self.resolution_m
        tol_m = 1e-6 * max(1.0, extent_m)
        _require(
            abs(self.ahead_m + self.behind_m - extent_m) <= tol_m,
            f"ahead_m + behind_m ({self.ahead_m} + {self.behind_m}) must equal "
            f"size_px * resolution_m ({self.size_px} * {self.resolution_m} = {extent_m})",
        )
        _require(
            abs(2.0 * self.side_m - extent_m) <= tol_m,
            f"2 * side_m ({2.0 * self.side_m}) must equal size_px * resolution_m ({extent_m})",
        )
        _require(
            math.isfinite(self.history_s) and self.history_s >= 0,
            f"history_s must be >= 0, got {self.history_s}",
        )

    @property
    def shape_px(self) -> tuple[int, int]:
        """(H, W) of the raster."""
        return self.size_px, self.size_px


RASTER_PAPER = RasterConfig()
"""The paper's rasters: 0.2 m/px, 300 x 300 px, 10 m behind, 50 m ahead, 30 m each side."""

RASTER_LITE = RasterConfig(resolution_m=0.5, size_px=120)
"""The same 60 m x 60 m extent at 0.5 m/px (120 x 120 px), for CPU training (LITE models)."""

RASTER_PRESETS: dict[str, RasterConfig] = {"paper": RASTER_PAPER, "lite": RASTER_LITE}
"""Raster presets by name (``ModelConfig.raster`` names one of these)."""


@dataclass(frozen=True)
class UKFConfig:
    """Unscented Kalman filter with the CTRA model (paper IV-B baseline, DESIGN section 7).

    State (n = 6): x, y (m), heading (rad), speed (m/s), yaw rate (rad/s), acceleration
    (m/s^2). Process noise is continuous white jerk along the heading and white yaw
    acceleration; ``lonplan.baselines.tune_ukf`` picks both densities on training scenes.

    Attributes:
        jerk_psd_m2_s5: spectral density of the white jerk driving the speed chain
            (position along the heading, speed, acceleration), in m^2/s^5.
        yaw_accel_psd_rad2_s3: spectral density of the white yaw acceleration driving the
            heading chain (heading, yaw rate), in rad^2/s^3.
        position_std_m / heading_std_rad / speed_std_mps: measurement noise (1 sigma).
        init_yaw_rate_std_radps / init_accel_std_mps2: prior spread of the two unmeasured
            states at the first observation (their prior mean is 0).
        use_heading / use_speed: update with the track's heading and speed, not only its
            position.
        alpha / beta / kappa: Merwe scaled sigma points (alpha = 1, beta = 2, kappa = 0 give
            non-negative weights, hence positive semi-definite covariances).
        history_s: the filter runs over the valid steps of the last ``history_s`` seconds.
        min_history_steps: actors with fewer valid steps in that window are not predicted.
        yaw_rate_eps_radps: below this |yaw rate| the straight-line (CTRV/CTRA zero-turn
            limit) formulas replace the turning ones.
        stop_at_zero_speed: predicted speed does not fall below 0 (a decelerating actor stops
            instead of reversing). Off by default: plain CTRA scored better on the real
            samples (the stop collapses the sigma points of every braking actor onto one
            point, an overconfident prediction when it does not stop).

    The defaults of the two densities are ``tune_ukf``'s choice on the real samples under
    ``tests/data`` (AV2 and CommonRoad, 256 moving-vehicle actor-frames, 1..9 s); the
    heading noise (0.3 rad) allows for box yaws that differ from the direction of motion.
    """

    jerk_psd_m2_s5: float = 0.3
    yaw_accel_psd_rad2_s3: float = 1e-4
    position_std_m: float = 0.3
    heading_std_rad: float = 0.3
    speed_std_mps: float = 0.5
    init_yaw_rate_std_radps: float = 0.2
    init_accel_std_mps2: float = 1.5
    use_heading: bool = True
    use_speed: bool = True
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    history_s: float = 3.0
    min_history_steps: int = 2
    yaw_rate_eps_radps: float = 1e-4
    stop_at_zero_speed: bool = False

    def __post_init__(self) -> None:
        for name in (
            "jerk_psd_m2_s5",
            "yaw_accel_psd_rad2_s3",
            "history_s",
            "yaw_rate_eps_radps",
        ):
            value = getattr(self, name)
            _require(math.isfinite(value) and value >= 0, f"{name} must be >= 0, got {value}")
        for name in (
            "position_std_m",
            "heading_std_rad",
            "speed_std_mps",
            "init_yaw_rate_std_radps",
            "init_accel_std_mps2",
            "alpha",
        ):
            value = getattr(self, name)
            _require(math.isfinite(value) and value > 0, f"{name} must be > 0, got {value}")
        _require(math.isfinite(self.beta), f"beta must be finite, got {self.beta}")
        _require(
            math.isfinite(self.kappa) and self.kappa > -6,
            f"kappa must be > -6 (n + kappa > 0 for the 6 states), got {self.kappa}",
        )
        _require(
            self.min_history_steps >= 1,
            f"min_history_steps must be >= 1, got {self.min_history_steps}",
        )


UKF_DEFAULT = UKFConfig()
"""The defaults; ``tune_ukf`` re-tunes the two process-noise densities on a training set."""
