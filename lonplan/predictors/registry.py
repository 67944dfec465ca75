"""One predictor interface and a registry of the implementations, chosen by name (DESIGN 7).

Every predictor answers :meth:`Predictor.predict_all` for one scene and step with a dict
actor id -> prediction, either a :class:`~lonplan.predictors.path_occupancy.PathOccupancy`
(LON) or a :class:`~lonplan.predictors.mixture.TrajectoryMixture` (MTP, UKF, constant
velocity, the recorded truth), so that the evaluation and the cost map score and draw all
of them with the same code.

Names (:data:`PREDICTORS`):

- ``"lon"``: LaneOccupancyNet (:func:`lonplan.models.inference.predict_all`); keyword
  ``model_path`` (None: the shipped LITE checkpoint) or ``model`` (a loaded model).
- ``"mtp"``: Multiple Trajectory Prediction, M = 3 modes
  (:func:`lonplan.models.mtp_inference.predict_mtp_all`); ``model_path`` or ``model``.
- ``"ukf"``: the unscented Kalman filter (:func:`lonplan.baselines.ukf.predict_ukf`);
  ``config`` (a :class:`~lonplan.config.UKFConfig`).
- ``"cv"``: constant velocity
  (:func:`lonplan.baselines.constant_velocity.predict_constant_velocity`);
  ``sigma_growth_mps``.
- ``"truth"``: the recorded future as a one-mode mixture with zero covariance, for sanity
  checks on logs (its Monte Carlo grid is the ground truth up to the headings, which follow
  the motion instead of the recorded boxes).

Which actors a predictor serves. ``actor_ids=None`` asks for every actor the predictor can
serve at ``t_index``; a list restricts that set, and actors of the list that it cannot serve
(LON: no candidate path or not a vehicle; UKF: too short a history; truth: not observed
through the horizon) are left out of the answer rather than raising, so that a caller asking
several predictors about the same actors gets each one's answer for the actors it serves.

Torch is imported only when a ``"lon"`` or ``"mtp"`` predictor first predicts (or loads its
model), never by importing this module; models load once per predictor object.
"""

from __future__ import annotations

import abc
import inspect
import math
import os
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from lonplan.config import UKF_TUNED, UKFConfig
from lonplan.errors import ConfigError, SceneError
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.scene import Scene

Prediction = PathOccupancy | TrajectoryMixture
"""What a predictor returns for one actor."""


class Predictor(abc.ABC):
    """Base class: a named predictor of every served actor of a scene at one step.

    Subclasses set :attr:`name` and implement :meth:`predict_all`.
    """

    name: ClassVar[str] = ""

    @abc.abstractmethod
    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Prediction]:
        """Predict the served actors at ``t_index`` (see the module docstring for which).

        Args:
            scene: the scene.
            t_index: the current step (negative counts from the end).
            actor_ids: restrict to these actors; None: every actor the predictor serves.
            horizon_s: the prediction horizon in seconds.

        Returns:
            Actor id -> :class:`PathOccupancy` or :class:`TrajectoryMixture`.
        """

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


def _subset(result: dict[str, Any], actor_ids: Sequence[str] | None) -> dict[str, Any]:
    if actor_ids is None:
        return result
    return {a: result[a] for a in actor_ids if a in result}


def _model_source(model_path: str | os.PathLike[str] | None, model: Any) -> None:
    if model_path is not None and model is not None:
        raise ConfigError("give model_path or model, not both")


class _LearnedPredictor(Predictor):
    """A torch model loaded on first use, asked about the vehicles valid at ``t_index``.

    Args:
        model_path: a checkpoint; None (and no ``model``) uses the shipped LITE one.
        model: an already loaded model.
    """

    def __init__(
        self, model_path: str | os.PathLike[str] | None = None, model: Any | None = None
    ) -> None:
        _model_source(model_path, model)
        self._path = model_path
        self._model = model

    @property
    def model(self) -> Any:
        """The loaded model (loaded on first use; this imports torch)."""
        if self._model is None:
            self._model = self._load(self._path)
        return self._model

    @abc.abstractmethod
    def _load(self, path: str | os.PathLike[str] | None) -> Any:
        """Load the checkpoint (None: the shipped one)."""

    @abc.abstractmethod
    def _predict(
        self, scene: Scene, t: int, ids: list[str] | None, horizon_s: float
    ) -> dict[str, Prediction]:
        """The model's batch prediction (``ids`` None: every actor it serves)."""

    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Prediction]:
        """The model's batch prediction for the served actors (vehicles valid at ``t_index``)."""
        from lonplan.models.inference import SERVED_KINDS

        t = scene.check_t_index(t_index)
        ids = None
        if actor_ids is not None:
            ids = [
                a
                for a in actor_ids
                if a in scene.tracks
                and scene.tracks[a].valid[t]
                and scene.tracks[a].kind in SERVED_KINDS
            ]
            if not ids:
                return {}
        return _subset(self._predict(scene, t, ids, horizon_s), actor_ids)


class LONPredictor(_LearnedPredictor):
    """LaneOccupancyNet: path occupancy along each served actor's candidate paths.

    Args:
        model_path: a LON checkpoint; None (and no ``model``) uses the shipped LITE model.
        model: an already loaded model (:func:`lonplan.models.inference.load_model`).
    """

    name = "lon"

    def _load(self, path: str | os.PathLike[str] | None) -> Any:
        from lonplan.models.inference import load_model

        return load_model(path)

    def _predict(
        self, scene: Scene, t: int, ids: list[str] | None, horizon_s: float
    ) -> dict[str, Prediction]:
        from lonplan.models.inference import predict_all

        return dict(predict_all(scene, t, self.model, horizon_s=horizon_s, actor_ids=ids))


class MTPPredictor(_LearnedPredictor):
    """Multiple Trajectory Prediction (Cui et al. 2019): an M = 3 mode trajectory mixture.

    Args:
        model_path: an MTP checkpoint; None (and no ``model``) uses the shipped one.
        model: an already loaded model (``lonplan.models.mtp_inference.load_mtp``).
    """

    name = "mtp"

    def _load(self, path: str | os.PathLike[str] | None) -> Any:
        from lonplan.models.mtp_inference import load_mtp

        return load_mtp(path)

    def _predict(
        self, scene: Scene, t: int, ids: list[str] | None, horizon_s: float
    ) -> dict[str, Prediction]:
        from lonplan.models.mtp_inference import predict_mtp_all

        return dict(predict_mtp_all(scene, t, self.model, horizon_s=horizon_s, actor_ids=ids))


class UKFPredictor(Predictor):
    """The UKF baseline (CTRA, M = 1); actors with too short a history are left out.

    Args:
        config: filter settings (default: :data:`lonplan.config.UKF_TUNED`, tuned on
            training scenes).
    """

    name = "ukf"

    def __init__(self, config: UKFConfig = UKF_TUNED) -> None:
        if not isinstance(config, UKFConfig):
            raise ConfigError(f"config must be a UKFConfig, got {type(config).__name__}")
        self.config = config

    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Prediction]:
        """:func:`~lonplan.baselines.ukf.predict_ukf` over the actors it can filter."""
        from lonplan.baselines.ukf import predict_ukf

        if actor_ids is None:
            return dict(predict_ukf(scene, t_index, None, horizon_s=horizon_s, config=self.config))
        # A named actor that the UKF cannot filter raises there, so name only those with the
        # history it needs (valid now, min_history_steps valid steps in the window).
        t = scene.check_t_index(t_index)
        lo = max(0, t - scene.horizon_steps(self.config.history_s))
        ids = [
            a
            for a in actor_ids
            if a in scene.tracks
            and scene.tracks[a].valid[t]
            and int(scene.tracks[a].valid[lo : t + 1].sum()) >= self.config.min_history_steps
        ]
        if not ids:
            return {}
        return dict(predict_ukf(scene, t, ids, horizon_s=horizon_s, config=self.config))


class ConstantVelocityPredictor(Predictor):
    """Constant velocity (M = 1), for planning comparisons.

    Args:
        sigma_growth_mps: growth of the position standard deviation (m per s of horizon);
            None: the baseline's default.
    """

    name = "cv"

    def __init__(self, sigma_growth_mps: float | None = None) -> None:
        from lonplan.baselines.constant_velocity import SIGMA_GROWTH_MPS

        value = SIGMA_GROWTH_MPS if sigma_growth_mps is None else float(sigma_growth_mps)
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"sigma_growth_mps must be >= 0, got {sigma_growth_mps}")
        self.sigma_growth_mps = value

    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Prediction]:
        """Constant-velocity mixtures of the actors observed at ``t_index``."""
        from lonplan.baselines.constant_velocity import predict_constant_velocity

        t = scene.check_t_index(t_index)
        ids = None
        if actor_ids is not None:
            ids = [a for a in actor_ids if a in scene.tracks and scene.tracks[a].valid[t]]
            if not ids:
                return {}
        result = predict_constant_velocity(
            scene, t, ids, horizon_s=horizon_s, sigma_growth_mps=self.sigma_growth_mps
        )
        return dict(result)


class TruthPredictor(Predictor):
    """The recorded future as a one-mode, zero-covariance mixture (logs only: a sanity check).

    Serves the actors observed at ``t_index`` and at every step of the horizon
    (``t_index + 1 .. t_index + round(horizon_s / dt)``, all inside the scene).
    """

    name = "truth"

    def predict_all(
        self,
        scene: Scene,
        t_index: int,
        actor_ids: Sequence[str] | None = None,
        horizon_s: float = 9.0,
    ) -> dict[str, Prediction]:
        """One mode per served actor: mean = the recorded positions, covariance 0."""
        t = scene.check_t_index(t_index)
        if not (math.isfinite(horizon_s) and horizon_s > 0):
            raise ConfigError(f"horizon_s must be > 0, got {horizon_s}")
        if scene.dt_s <= 0:
            raise SceneError(f"scene {scene.scene_id!r} has a single timestep: no future")
        steps = max(1, scene.horizon_steps(horizon_s))
        if t + steps >= scene.num_steps:
            return {}
        future = np.arange(t + 1, t + steps + 1)
        times_s = scene.timestamps_s[future] - scene.timestamps_s[t]
        ids = scene.track_ids if actor_ids is None else actor_ids
        out: dict[str, Prediction] = {}
        for actor_id in ids:
            track = scene.tracks.get(actor_id)
            if track is None or not (track.valid[t] and track.valid[future].all()):
                continue
            out[actor_id] = TrajectoryMixture(
                actor_id=actor_id,
                t_index=t,
                times_s=times_s,
                mean_m=track.xy_m[future][None].copy(),
                cov_m2=np.zeros((1, steps, 2, 2)),
                mode_prob=np.ones(1),
                start_xy_m=track.xy_m[t].copy(),
                start_heading_rad=float(track.heading_rad[t]),
                length_m=track.length_m,
                width_m=track.width_m,
            )
        return out


PREDICTORS: dict[str, type[Predictor]] = {
    cls.name: cls
    for cls in (LONPredictor, MTPPredictor, UKFPredictor, ConstantVelocityPredictor, TruthPredictor)
}
"""Name -> predictor class."""


def get_predictor(name: str, **kwargs: Any) -> Predictor:
    """A predictor by name (see :data:`PREDICTORS`), built with ``kwargs``.

    Raises:
        ConfigError: an unknown name, or keywords the predictor does not take.
    """
    cls = PREDICTORS.get(name)
    if cls is None:
        raise ConfigError(f"unknown predictor {name!r}; choose from {sorted(PREDICTORS)}")
    params = inspect.signature(cls.__init__).parameters
    unknown = sorted(k for k in kwargs if k not in params or k == "self")
    if unknown:
        takes = sorted(k for k in params if k != "self")
        raise ConfigError(f"predictor {name!r} takes no {unknown}; it takes {takes}")
    return cls(**kwargs)


def as_predictor(predictor: str | Predictor, **kwargs: Any) -> Predictor:
    """A :class:`Predictor` from a name (with ``kwargs``) or the object itself."""
    if isinstance(predictor, Predictor):
        if kwargs:
            raise ConfigError("keywords are only taken with a predictor name")
        return predictor
    if isinstance(predictor, str):
        return get_predictor(predictor, **kwargs)
    raise ConfigError(f"predictor must be a name or a Predictor, got {type(predictor).__name__}")


__all__ = [
    "PREDICTORS",
    "ConstantVelocityPredictor",
    "LONPredictor",
    "MTPPredictor",
    "Prediction",
    "Predictor",
    "TruthPredictor",
    "UKFPredictor",
    "as_predictor",
    "get_predictor",
]
