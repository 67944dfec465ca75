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
            from the actor's heading by this or more is skipped (unless that leaves none).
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
class MTPConfig:
    """MTP, the multimodal trajectory baseline (Cui et al. 2019; DESIGN section 7).

    The same MobileNetV2-style backbone as LaneOccupancyNet over the same raster, without the
    candidate path; the actor features are concatenated after pooling (as in the MTP paper).
    Each of the M modes predicts, every ``dt_s`` up to ``horizon_s``, a bivariate Gaussian
    (mean, sigma_x, sigma_y, rho) in the actor frame; a mode logit per mode.

    Attributes:
        name / raster / width_mult / backbone / head / fc / dropout: as in
            :class:`ModelConfig` (the convolutional stages run back to back, then global
            average pooling).
        num_modes: M.
        horizon_s / dt_s: prediction horizon and step.
        mode_angle_rad: modes whose final point lies within this angle of the true final
            point (seen from the actor) are the candidates; the nearest of them (mean
            displacement) is the mode the loss trains. None within it: the smallest angle.
        mode_loss_weight: weight of the mode cross entropy beside the Gaussian NLL.
        min_sigma_m: floor of the predicted standard deviations.
        position_scale_m: metres per unit of the network's mean output (keeps outputs O(1)).
    """

    name: str
    raster: str
    width_mult: float
    backbone: tuple[tuple[int, int, int, int], ...]
    head: tuple[tuple[int, int, int, int], ...]
    fc: tuple[int, ...]
    dropout: float = 0.1
    num_modes: int = 3
    horizon_s: float = 9.0
    dt_s: float = 0.1
    mode_angle_rad: float = math.pi / 6
    mode_loss_weight: float = 1.0
    min_sigma_m: float = 0.05
    position_scale_m: float = 10.0

    def __post_init__(self) -> None:
        _require(
            self.raster in ("paper", "lite"),
            f"raster must be 'paper' or 'lite', got {self.raster!r}",
        )
        _require(self.num_modes >= 1, f"num_modes must be >= 1, got {self.num_modes}")
        _require(
            self.horizon_s > 0 and self.dt_s > 0 and self.horizon_s >= self.dt_s,
            f"horizon_s ({self.horizon_s}) and dt_s ({self.dt_s}) must be > 0, horizon >= step",
        )
        _require(self.min_sigma_m > 0, f"min_sigma_m must be > 0, got {self.min_sigma_m}")
        _require(0 < self.mode_angle_rad <= math.pi, "mode_angle_rad must be in (0, pi]")

    @property
    def num_steps(self) -> int:
        """T, the predicted steps."""
        return round(self.horizon_s / self.dt_s)


MTP_LITE = MTPConfig(
    name="mtp_lite",
    raster="lite",
    width_mult=0.5,
    backbone=MODEL_LITE.backbone,
    head=MODEL_LITE.head,
    fc=(256, 256),
)
MTP_PAPER = MTPConfig(
    name="mtp_paper",
    raster="paper",
    width_mult=1.0,
    backbone=MODEL_PAPER.backbone,
    head=MODEL_PAPER.head,
    fc=(2048, 1024),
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
# MTP learns from frames (one sample per actor-frame, not per path): fewer samples per epoch.
TRAIN_MTP_LITE = TrainConfig(
    learning_rate=1e-3, decay_rate=0.9, decay_steps=500, steps=3_000, batch_size=64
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

UKF_TUNED = UKFConfig(jerk_psd_m2_s5=30.0, yaw_accel_psd_rad2_s3=0.01)
"""The evaluation's UKF: process noise tuned by :func:`lonplan.baselines.ukf.tune_ukf` on
training scenes of the shipped models' data (seed 1; never the held-out set). First 43
training scenes at 1 Hz on the default grid: the best pair was its corner (3.0, 3e-3), mean
NLL 12.21 nats; then 9 training scenes at 0.5 Hz on an extended grid, jerk (1, 3, 10, 30) x
yaw acceleration (1e-3, 3e-3, 1e-2, 3e-2, 0.1): best (30, 1e-2), NLL 10.27 (3,449 actor-frames;
the defaults (0.3, 1e-4) score 46.8 there). SUMO's junction turns and stops need the large
densities; the cost map keeps ``UKF_DEFAULT`` for pedestrians and cyclists."""


@dataclass(frozen=True)
class KinematicLimits:
    """Longitudinal and lateral limits of one actor kind, for timing its paths (DESIGN 9).

    A timed profile changes speed within the comfortable limits where that reaches the
    predicted reach in time, else within the maximum ones (a prediction of another road
    user, so plausible rather than extreme manoeuvres).

    Attributes:
        max_accel_mps2 / max_decel_mps2: largest acceleration / deceleration (braking, a
            positive number) along the path.
        max_jerk_mps3: largest |jerk| along the path.
        max_lat_accel_mps2: largest lateral acceleration; caps the speed on curves at
            sqrt(max_lat_accel_mps2 / |kappa|).
        max_speed_mps: the speed cap where the map has no speed limit.
        comfort_accel_mps2 / comfort_decel_mps2 / comfort_jerk_mps3: the comfortable
            limits, each at most its maximum.
    """

    max_accel_mps2: float
    max_decel_mps2: float
    max_jerk_mps3: float
    max_lat_accel_mps2: float
    max_speed_mps: float
    comfort_accel_mps2: float
    comfort_decel_mps2: float
    comfort_jerk_mps3: float

    def __post_init__(self) -> None:
        for name in (
            "max_accel_mps2",
            "max_decel_mps2",
            "max_jerk_mps3",
            "max_lat_accel_mps2",
            "max_speed_mps",
            "comfort_accel_mps2",
            "comfort_decel_mps2",
            "comfort_jerk_mps3",
        ):
            value = getattr(self, name)
            _require(math.isfinite(value) and value > 0, f"{name} must be > 0, got {value}")
        for what in ("accel_mps2", "decel_mps2", "jerk_mps3"):
            comfort, most = getattr(self, f"comfort_{what}"), getattr(self, f"max_{what}")
            _require(comfort <= most, f"comfort_{what} ({comfort}) must be <= max_{what} ({most})")


# max accel, decel, jerk, lateral accel, speed; comfortable accel, decel, jerk
LIMITS_VEHICLE = KinematicLimits(3.0, 6.0, 6.0, 3.0, 36.0, 1.5, 2.0, 2.0)
LIMITS_BUS = KinematicLimits(1.5, 4.0, 3.0, 2.0, 25.0, 1.0, 1.5, 1.0)
LIMITS_MOTORCYCLIST = KinematicLimits(4.0, 7.0, 10.0, 4.0, 40.0, 2.0, 2.5, 3.0)
LIMITS_CYCLIST = KinematicLimits(1.5, 3.0, 3.0, 2.5, 10.0, 0.8, 1.5, 1.5)
LIMITS_PEDESTRIAN = KinematicLimits(1.0, 2.0, 3.0, 2.0, 3.0, 0.5, 1.0, 1.5)


@dataclass(frozen=True)
class TimingConfig:
    """Timing of most likely paths along arc length with ruckig (DESIGN section 9).

    Attributes:
        limits: (actor kind value, limits) pairs; kinds not listed use ``"vehicle"``'s.
        speed_limit_factor: the lane speed limit times this is the speed cap (road users
            exceed limits a little; SUMO's speed factors spread about 10 % around 1).
        curvature_window_m: curvature is the heading change over +- this arc length
            (smooths the kinks of polyline joints).
        lateral_settle_s / lateral_settle_min_m: the actor's lateral offset from the path
            centerline decays smoothly to 0 over max(``lateral_settle_min_m``, current speed
            x ``lateral_settle_s``) of travel (a lane change onto a neighbour lane's path).
        min_speed_cap_mps: floor of the speed cap (ruckig needs a positive maximum).
    """

    limits: tuple[tuple[str, KinematicLimits], ...] = (
        ("vehicle", LIMITS_VEHICLE),
        ("bus", LIMITS_BUS),
        ("motorcyclist", LIMITS_MOTORCYCLIST),
        ("cyclist", LIMITS_CYCLIST),
        ("pedestrian", LIMITS_PEDESTRIAN),
    )
    speed_limit_factor: float = 1.2
    curvature_window_m: float = 5.0
    lateral_settle_s: float = 3.0
    lateral_settle_min_m: float = 5.0
    min_speed_cap_mps: float = 0.5

    def __post_init__(self) -> None:
        kinds = [k for k, _ in self.limits]
        _require("vehicle" in kinds, "limits must include 'vehicle' (the fallback)")
        _require(len(set(kinds)) == len(kinds), f"limits name a kind twice: {kinds}")
        for name in (
            "speed_limit_factor",
            "curvature_window_m",
            "lateral_settle_s",
            "lateral_settle_min_m",
            "min_speed_cap_mps",
        ):
            value = getattr(self, name)
            _require(math.isfinite(value) and value > 0, f"{name} must be > 0, got {value}")

    def limits_for(self, kind: str) -> KinematicLimits:
        """The limits of an actor kind (an ``ActorKind`` or its value)."""
        table = dict(self.limits)
        return table.get(str(getattr(kind, "value", kind)), table["vehicle"])


TIMING_DEFAULT = TimingConfig()
"""Limits by actor kind for timing predicted paths (plausible, not extreme, manoeuvres)."""


@dataclass(frozen=True)
class ReachLevels:
    """Where a most likely path's reaches are read (DESIGN section 9, ``lonplan.search``).

    Each reach is the last cell whose probability of being reached given the path is at
    least its level. If those probabilities were calibrated, the recorded position at the
    horizon would lie beyond the reach read at level x in a share x of the actor-frames;
    ``lonplan evaluate-trajectories`` measures that share over a grid of levels and reports
    the levels at which it is 0.5, 0.2 and 0.8 (its ``reach`` block).

    Attributes:
        nominal: the reach the timing puts the actor's center at (0.5: the median).
        late: the nearer reach of the late profile (0.8).
        early: the farther reach of the early profile (0.2); forks whose branches are all
            less likely than this to be reached are "beyond the reach" (search step 5).
    """

    nominal: float = 0.5
    late: float = 0.8
    early: float = 0.2

    def __post_init__(self) -> None:
        for name in ("nominal", "late", "early"):
            value = getattr(self, name)
            _require(
                isinstance(value, (int, float)) and math.isfinite(value) and 0 < value <= 1,
                f"ReachLevels.{name} must be in (0, 1], got {value}",
            )
        _require(
            self.early <= self.nominal <= self.late,
            f"ReachLevels need early <= nominal <= late, got {self.early}, {self.nominal}, "
            f"{self.late}",
        )

    @classmethod
    def parse(cls, text: str) -> ReachLevels:
        """From ``"NOMINAL,LATE,EARLY"`` (a command line's ``--reach-levels``)."""
        parts = text.split(",")
        try:
            values = [float(v) for v in parts]
        except ValueError:
            values = []
        _require(len(values) == 3, f"reach levels are NOMINAL,LATE,EARLY numbers, got {text!r}")
        return cls(*values)


REACH_LEVELS_DEFAULT = ReachLevels()
"""The design's levels: 0.5 (nominal), 0.8 (late), 0.2 (early)."""
REACH_LEVELS_SIM = ReachLevels(nominal=0.30, late=0.85, early=0.05)
"""Levels measured on simulation (``lonplan evaluate-trajectories`` at 9 s on 20 scenes of
``lonplan data generate --seed 3000 --network mixed``, 370 actor-frames): the recorded position
lies beyond the reach read at 0.30 / 0.85 / 0.05 in 50 / 80 / 20 % of the frames. On held-out
scenes they gave the brackets 68 % coverage (41 % at the design's levels; README). Not the
default: in closed loop (spider and grid) they cost the LON-fed planner 1.3 and 2.6 m of
progress, since its footprints span the wider bracket (README)."""
