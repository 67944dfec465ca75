"""Closed loop in SUMO (stage 11): the SDV driven by lonplan's planner, the rest by SUMO.

Public names (imported on first use, so that ``lonplan.sim.cli`` stays light):
:class:`SimConfig`, :func:`run_episode`, :class:`EpisodeTrace`, :func:`simulate`,
:func:`compare`, :func:`boxes_overlap`, :func:`time_to_collision`, :data:`NUPLAN_COMFORT`.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "SimConfig": "lonplan.sim.episode",
    "run_episode": "lonplan.sim.episode",
    "EpisodeTrace": "lonplan.sim.episode",
    "simulate": "lonplan.sim.runner",
    "RunSummary": "lonplan.sim.runner",
    "compare": "lonplan.sim.metrics",
    "compare_table": "lonplan.sim.metrics",
    "boxes_overlap": "lonplan.sim.boxes",
    "time_to_collision": "lonplan.sim.boxes",
    "NUPLAN_COMFORT": "lonplan.sim.comfort",
    "ComfortBounds": "lonplan.sim.comfort",
}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'lonplan.sim' has no attribute {name!r}")


__all__ = sorted(_LAZY)
