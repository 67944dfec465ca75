"""Closed-loop runs: many episodes, resumable, sharded, in parallel; ``metrics.json``.

Layout of a run folder ``out`` (one per predictor; compare folders with
:func:`lonplan.sim.metrics.compare`):

- ``run.json``: the settings (:meth:`SimConfig.to_json`), SUMO's version (``sumo_version``:
  the ``sumo`` binary's, which builds the inputs) and API (``sumo_api``, and
  ``sumo_api_version``: the SUMO that simulates, libsumo's own where it is the API); a rerun
  with other settings on the same folder is refused.
- ``episodes/<episode_id>.json``: one result per finished episode
  (:func:`~lonplan.sim.metrics.episode_metrics` plus the settings), written atomically;
  a rerun skips every episode whose file exists. A failed episode leaves
  ``episodes/<episode_id>.error.txt`` instead (with the error) and is retried by a rerun.
- ``metrics.json``: ``{"settings", "aggregate", "episodes", "failed", ...}`` over every
  result file present (so the last shard to finish writes the whole run's), written
  atomically at the end of each call.
- ``strip_<episode_id>.png``: the image strip of the run's first episode (index
  ``strip_episode``), drawn by whoever runs it.

Shards: ``shard = (i, n)`` runs the episodes whose index is ``i`` modulo ``n`` (``0 <= i <
n``), so that ``n`` machines or processes can share a run folder. A call with more than
one episode to run runs each in a fresh process of a spawn-safe pool of ``workers``
processes (libsumo holds one simulation per process, and carries state from one simulation
to the next: grid episode 27's SDV was handed over at once after a dozen other episodes in
the same process, 2.3 s later in a fresh one); a lone episode runs in the calling process.
Scripts calling this with more than one episode should guard their entry point with
``if __name__ == "__main__":``. Episodes run on one torch thread, in the workers and in the
calling process alike, so that the results depend neither on ``workers`` nor on which
episodes ran before.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from lonplan.datagen.sumo_tools import sumo_version
from lonplan.errors import ConfigError
from lonplan.io.atomic import write_text_atomic
from lonplan.sim.episode import SETTINGS_BEFORE, SimConfig, run_episode
from lonplan.sim.metrics import (
    METRICS_FORMAT_VERSION,
    aggregate,
    episode_metrics,
    result_format_version,
)
from lonplan.sim.sumo import sumo_api, sumo_api_version

RUN_FILE = "run.json"
METRICS_FILE = "metrics.json"
EPISODES_DIR = "episodes"


@dataclass(frozen=True)
class RunSummary:
    """What :func:`simulate` did.

    Attributes:
        out: the run folder.
        ran: episode ids run by this call.
        skipped: episode ids already finished.
        failed: episode id -> error message, for the episodes that failed in this call.
        metrics: the contents of ``metrics.json``.
        elapsed_s: wall time of this call.
    """

    out: Path
    ran: tuple[str, ...]
    skipped: tuple[str, ...]
    failed: dict[str, str]
    metrics: dict[str, Any]
    elapsed_s: float


def parse_shard(text: str) -> tuple[int, int]:
    """``"I/N"`` -> (I, N) with 0 <= I < N.

    Raises:
        ConfigError: not of that form.
    """
    try:
        i_text, n_text = text.split("/")
        i, n = int(i_text), int(n_text)
    except ValueError:
        raise ConfigError(f"--shard must be I/N (e.g. 0/4), got {text!r}") from None
    if not 0 <= i < n:
        raise ConfigError(f"--shard I/N needs 0 <= I < N, got {text!r}")
    return i, n


def episode_path(out: Path, episode_id: str) -> Path:
    """Result file of an episode."""
    return out / EPISODES_DIR / f"{episode_id}.json"


def simulate(
    out_dir: str | os.PathLike[str],
    config: SimConfig,
    episodes: int,
    shard: tuple[int, int] = (0, 1),
    workers: int = 1,
    progress: bool = True,
    strip_episode: int | None = 0,
    inputs_cache: str | os.PathLike[str] | None = None,
) -> RunSummary:
    """Run episodes ``0 .. episodes - 1`` of ``config`` (this shard's) into ``out_dir``.

    Args:
        out_dir: the run folder (created).
        config: the settings.
        episodes: number of episodes of the whole run.
        shard: (i, n): this call runs the indices equal to i modulo n.
        workers: episodes run in parallel (processes).
        progress: show a progress bar.
        strip_episode: index of the episode whose image strip is drawn (None: none).
        inputs_cache: folder shared by the runs of a comparison where each episode's SUMO
            network and routes are built once (None: every run builds its own).

    Returns:
        The :class:`RunSummary`.

    Raises:
        ConfigError: bad arguments, or the folder holds a run with other settings.
    """
    started = time.perf_counter()
    if episodes < 0:
        raise ConfigError(f"episodes must be >= 0, got {episodes}")
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    i, n = shard
    if not 0 <= i < n:
        raise ConfigError(f"shard must satisfy 0 <= i < n, got {shard}")
    out = Path(out_dir).resolve()
    (out / EPISODES_DIR).mkdir(parents=True, exist_ok=True)
    _check_run(out, config)
    mine = [k for k in range(episodes) if k % n == i]
    done = [k for k in mine if episode_path(out, config.episode_id(k)).is_file()]
    todo = [k for k in mine if k not in set(done)]
    bar = tqdm(total=len(mine), initial=len(done), disable=not progress, desc="episodes")
    ran: list[str] = []
    failed: dict[str, str] = {}
    try:
        jobs = _jobs(config, out, todo, workers, strip_episode, inputs_cache)
        for episode_id, error, wall_s in jobs:
            if error:
                failed[episode_id] = error.strip().splitlines()[-1][:300]
            else:
                ran.append(episode_id)
            bar.set_postfix_str(f"{episode_id} {wall_s:.0f}s" + (" FAILED" if error else ""))
            bar.update(1)
    finally:
        bar.close()
    metrics = write_metrics(out, config)
    return RunSummary(
        out=out,
        ran=tuple(ran),
        skipped=tuple(config.episode_id(k) for k in done),
        failed=failed,
        metrics=metrics,
        elapsed_s=time.perf_counter() - started,
    )


def _jobs(
    config: SimConfig,
    out: Path,
    todo: list[int],
    workers: int,
    strip_episode: int | None,
    inputs_cache: str | os.PathLike[str] | None,
) -> Iterator[tuple[str, str, float]]:
    cache = None if inputs_cache is None else str(Path(inputs_cache).resolve())
    jobs = [(config, k, str(out), k == strip_episode, cache) for k in todo]
    if len(jobs) <= 1:
        with _one_torch_thread():
            for job in jobs:
                yield _episode_job(job)
        return
    # Each episode in a fresh process: libsumo carries state from one simulation to the next
    # in a process, and an episode's warm-up could come out otherwise after other episodes.
    context = multiprocessing.get_context("spawn")
    with context.Pool(
        min(workers, len(jobs)), initializer=_init_worker, maxtasksperchild=1
    ) as pool:
        yield from pool.imap_unordered(_episode_job, jobs)


@contextlib.contextmanager
def _one_torch_thread() -> Iterator[None]:
    """Run torch on one thread inside, the caller's thread count restored after.

    Episodes run on one torch thread wherever they run: the float sums of a prediction
    differ with the thread count, and a closed loop amplifies them (LON, episode 49 of the
    spider run: 125.7 m of progress on one thread, 138.9 m on two); on one thread
    everywhere, a run's results do not depend on ``workers``.
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _init_worker() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("MKL_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)  # as in the calling process (see _one_torch_thread)


def _episode_job(job: tuple[SimConfig, int, str, bool, str | None]) -> tuple[str, str, float]:
    """Run one episode and write its result; returns (id, error text or "", wall s)."""
    config, index, out_text, draw, cache = job
    out = Path(out_text)
    episode_id = config.episode_id(index)
    started = time.perf_counter()
    error_file = out / EPISODES_DIR / f"{episode_id}.error.txt"
    try:
        trace = run_episode(config, index, inputs_cache=cache)
        result = episode_metrics(trace, config)
        result["index"] = index
        result["format_version"] = METRICS_FORMAT_VERSION
        result["settings"] = config.to_json()
        if draw:
            from lonplan.sim.strip import plot_strip

            plot_strip(
                trace,
                trace.lane_map,
                out / f"strip_{episode_id}.png",
                title=f"{episode_id}, SDV {trace.sdv_id}, predictor {config.predictor}",
            )
    except Exception:  # recorded in the error file and reported; the run goes on
        text = traceback.format_exc()
        write_text_atomic(error_file, text)
        return episode_id, text, time.perf_counter() - started
    write_text_atomic(episode_path(out, episode_id), json.dumps(result, indent=1))
    error_file.unlink(missing_ok=True)
    return episode_id, "", time.perf_counter() - started


def load_episodes(out_dir: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Every episode result of a run folder, by episode id.

    Raises:
        ConfigError: a result of another metrics format (:data:`METRICS_FORMAT_VERSION`):
            its metrics do not mean the same.
    """
    folder = Path(out_dir) / EPISODES_DIR
    results = []
    for path in sorted(folder.glob("*.json")):
        result = json.loads(path.read_text())
        version = result_format_version(result)
        if version != METRICS_FORMAT_VERSION:
            raise ConfigError(
                f"{path}: metrics format {version}, this lonplan writes "
                f"{METRICS_FORMAT_VERSION}: run into a new folder"
            )
        results.append(result)
    return results


def write_metrics(out: Path, config: SimConfig) -> dict[str, Any]:
    """Write ``metrics.json`` over the result files present; returns its contents."""
    episodes = load_episodes(out)
    failed = sorted(
        p.name.removesuffix(".error.txt") for p in (out / EPISODES_DIR).glob("*.error.txt")
    )
    metrics = {
        "format": "lonplan_closed_loop",
        "format_version": METRICS_FORMAT_VERSION,
        "settings": config.to_json(),
        **_sumo_versions(),
        "aggregate": aggregate(episodes),
        "failed": failed,
        "episodes": episodes,
    }
    write_text_atomic(out / METRICS_FILE, json.dumps(metrics, indent=1))
    return metrics


def _check_run(out: Path, config: SimConfig) -> None:
    path = out / RUN_FILE
    settings = config.to_json()
    if path.is_file():
        try:
            old = {**SETTINGS_BEFORE, **json.loads(path.read_text()).get("settings", {})}
        except (OSError, json.JSONDecodeError, AttributeError):
            old = None
        if old is not None and old != settings:
            differ = {k: (old.get(k), v) for k, v in settings.items() if old.get(k) != v}
            shown = ", ".join(f"{k}: {a!r} there, {b!r} now" for k, (a, b) in differ.items())
            raise ConfigError(
                f"{out}: holds a closed-loop run with other settings ({shown}); "
                "use another folder or the same settings"
            )
    write_text_atomic(
        path,
        json.dumps({"settings": settings, **_sumo_versions()}, indent=1),
    )


def _sumo_versions() -> dict[str, str]:
    """The SUMO that built the inputs (the binary), the API, and the SUMO that simulated."""
    return {
        "sumo_version": sumo_version(),
        "sumo_api": sumo_api()[1],
        "sumo_api_version": sumo_api_version(),
    }
