"""Model checkpoints: state dict + config + normalization + format version, written atomically.

A checkpoint is a plain dict of tensors, strings, numbers, lists and dicts, so that it loads
with ``torch.load(..., weights_only=True)`` (no pickled code). Training checkpoints also hold
the optimizer, the step and the random state, so that a killed run resumes exactly.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lonplan.config import ModelConfig, MTPConfig
from lonplan.errors import CheckpointError, ConfigError
from lonplan.features import ACTOR_FEATURES, PATH_FEATURES, FeatureNormalizer
from lonplan.io.atomic import atomic_path

FORMAT_VERSION = 1


def config_to_dict(config: ModelConfig | MTPConfig) -> dict[str, Any]:
    """A model config as plain lists and numbers."""
    return {k: _plain(v) for k, v in dataclasses.asdict(config).items()}


def _plain(v: Any) -> Any:
    if isinstance(v, tuple | list):
        return [_plain(x) for x in v]
    return v


def config_from_dict(data: dict[str, Any], cls: type[Any] = ModelConfig) -> Any:
    """Inverse of :func:`config_to_dict` (nested lists back to tuples) for ``cls``."""

    def tup(v: Any) -> Any:
        return tuple(tup(x) for x in v) if isinstance(v, list) else v

    try:
        return cls(**{k: tup(v) for k, v in data.items()})
    except (TypeError, ConfigError) as exc:
        raise CheckpointError(f"model config in checkpoint is invalid ({exc})") from None


def save_checkpoint(
    path: str | os.PathLike[str],
    kind: str,
    model: torch.nn.Module,
    config: ModelConfig | MTPConfig,
    normalizer: FeatureNormalizer,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically; ``extra`` holds training state or a model card."""
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    payload: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "model_config": config_to_dict(config),
        "state_dict": state,
        "normalizer": {
            k: torch.from_numpy(np.asarray(v)) for k, v in normalizer.to_arrays().items()
        },
        "actor_features": list(ACTOR_FEATURES),
        "path_features": list(PATH_FEATURES),
        "extra": extra or {},
    }
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | os.PathLike[str], kind: str) -> dict[str, Any]:
    """Load and validate a checkpoint dict; :class:`CheckpointError` says what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: corrupt or truncated checkpoint ({exc})") from None
    except pickle.UnpicklingError as exc:  # a foreign object: weights_only refuses it
        raise CheckpointError(
            f"{path}: not a lonplan checkpoint ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(payload, dict) or "format_version" not in payload:
        raise CheckpointError(f"{path}: not a lonplan checkpoint (no format_version)")
    if payload["format_version"] != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format {payload['format_version']}, "
            f"this lonplan reads {FORMAT_VERSION}"
        )
    if payload.get("kind") != kind:
        raise CheckpointError(f"{path}: a {payload.get('kind')!r} checkpoint, expected {kind!r}")
    if payload.get("actor_features") != list(ACTOR_FEATURES) or payload.get(
        "path_features"
    ) != list(PATH_FEATURES):
        raise CheckpointError(
            f"{path}: trained with other features than this lonplan computes; retrain the model"
        )
    return payload


def load_state(path: str | os.PathLike[str], model: torch.nn.Module, state: dict[str, Any]) -> None:
    """Load a state dict into a model, turning shape or key mismatches into CheckpointError."""
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).splitlines()[0]
        raise CheckpointError(f"{path}: weights do not match the model ({first})") from None


def normalizer_from(payload: dict[str, Any], path: str | os.PathLike[str]) -> FeatureNormalizer:
    """The feature normalizer stored in a checkpoint."""
    try:
        return FeatureNormalizer.from_arrays(
            {k: v.numpy() for k, v in payload["normalizer"].items()}
        )
    except (KeyError, AttributeError, ConfigError) as exc:
        raise CheckpointError(f"{path}: bad normalization statistics ({exc})") from None
