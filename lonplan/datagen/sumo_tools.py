"""Finding and running the SUMO binaries and tools (netgenerate, randomTrips.py, sumo).

SUMO_HOME is taken from the ``eclipse-sumo`` Python package (``sumo.SUMO_HOME``) where it is
installed, else from the ``SUMO_HOME`` environment variable, else from the folder above a
``sumo`` binary on the PATH. Every run is a subprocess whose failure raises
:class:`SimulationError` with the tail of its stderr.
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from lonplan.errors import SimulationError

STDERR_TAIL_CHARS = 2000
"""How much of a failed run's stderr the error message quotes."""


def _exe(name: str) -> str:
    return name + (".exe" if sys.platform == "win32" else "")


def _candidate_homes() -> list[Path]:
    homes: list[Path] = []
    try:
        import sumo  # the eclipse-sumo wheel

        homes.append(Path(sumo.SUMO_HOME))
    except (ImportError, AttributeError):
        pass
    if os.environ.get("SUMO_HOME"):
        homes.append(Path(os.environ["SUMO_HOME"]))
    on_path = shutil.which("sumo")
    if on_path:
        homes.append(Path(on_path).resolve().parent.parent)
    return homes


@functools.lru_cache(maxsize=1)
def sumo_home() -> Path:
    """SUMO_HOME: the folder with ``bin/sumo`` and ``tools/randomTrips.py``.

    Raises:
        SimulationError: no SUMO installation was found.
    """
    tried = _candidate_homes()
    for home in tried:
        if (home / "bin" / _exe("sumo")).is_file() and (
            home / "tools" / "randomTrips.py"
        ).is_file():
            return home
    raise SimulationError(
        "SUMO not found: install the 'eclipse-sumo' package (pip install eclipse-sumo) or set "
        f"SUMO_HOME to a SUMO installation; looked in {[str(p) for p in tried] or 'nothing'}"
    )


def sumo_binary(name: str) -> Path:
    """Path of a SUMO binary (``sumo``, ``netgenerate``, ``duarouter``, ...)."""
    path = sumo_home() / "bin" / _exe(name)
    if not path.is_file():
        raise SimulationError(f"SUMO binary {name!r} not found at {path}")
    return path


def sumo_tool(relative: str) -> Path:
    """Path of a SUMO python tool below ``SUMO_HOME/tools`` (e.g. ``randomTrips.py``)."""
    path = sumo_home() / "tools" / relative
    if not path.is_file():
        raise SimulationError(f"SUMO tool {relative!r} not found at {path}")
    return path


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["SUMO_HOME"] = str(sumo_home())
    return env


def run_sumo_command(
    args: Sequence[str | os.PathLike[str]], what: str, cwd: str | os.PathLike[str]
) -> subprocess.CompletedProcess[str]:
    """Run one SUMO command; returns it (stdout and stderr captured as text).

    Raises:
        SimulationError: the command could not start or exited non-zero; the message names
            ``what``, the command line and the tail of stderr.
    """
    argv = [str(a) for a in args]
    try:
        done = subprocess.run(
            argv, cwd=cwd, env=_env(), capture_output=True, text=True, check=False
        )
    except OSError as exc:
        raise SimulationError(f"{what}: could not run {argv[0]} ({exc})") from None
    if done.returncode != 0:
        tail = (done.stderr or done.stdout or "")[-STDERR_TAIL_CHARS:].strip()
        raise SimulationError(
            f"{what} failed (exit code {done.returncode}): {' '.join(argv)}\n"
            f"--- stderr (tail) ---\n{tail}"
        )
    return done


@functools.lru_cache(maxsize=1)
def _version_text() -> str:
    done = subprocess.run(
        [str(sumo_binary("sumo")), "--version"], capture_output=True, text=True, check=False
    )
    return done.stdout


def sumo_version() -> str:
    """SUMO's version string, e.g. ``"1.28.0"``."""
    first = _version_text().splitlines()[0] if _version_text() else ""
    return first.rsplit(" ", 1)[-1] if first else "unknown"


def sumo_writes_parquet() -> bool:
    """Whether this SUMO build can write parquet output (its build features list Parquet)."""
    return "Parquet" in _version_text()


def python_tool_command(tool: Path) -> list[str]:
    """Command prefix that runs a SUMO python tool with this interpreter."""
    return [sys.executable, str(tool)]
