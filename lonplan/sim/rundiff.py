"""Episode by episode: what changed between two closed-loop runs of the same traffic.

Runs are deterministic where the code computes the same (each episode in a fresh process),
so after a planner change ``lonplan simulate --diff OLD NEW`` names the episodes whose
outcome moved: the ones to trace. The compared values are the outcome a closed-loop table
is made of (progress, events, comfort, fallbacks, the handover); timings are not compared,
they vary with the machine's load.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from lonplan.sim.metrics import DERIVED, episode_value

DIFF_TOLERANCES: dict[str, float] = {
    "progress_m": 0.05,
    "at_fault_collisions": 0.0,
    "collisions": 0.0,
    "near_misses": 0.0,
    "near_misses_lanes": 0.0,
    "near_misses_both": 0.0,
    "min_ttc_s": 1e-3,
    "min_ttc_lanes_s": 1e-3,
    "comfort_step_share": 1e-6,
    "drivable_violation_steps": 0.0,
    "red_lights": 0.0,
    "fallback_cycles": 0.0,
    "cycles_with_trajectory": 0.0,
    "handover_wait_s": 1e-6,
    "route_overrides": 0.0,
}
"""Episode value -> the largest difference that still counts as the same (a value that one
of the two results lacks, written before it existed, is not compared)."""


@dataclass(frozen=True)
class EpisodeChange:
    """One episode whose outcome differs between the runs.

    Attributes:
        episode_id: the episode.
        changes: (value name, old value, new value) of each value beyond its tolerance, in
            :data:`DIFF_TOLERANCES` order; ``sdv_id`` first where the runs chose another SDV.
    """

    episode_id: str
    changes: tuple[tuple[str, Any, Any], ...]


@dataclass(frozen=True)
class RunDiff:
    """The episode-by-episode comparison of two runs.

    Attributes:
        common: episodes that both runs hold.
        changed: those of them whose outcome differs, by episode id.
        only_old: episodes of the old run alone.
        only_new: episodes of the new run alone.
    """

    common: int
    changed: tuple[EpisodeChange, ...]
    only_old: tuple[str, ...]
    only_new: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        """Plain JSON: the counts and every change."""
        return {
            "common": self.common,
            "changed": {
                c.episode_id: {k: {"old": old, "new": new} for k, old, new in c.changes}
                for c in self.changed
            },
            "only_old": list(self.only_old),
            "only_new": list(self.only_new),
        }


def diff_runs(
    old: Sequence[Mapping[str, Any]],
    new: Sequence[Mapping[str, Any]],
    tolerances: Mapping[str, float] = DIFF_TOLERANCES,
) -> RunDiff:
    """Compare two runs' episode results (``runner.load_episodes``) episode by episode.

    Args:
        old: the first run's episode results; each needs ``episode_id`` and the keys of
            ``tolerances`` (stored or :data:`lonplan.sim.metrics.DERIVED`).
        new: the second run's, alike.
        tolerances: value name -> largest absolute difference that counts as equal.
    """
    old_by_id = {str(e["episode_id"]): e for e in old}
    new_by_id = {str(e["episode_id"]): e for e in new}
    common = sorted(old_by_id.keys() & new_by_id.keys())
    changed = []
    for episode_id in common:
        a, b = old_by_id[episode_id], new_by_id[episode_id]
        changes: list[tuple[str, Any, Any]] = []
        if str(a.get("sdv_id")) != str(b.get("sdv_id")):
            changes.append(("sdv_id", a.get("sdv_id"), b.get("sdv_id")))
        for key, tolerance in tolerances.items():
            if key not in DERIVED and (key not in a or key not in b):
                continue
            x, y = episode_value(a, key), episode_value(b, key)
            if abs(x - y) > tolerance:
                changes.append((key, x, y))
        if changes:
            changed.append(EpisodeChange(episode_id, tuple(changes)))
    return RunDiff(
        common=len(common),
        changed=tuple(changed),
        only_old=tuple(sorted(old_by_id.keys() - new_by_id.keys())),
        only_new=tuple(sorted(new_by_id.keys() - old_by_id.keys())),
    )


def _fmt(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def diff_table(diff: RunDiff) -> str:
    """The comparison as text: one line per changed episode, then the counts."""
    lines = [
        f"{c.episode_id}  " + "; ".join(f"{k} {_fmt(x)} -> {_fmt(y)}" for k, x, y in c.changes)
        for c in diff.changed
    ]
    lines.append(f"{len(diff.changed)} of {diff.common} common episodes differ")
    for name, ids in (("old", diff.only_old), ("new", diff.only_new)):
        if ids:
            shown = ", ".join(ids[:5]) + (", ..." if len(ids) > 5 else "")
            lines.append(f"{len(ids)} episodes in the {name} run only: {shown}")
    return "\n".join(lines)
