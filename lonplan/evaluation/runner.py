"""The paper's evaluation (section IV-B, Table I, Figures 5-6) over a set of scenes, resumable.

``evaluate(source, out_dir, config)`` scores every method of ``config.methods`` on the same
actor-frames of every scene under ``source`` and writes:

- ``DIR/evaluation.json``: the settings and the scene list (a rerun with other settings in
  the same folder is refused, so parts of different runs never mix);
- ``DIR/parts/<scene>.npz``: per scene, the scores of each actor-frame
  (:class:`~lonplan.evaluation.summary.ScoredFrames`) and the grids of a few actor-frames
  for the heatmap figure, written atomically, so that a killed run resumes at the first
  missing part, and ``shard=(i, n)`` (every n-th scene from the i-th) lets several processes
  or machines share the scenes;
- ``DIR/metrics.json`` once every part exists (:func:`aggregate`): per method the
  likelihoods, PR-AUC, soft-IoU, Brier score and ECE with 95 % scene-bootstrap intervals,
  positive likelihood per second, modes per range, reliability curve; paired differences
  ``lon - other``; the same split by intersection / not
  (:func:`~lonplan.evaluation.summary.summarize`).

The figures (heatmaps as the paper's Figure 5, per-second likelihood and modes as Figure 6,
reliability) are drawn from these files by :mod:`lonplan.viz.evaluation_plot` (the CLI does
both steps).

Actor-frames (paper IV-A, "moving vehicles within 50 m of the SDV observed for at least the
full horizon"), per scene:

- steps ``t`` every ``frame_stride_s`` (1 Hz by default; 0.1 s apart frames are nearly
  copies), from the first step with ``min_history_s`` of history to the last from which the
  whole horizon is still in the scene;
- actors of the vehicle kinds (vehicle, bus, motorcyclist), not the SDV, with speed >
  ``min_speed_mps`` at t, observed at every step of ``[t - min_history_s, t + horizon_s]``
  (the history lets the UKF and MTP see the motion), and within ``max_sdv_distance_m`` of
  the SDV at t (scenes without an SDV: no distance condition);
- at most ``max_frames_per_scene`` of them (evenly spread over the scene's list) if set.

Per actor-frame, on the actor-centred grid (150 m x 150 m of 1 m, +x along the heading):
the ground truth is the swept footprint over ``[t, t + H]``
(:func:`~lonplan.grid.ground_truth_grid`), the footprint at each whole second
(:func:`~lonplan.grid.footprint_at_times`) serves the per-second positive likelihood; a
:class:`PathOccupancy` becomes a grid by :func:`~lonplan.grid.path_occupancy_grid`, a
:class:`TrajectoryMixture` by Monte Carlo (:func:`~lonplan.grid.mixture_occupancy`,
``mc_samples`` samples, seeded from the scene, actor, step and method, so that every rerun,
shard and worker count gives the same numbers). An actor-frame a method does not serve is
scored on an all-zero grid and counted in ``n_missing``.

"In an intersection" (for the split): the actor's recorded centre lies inside a lane
flagged ``is_intersection`` at some step of ``[t, t + H]``, i.e. it drives through (or
into) a junction within the horizon.

Shapes: M methods, F actor-frames, S seconds, G stored heatmap frames, H x W grid cells.
"""

from __future__ import annotations

import functools
import json
import math
import os
import re
import warnings
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely
from tqdm import tqdm

from lonplan.errors import ConfigError, DataFormatError
from lonplan.evaluation.metrics import ArcGeometry
from lonplan.evaluation.summary import (
    CALIBRATION_BINS,
    CALIBRATION_MIN_P,
    ScoredFrames,
    score_grids,
    summarize,
)
from lonplan.grid import (
    GridSpec,
    footprint_at_times,
    ground_truth_grid,
    mixture_occupancy,
    path_occupancy_grid,
)
from lonplan.io.atomic import atomic_path, write_text_atomic
from lonplan.io.sources import Layout, Source, find_sources
from lonplan.predictors.mixture import TrajectoryMixture
from lonplan.predictors.path_occupancy import PathOccupancy
from lonplan.predictors.registry import PREDICTORS, Predictor, get_predictor
from lonplan.scene import ActorKind, Scene

MANIFEST = "evaluation.json"
METRICS = "metrics.json"
PARTS = "parts"
FORMAT_VERSION = 1
EVAL_KINDS: frozenset[ActorKind] = frozenset(
    {ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST}
)
"""Actor kinds evaluated (the paper's "vehicles")."""


@dataclass(frozen=True)
class EvaluationConfig:
    """Settings of one evaluation run (every field changes the numbers; the manifest keeps them).

    Attributes:
        horizon_s: prediction horizon H (one LON predicts 3, 6 and 9 s).
        methods: predictor names (:data:`lonplan.predictors.registry.PREDICTORS`), in the
            order of the tables.
        mc_samples: Monte Carlo samples N per mixture (paper: 1000).
        frame_stride_s: spacing of the evaluated steps (1 Hz).
        max_frames_per_scene: at most this many actor-frames per scene, evenly spread; None:
            all.
        max_sdv_distance_m: actors within this distance of the SDV (paper: 50 m).
        min_speed_mps: moving actors only (paper: 0.5 m/s).
        min_history_s: the actor is observed this long before t.
        grid_size_m / grid_resolution_m: the actor-centred grid (paper: 150 m, 1 m).
        heatmap_frames_per_scene: actor-frames per scene whose grids are kept for the
            heatmap figure (in-intersection ones first).
        model_path: LON checkpoint (None: shipped).
        mtp_model_path: MTP checkpoint (None: shipped).
    """

    horizon_s: float = 9.0
    methods: tuple[str, ...] = ("lon", "mtp", "ukf")
    mc_samples: int = 1000
    frame_stride_s: float = 1.0
    max_frames_per_scene: int | None = None
    max_sdv_distance_m: float = 50.0
    min_speed_mps: float = 0.5
    min_history_s: float = 1.0
    grid_size_m: float = 150.0
    grid_resolution_m: float = 1.0
    heatmap_frames_per_scene: int = 2
    model_path: str | None = None
    mtp_model_path: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "methods", tuple(self.methods))
        for name in ("model_path", "mtp_model_path"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, str(value))
        if not self.methods:
            raise ConfigError("EvaluationConfig.methods is empty: name at least one method")
        unknown = [m for m in self.methods if m not in PREDICTORS]
        if unknown:
            raise ConfigError(
                f"EvaluationConfig.methods: unknown {unknown}; choose from {sorted(PREDICTORS)}"
            )
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"EvaluationConfig.methods has duplicates: {self.methods}")
        for name in ("horizon_s", "frame_stride_s", "grid_size_m", "grid_resolution_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"EvaluationConfig.{name} must be > 0, got {value}")
        for name in ("max_sdv_distance_m", "min_speed_mps", "min_history_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"EvaluationConfig.{name} must be >= 0, got {value}")
        if int(self.mc_samples) != self.mc_samples or self.mc_samples < 1:
            raise ConfigError(f"EvaluationConfig.mc_samples must be >= 1, got {self.mc_samples}")
        if self.max_frames_per_scene is not None and self.max_frames_per_scene < 1:
            raise ConfigError(
                f"EvaluationConfig.max_frames_per_scene must be >= 1 or None, got "
                f"{self.max_frames_per_scene}"
            )
        if self.heatmap_frames_per_scene < 0:
            raise ConfigError(
                f"EvaluationConfig.heatmap_frames_per_scene must be >= 0, got "
                f"{self.heatmap_frames_per_scene}"
            )
        GridSpec.actor_centred((0.0, 0.0), 0.0, self.grid_size_m, self.grid_resolution_m)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready settings."""
        out = asdict(self)
        out["methods"] = list(self.methods)
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> EvaluationConfig:
        """Inverse of :meth:`to_json`."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise DataFormatError(f"evaluation settings have unknown fields {unknown}")
        values = dict(data)
        values["methods"] = tuple(values.get("methods", cls.methods))
        return cls(**values)

    @property
    def times_s(self) -> npt.NDArray[np.float64]:
        """(S,) whole seconds 1 .. floor(H) of the per-second positive likelihood."""
        return np.arange(1, math.floor(self.horizon_s + 1e-9) + 1, dtype=np.float64)

    def predictor_kwargs(self, name: str) -> dict[str, Any]:
        """Keywords of :func:`~lonplan.predictors.registry.get_predictor` for ``name``."""
        if name == "lon" and self.model_path is not None:
            return {"model_path": self.model_path}
        if name == "mtp" and self.mtp_model_path is not None:
            return {"model_path": self.mtp_model_path}
        return {}


def check_model_paths(config: EvaluationConfig) -> None:
    """:class:`ConfigError` where a named checkpoint does not exist (checked before any work).

    Without importing torch: the checkpoints themselves are read by the workers.
    """
    for name, path in (("lon", config.model_path), ("mtp", config.mtp_model_path)):
        if name in config.methods and path is not None and not Path(path).is_file():
            raise ConfigError(f"{name} checkpoint {path!r} does not exist")


# --- actor-frames ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ActorFrame:
    """One evaluated actor-frame.

    Attributes:
        actor_id: the actor.
        t_index: the current step.
        in_intersection: it drives through a junction lane within the horizon.
    """

    actor_id: str
    t_index: int
    in_intersection: bool


def _intersection_flags(scene: Scene) -> npt.NDArray[np.bool_]:
    return np.array([lane.is_intersection for lane in scene.map.lanes.values()], dtype=bool)


def in_intersection(
    scene: Scene,
    actor_id: str,
    t_index: int,
    horizon_s: float,
    flags: npt.NDArray[np.bool_] | None = None,
) -> bool:
    """Whether the actor's recorded centre is inside a junction lane at a step of [t, t + H].

    Args:
        scene: the scene.
        actor_id: the actor.
        t_index: the current step.
        horizon_s: H.
        flags: ``is_intersection`` per lane in map order (computed if None).
    """
    flags = _intersection_flags(scene) if flags is None else flags
    if not flags.any():
        return False
    track = scene.track(actor_id)
    t = scene.check_t_index(t_index)
    end = min(t + scene.horizon_steps(horizon_s), scene.num_steps - 1)
    steps = np.arange(t, end + 1)
    steps = steps[track.valid[steps]]
    if len(steps) == 0:
        return False
    hits = scene.map.tree.query(shapely.points(track.xy_m[steps]), predicate="intersects")
    return bool(flags[hits[1]].any())


def _evenly(n: int, at_most: int) -> npt.NDArray[np.int64]:
    if n <= at_most:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, at_most)).astype(np.int64))


def select_actor_frames(scene: Scene, config: EvaluationConfig) -> list[ActorFrame]:
    """The actor-frames of a scene that the evaluation scores (see the module docstring)."""
    if scene.dt_s <= 0:
        return []
    steps = max(1, scene.horizon_steps(config.horizon_s))
    back = scene.horizon_steps(config.min_history_s)
    stride = max(1, scene.horizon_steps(config.frame_stride_s))
    sdv = scene.tracks.get(scene.sdv_id) if scene.sdv_id is not None else None
    flags = _intersection_flags(scene)
    picked: list[tuple[str, int]] = []
    for t in range(back, scene.num_steps - steps, stride):
        if sdv is not None and not sdv.valid[t]:
            continue
        for actor_id, track in scene.tracks.items():
            if track.kind not in EVAL_KINDS or actor_id == scene.sdv_id:
                continue
            if not track.valid[t - back : t + steps + 1].all():
                continue
            if track.speed_mps[t] <= config.min_speed_mps:
                continue
            if sdv is not None:
                if np.hypot(*(track.xy_m[t] - sdv.xy_m[t])) > config.max_sdv_distance_m:
                    continue
            picked.append((actor_id, t))
    if config.max_frames_per_scene is not None:
        picked = [picked[i] for i in _evenly(len(picked), config.max_frames_per_scene)]
    return [
        ActorFrame(a, t, in_intersection(scene, a, t, config.horizon_s, flags)) for a, t in picked
    ]


def _heatmap_choice(frames: list[ActorFrame], count: int) -> set[int]:
    """Frames whose grids are kept: in-intersection ones first, each group evenly spread."""
    inside = [i for i, f in enumerate(frames) if f.in_intersection]
    outside = [i for i, f in enumerate(frames) if not f.in_intersection]
    chosen = [inside[i] for i in _evenly(len(inside), count)]
    rest = count - len(chosen)
    if rest > 0:
        chosen += [outside[i] for i in _evenly(len(outside), rest)]
    return set(chosen)


# --- one scene ------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ScenePart:
    """Everything the evaluation keeps of one scene (one part file).

    Attributes:
        name: the part's name (from the source's file or folder name).
        scene_id: the scene's id.
        scores: the scored actor-frames.
        heat_index: (G,) frames (into ``scores``) whose grids are kept.
        heat_truth: (G, H, W) their ground truth.
        heat_grids: (M, G, H, W) float16 their predicted grids, per method.
        config: the settings it was computed with (JSON).
    """

    name: str
    scene_id: str
    scores: ScoredFrames
    heat_index: npt.NDArray[np.int64] = field(repr=False)
    heat_truth: npt.NDArray[np.bool_] = field(repr=False)
    heat_grids: npt.NDArray[np.float16] = field(repr=False)
    config: dict[str, Any] = field(repr=False)


def _seed(scene_id: str, actor_id: str, t: int, method: str) -> int:
    return zlib.crc32(f"{scene_id}/{actor_id}/{t}/{method}".encode())


def _grid_of(
    prediction: PathOccupancy | TrajectoryMixture | None,
    spec: GridSpec,
    config: EvaluationConfig,
    seed: int,
) -> npt.NDArray[np.float64] | None:
    if prediction is None:
        return None
    if isinstance(prediction, PathOccupancy):
        return path_occupancy_grid(spec, prediction).p
    if isinstance(prediction, TrajectoryMixture):
        return mixture_occupancy(spec, prediction, config.horizon_s, config.mc_samples, rng=seed).p
    raise TypeError(f"a predictor returned {type(prediction).__name__}")


def evaluate_scene(
    scene: Scene,
    config: EvaluationConfig,
    predictors: dict[str, Predictor] | None = None,
    name: str | None = None,
) -> ScenePart:
    """Score every method on the scene's actor-frames.

    Args:
        scene: the scene.
        config: the settings.
        predictors: method name -> predictor (None: built from ``config``, cached per
            process).
        name: the part's name (default: the scene id).

    Returns:
        The scene's part (scores and kept grids).
    """
    predictors = predictors if predictors is not None else _predictors(config)
    methods = config.methods
    frames = select_actor_frames(scene, config)
    heat = _heatmap_choice(frames, config.heatmap_frames_per_scene)
    times_s = config.times_s
    n = round(config.grid_size_m / config.grid_resolution_m)
    geometry = ArcGeometry.centered((n, n), config.grid_resolution_m, (0.0, 1.0))
    by_t: dict[int, list[int]] = {}
    for i, f in enumerate(frames):
        by_t.setdefault(f.t_index, []).append(i)
    parts: list[ScoredFrames] = []
    order: list[int] = []
    heat_truth: dict[int, npt.NDArray[np.bool_]] = {}
    heat_grids: dict[int, npt.NDArray[np.float16]] = {}
    for t, idx in by_t.items():
        ids = [frames[i].actor_id for i in idx]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            preds = {
                m: predictors[m].predict_all(scene, t, ids, horizon_s=config.horizon_s)
                for m in methods
            }
        grids = np.zeros((len(methods), len(idx), n, n))
        missing = np.zeros((len(methods), len(idx)), dtype=bool)
        truth = np.zeros((len(idx), n, n), dtype=bool)
        truth_t = np.zeros((len(idx), len(times_s), n, n), dtype=bool)
        for j, actor_id in enumerate(ids):
            track = scene.track(actor_id)
            spec = GridSpec.actor_centred(
                track.xy_m[t],
                float(track.heading_rad[t]),
                config.grid_size_m,
                config.grid_resolution_m,
            )
            truth[j] = ground_truth_grid(scene, actor_id, t, config.horizon_s, spec).p > 0.5
            truth_t[j] = footprint_at_times(scene, actor_id, t, times_s, spec)[0]
            for i, m in enumerate(methods):
                grid = _grid_of(
                    preds[m].get(actor_id), spec, config, _seed(scene.scene_id, actor_id, t, m)
                )
                if grid is None:
                    missing[i, j] = True
                else:
                    grids[i, j] = grid
            if idx[j] in heat:
                heat_truth[idx[j]] = truth[j].copy()
                heat_grids[idx[j]] = grids[:, j].astype(np.float16)
        parts.append(
            score_grids(
                methods,
                grids,
                truth,
                truth_t,
                geometry,
                times_s,
                [scene.scene_id] * len(idx),
                ids,
                [t] * len(idx),
                [frames[i].in_intersection for i in idx],
                missing=missing,
                num_bins=CALIBRATION_BINS,
                min_p=CALIBRATION_MIN_P,
            )
        )
        order.extend(idx)
    if parts:
        scores = ScoredFrames.concatenate(parts).select(np.argsort(order))
    else:
        scores = _empty_scores(methods, times_s, geometry)
    kept = sorted(heat)
    return ScenePart(
        name=name or scene.scene_id,
        scene_id=scene.scene_id,
        scores=scores,
        heat_index=np.asarray(kept, dtype=np.int64),
        heat_truth=(np.stack([heat_truth[i] for i in kept]) if kept else np.zeros((0, n, n), bool)),
        heat_grids=(
            np.stack([heat_grids[i] for i in kept], axis=1)
            if kept
            else np.zeros((len(methods), 0, n, n), np.float16)
        ),
        config=config.to_json(),
    )


def _empty_scores(
    methods: Sequence[str], times_s: npt.NDArray[np.float64], geometry: ArcGeometry
) -> ScoredFrames:
    return score_grids(
        methods,
        np.zeros((len(methods), 0, 1, 1)),
        np.zeros((0, 1, 1), bool),
        np.zeros((0, len(times_s), 1, 1), bool),
        geometry,
        times_s,
        [],
        [],
        [],
        [],
        num_bins=CALIBRATION_BINS,
        min_p=CALIBRATION_MIN_P,
    )


@functools.lru_cache(maxsize=4)
def _predictors(config: EvaluationConfig) -> dict[str, Predictor]:
    """One predictor per method, built once per process and settings (models load lazily)."""
    return {m: get_predictor(m, **config.predictor_kwargs(m)) for m in config.methods}


# --- part files -----------------------------------------------------------------------------------


def write_part(path: str | os.PathLike[str], part: ScenePart) -> Path:
    """Write a scene part atomically (``.npz``, no pickled objects)."""
    path = Path(path)
    arrays: dict[str, Any] = {f"scores__{k}": v for k, v in part.scores.to_arrays().items()}
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            format_version=np.asarray(FORMAT_VERSION),
            name=np.asarray(part.name),
            scene_id=np.asarray(part.scene_id),
            config=np.asarray(json.dumps(part.config, sort_keys=True)),
            heat_index=part.heat_index,
            heat_truth=part.heat_truth,
            heat_grids=part.heat_grids,
            **arrays,
        )
    return path


def read_part(path: str | os.PathLike[str]) -> ScenePart:
    """Read a part written by :func:`write_part`; :class:`DataFormatError` if it is not one."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            if int(data["format_version"]) != FORMAT_VERSION:
                raise DataFormatError(
                    f"{path}: part format {int(data['format_version'])}, expected {FORMAT_VERSION}"
                )
            scores = {k.removeprefix("scores__"): data[k] for k in data.files if "scores__" in k}
            return ScenePart(
                name=str(data["name"]),
                scene_id=str(data["scene_id"]),
                scores=ScoredFrames.from_arrays(scores, str(path)),
                heat_index=data["heat_index"],
                heat_truth=data["heat_truth"],
                heat_grids=data["heat_grids"],
                config=json.loads(str(data["config"])),
            )
    except (OSError, ValueError, KeyError) as exc:
        raise DataFormatError(f"{path}: not a readable evaluation part ({exc})") from exc


def part_names(sources: Sequence[Source]) -> list[str]:
    """A unique, file-safe part name per source (its folder or file name)."""
    names: list[str] = []
    seen: set[str] = set()
    for source in sources:
        base = source.path.stem if source.layout is Layout.COMMONROAD else source.path.name
        base = re.sub(r"[^A-Za-z0-9._-]+", "_", base) or "scene"
        name, k = base, 1
        while name in seen:
            k += 1
            name = f"{base}-{k}"
        seen.add(name)
        names.append(name)
    return names


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` -> (I, N) with 0 <= I < N; :class:`ConfigError` otherwise."""
    match = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text)
    if not match:
        raise ConfigError(f"--shard must be I/N (e.g. 0/4), got {text!r}")
    i, n = int(match.group(1)), int(match.group(2))
    if n < 1 or not 0 <= i < n:
        raise ConfigError(f"--shard I/N needs 0 <= I < N, got {text!r}")
    return i, n


# --- the run --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EvaluationRun:
    """What :func:`evaluate` did.

    Attributes:
        out_dir: the output folder.
        computed: parts computed by this call.
        existing: parts of this shard that were already there (resumed past).
        missing: parts of the whole run (all shards) still missing after this call.
        metrics: the aggregated metrics (``metrics.json``) if no part is missing, else None.
    """

    out_dir: Path
    computed: tuple[str, ...]
    existing: tuple[str, ...]
    missing: tuple[str, ...]
    metrics: dict[str, Any] | None


def _manifest(source: str, config: EvaluationConfig, sources: Sequence[Source]) -> dict[str, Any]:
    return {
        "format": "lonplan_evaluation",
        "format_version": FORMAT_VERSION,
        "source": source,
        "config": config.to_json(),
        "scenes": [
            {"name": name, "layout": s.layout.value, "path": str(s.path)}
            for name, s in zip(part_names(sources), sources, strict=True)
        ],
    }


def check_or_write_manifest(
    out: Path,
    manifest: dict[str, Any],
    name: str = MANIFEST,
    read: Callable[[Path], dict[str, Any]] | None = None,
    what: str = "an evaluation",
) -> None:
    """Write a run's manifest ``out/name``, or check that the one there matches it.

    A resumed run must have the same settings and scenes (:class:`ConfigError` if not);
    ``read`` reads and validates the manifest there (default: :func:`read_manifest`),
    ``what`` names the run in the errors.
    """
    path = out / name
    if path.exists():
        previous = (read or read_manifest)(out)
        if previous["config"] != manifest["config"]:
            raise ConfigError(f"{out}: holds {what} with other settings ({path}); use a new --out")
        if [s["name"] for s in previous["scenes"]] != [s["name"] for s in manifest["scenes"]]:
            raise ConfigError(f"{out}: holds {what} of other scenes ({path}); use a new --out")
        return
    write_text_atomic(path, json.dumps(manifest, indent=1) + "\n")


def read_manifest(out_dir: str | os.PathLike[str]) -> dict[str, Any]:
    """The run's ``evaluation.json``; :class:`DataFormatError` if there is none."""
    path = Path(out_dir) / MANIFEST
    try:
        data: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataFormatError(f"{path}: no readable evaluation manifest ({exc})") from exc
    if data.get("format") != "lonplan_evaluation":
        raise DataFormatError(f"{path}: not a lonplan evaluation manifest")
    return data


def run_scene_parts(
    sources: Sequence[Source],
    names: Sequence[str],
    part_dir: Path,
    config: Any,
    shard: tuple[int, int],
    job: Callable[[tuple[Source, Path, str, Any]], tuple[str, int]],
    init_worker: Callable[[], None],
    workers: int,
    desc: str,
    progress: bool,
    on_part: Callable[[str, int], None] | None,
) -> tuple[list[str], list[str]]:
    """Compute this shard's missing per-scene parts, in this process or a spawned pool.

    Shared by the grid evaluation and the trajectory evaluation: a part whose file exists
    is skipped (resume); ``job((source, part path, name, config))`` writes one part and
    returns (name, actor-frames).

    Returns:
        The names computed now and the names found already done.
    """
    i, n = shard
    mine = list(range(i, len(sources), n))
    existing = [names[k] for k in mine if (part_dir / f"{names[k]}.npz").exists()]
    done_names = set(existing)
    jobs = [
        (sources[k], part_dir / f"{names[k]}.npz", names[k], config)
        for k in mine
        if names[k] not in done_names
    ]
    computed: list[str] = []
    frames_total = 0
    bar = tqdm(total=len(jobs), desc=desc, unit="scene", disable=not progress)

    def done(name: str, count: int) -> None:
        nonlocal frames_total
        computed.append(name)
        frames_total += count
        bar.set_postfix(actor_frames=frames_total)
        bar.update()
        if on_part is not None:
            on_part(name, count)

    try:
        if workers > 1 and len(jobs) > 1:
            with ProcessPoolExecutor(
                max_workers=min(workers, len(jobs)),
                mp_context=get_context("spawn"),
                initializer=init_worker,
            ) as pool:
                futures = [pool.submit(job, j) for j in jobs]
                for future in as_completed(futures):
                    done(*future.result())
        else:
            for j in jobs:
                done(*job(j))
    finally:
        bar.close()
    return computed, existing


def _job(job: tuple[Source, Path, str, EvaluationConfig]) -> tuple[str, int]:
    source, path, name, config = job
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        scene = source.read()
        part = evaluate_scene(scene, config, name=name)
    write_part(path, part)
    return name, part.scores.num_frames


def _init_worker() -> None:
    # One thread per worker process: W workers already use W cores (set before torch loads).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")


def evaluate(
    source: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    config: EvaluationConfig = EvaluationConfig(),
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    progress: bool = True,
    num_resamples: int = 1000,
    seed: int = 0,
    on_part: Callable[[str, int], None] | None = None,
) -> EvaluationRun:
    """Evaluate (or resume evaluating) ``config.methods`` on the scenes under ``source``.

    Args:
        source: a folder or file that :func:`~lonplan.io.find_sources` reads.
        out_dir: the run's folder (see the module docstring for its files).
        config: the settings.
        workers: processes (spawned; 1: in this process).
        shard: (i, n): this call computes the scenes i, i + n, i + 2n, ... of the sorted list.
        progress: show a progress bar over scenes.
        num_resamples: scene-bootstrap resamples of the aggregation.
        seed: seed of the bootstrap.
        on_part: called with (part name, actor-frames) after each part is written.

    Returns:
        What was computed and, once every part of every shard exists, the metrics (written
        to ``DIR/metrics.json``).
    """
    check_model_paths(config)
    i, n = shard
    if n < 1 or not 0 <= i < n:
        raise ConfigError(f"shard must be (i, n) with 0 <= i < n, got {shard}")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    out = Path(out_dir)
    sources = find_sources(source)
    manifest = _manifest(str(source), config, sources)
    out.mkdir(parents=True, exist_ok=True)
    check_or_write_manifest(out, manifest)
    names = part_names(sources)
    part_dir = out / PARTS
    computed, existing = run_scene_parts(
        sources,
        names,
        part_dir,
        config,
        (i, n),
        _job,
        _init_worker,
        workers,
        "evaluate",
        progress,
        on_part,
    )
    missing = tuple(name for name in names if not (part_dir / f"{name}.npz").exists())
    metrics = None if missing else aggregate(out, num_resamples=num_resamples, seed=seed)
    return EvaluationRun(out, tuple(computed), tuple(existing), missing, metrics)


def load_parts(out_dir: str | os.PathLike[str]) -> list[ScenePart]:
    """Every part of the run, in the manifest's scene order.

    Raises:
        DataFormatError: a part is missing or was computed with other settings.
    """
    out = Path(out_dir)
    manifest = read_manifest(out)
    names = [s["name"] for s in manifest["scenes"]]
    paths = [out / PARTS / f"{name}.npz" for name in names]
    absent = [p.name for p in paths if not p.exists()]
    if absent:
        shown = ", ".join(absent[:5]) + (" ..." if len(absent) > 5 else "")
        raise DataFormatError(
            f"{out}: {len(absent)} of {len(paths)} parts are missing ({shown}); run the missing "
            "shards (or the same evaluate command again to resume), or copy their parts here"
        )
    parts = [read_part(p) for p in paths]
    for p, part in zip(paths, parts, strict=True):
        if part.config != manifest["config"]:
            raise DataFormatError(f"{p}: was computed with other settings than {out / MANIFEST}")
    return parts


def _json_safe(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def aggregate(
    out_dir: str | os.PathLike[str], num_resamples: int = 1000, seed: int = 0
) -> dict[str, Any]:
    """Aggregate every part of a run into ``DIR/metrics.json`` (NaN written as null).

    Parts of shards computed elsewhere can be copied into ``DIR/parts`` first (their
    settings must match the manifest's).

    Returns:
        The metrics (:func:`~lonplan.evaluation.summary.summarize` plus the settings).
    """
    out = Path(out_dir)
    manifest = read_manifest(out)
    parts = load_parts(out)
    config = EvaluationConfig.from_json(manifest["config"])
    frames = ScoredFrames.concatenate([p.scores for p in parts])
    summary = summarize(frames, num_resamples=num_resamples, seed=seed)
    metrics = _json_safe(
        {
            "format": "lonplan_evaluation_metrics",
            "source": manifest["source"],
            "config": manifest["config"],
            "horizon_s": config.horizon_s,
            **summary,
        }
    )
    write_text_atomic(out / METRICS, json.dumps(metrics, indent=1) + "\n")
    return dict(metrics)


__all__ = [
    "METRICS",
    "ActorFrame",
    "EvaluationConfig",
    "EvaluationRun",
    "ScenePart",
    "aggregate",
    "evaluate",
    "evaluate_scene",
    "in_intersection",
    "load_parts",
    "parse_shard",
    "part_names",
    "read_manifest",
    "read_part",
    "select_actor_frames",
    "write_part",
]
