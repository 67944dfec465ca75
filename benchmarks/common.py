"""What every benchmark shares: settings, the real sources under tests/data, actor-frames."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmarks.harness import Budget
from lonplan.io.sources import Layout, Source, find_sources
from lonplan.scene import ActorKind, Scene

DATA_DIR = Path(__file__).resolve().parents[1] / "tests" / "data"
VEHICLE_KINDS = frozenset({ActorKind.VEHICLE, ActorKind.BUS, ActorKind.MOTORCYCLIST})
HORIZON_S = 6.0
FRAME_RATE_HZ = 1.0


@dataclass(frozen=True)
class Settings:
    """One run of the suite.

    Attributes:
        quick: a smoke-sized run (fewer repeats and actor-frames).
        data_dir: where the real sources are.
        lonplan: measurement budget of lonplan's callables.
        reference: measurement budget of the reference callables.
        max_actor_frames: actor-frames per source in ``paths_cells_labels`` (evenly spread
            over all candidates, so that the reference's nested loops fit the time budget).
    """

    quick: bool
    data_dir: Path
    lonplan: Budget
    reference: Budget
    max_actor_frames: int

    @classmethod
    def make(cls, quick: bool, data_dir: Path = DATA_DIR) -> Settings:
        """The quick or the full settings.

        The reference gets no warm-up run: it is timed right after lonplan's runs on the same
        case, so the libraries both use are imported and the files are in the page cache.
        """
        if quick:
            return cls(quick, data_dir, Budget(1, 3, 2, 4.0), Budget(0, 3, 2, 4.0), 12)
        return cls(quick, data_dir, Budget(1, 5, 3, 10.0), Budget(0, 3, 3, 15.0), 150)


def case_name(source: Source) -> str:
    """A short, stable name for a source: layout and scene folder or file."""
    name = source.path.stem if source.layout is Layout.COMMONROAD else source.path.name[:8]
    return f"{source.layout.value}:{name}"


def reader_missing(source: Source) -> str | None:
    """Why a source cannot be read here (its reader or library absent), or None."""
    needs = {
        Layout.AV2_SENSOR: ("lonplan.io.av2_sensor",),
        Layout.COMMONROAD: ("lonplan.io.commonroad", "commonroad"),
    }.get(source.layout, ())
    for module in needs:
        if importlib.util.find_spec(module) is None:
            return f"{case_name(source)}: skipped, {module} is not available"
    return None


def real_sources(data_dir: Path) -> tuple[list[Source], list[str]]:
    """The readable sources under ``data_dir`` and a note for each one skipped."""
    readable, skipped = [], []
    for source in find_sources(data_dir):
        why = reader_missing(source)
        if why is None:
            readable.append(source)
        else:
            skipped.append(why)
    return readable, skipped


def actor_frames(scene: Scene) -> list[tuple[str, int]]:
    """(actor id, t_index) of every vehicle observed at the frames sampled at 1 Hz."""
    step = max(1, round(1.0 / (FRAME_RATE_HZ * scene.dt_s))) if scene.dt_s > 0 else 1
    return [
        (tid, t)
        for t in range(0, scene.num_steps, step)
        for tid, track in scene.tracks.items()
        if track.kind in VEHICLE_KINDS and track.valid[t]
    ]


def evenly(items: list[tuple[str, int]], at_most: int) -> list[tuple[str, int]]:
    """At most ``at_most`` items spread evenly over the list (all of them if fewer)."""
    if len(items) <= at_most:
        return items
    picks = np.unique(np.round(np.linspace(0, len(items) - 1, at_most)).astype(int))
    return [items[i] for i in picks]
