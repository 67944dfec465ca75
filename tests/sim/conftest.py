"""Small closed-loop settings and a tiny SUMO network shared by the sim tests."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from lonplan.sim.episode import SimConfig

SHORT = {"network": "grid", "seed": 3, "warmup_s": 20.0, "history_s": 1.0, "duration_s": 2.0}
"""An episode of 2 s after 20 s of warm-up on a grid (a few seconds of wall time)."""


def short_config(**changes: object) -> SimConfig:
    """:data:`SHORT` with changes."""
    return SimConfig(**{**SHORT, "min_route_m": 80.0, **changes})  # type: ignore[arg-type]


@pytest.fixture(scope="session")
def grid_inputs(tmp_path_factory: pytest.TempPathFactory):
    """A grid episode's SUMO inputs (network, types, routes) and its lane map."""
    from lonplan.datagen.networks import NetworkKind
    from lonplan.errors import MapWarning
    from lonplan.io.sumo_net import read_sumo_net
    from lonplan.sim.sumo import ASSERTIVE, build_inputs

    inputs = build_inputs(3, 0, NetworkKind.GRID, 60.0, ASSERTIVE, tmp_path_factory.mktemp("grid"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MapWarning)
        lane_map = read_sumo_net(inputs.net_path)
    return inputs, lane_map


@pytest.fixture(scope="session")
def inputs_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A folder where the short episodes' networks and routes are built once."""
    return tmp_path_factory.mktemp("inputs")


@pytest.fixture(scope="session")
def sumo_trace(inputs_cache: Path):
    """A short episode with SUMO driving the SDV (its inputs built into the cache)."""
    from lonplan.sim.episode import run_episode

    return run_episode(short_config(predictor="sumo"), 0, inputs_cache=inputs_cache)


@pytest.fixture(scope="session")
def constant_speed_trace(inputs_cache: Path, sumo_trace):
    """The same episode with the SDV moved by lonplan along its route at 6 m/s."""
    from lonplan.sim.drivers import ConstantSpeedDriver
    from lonplan.sim.episode import run_episode

    config = short_config(predictor="constant_speed")
    return run_episode(config, 0, driver=ConstantSpeedDriver(6.0), inputs_cache=inputs_cache)


def episode_dir(path: Path) -> Path:
    return path / "episodes"


@pytest.fixture(scope="session")
def planner_trace(inputs_cache: Path, sumo_trace):
    """The same short episode with the SDV driven by the planner fed by constant velocity."""
    from lonplan.sim.episode import run_episode

    return run_episode(short_config(predictor="cv"), 0, inputs_cache=inputs_cache)
