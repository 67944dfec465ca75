"""Find scenes under a path, whatever their layout, and read them.

Layouts, detected from the files present:

- ``AV2_MOTION``: a folder with one ``scenario_*.parquet`` and one ``log_map_archive_*.json``.
- ``AV2_SENSOR``: a folder with ``annotations.feather``, ``city_SE3_egovehicle.feather`` and
  ``map/log_map_archive_*.json``.
- ``COMMONROAD``: a CommonRoad XML file (2018b or 2020a; needs ``lonplan[commonroad]``).
- ``LONPLAN_DATASET``: a folder with ``lonplan_dataset.json`` (from ``lonplan data generate``)
  whose ``scenes/`` hold AV2 motion-forecasting folders with size columns.

Any other folder is searched recursively; a path where nothing is found raises
:class:`DataFormatError`.
"""

from __future__ import annotations

import enum
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from lonplan.errors import DataFormatError
from lonplan.io.av2_scenario import read_av2_scenario, scenario_files
from lonplan.scene import Scene

DATASET_MANIFEST = "lonplan_dataset.json"


class Layout(str, enum.Enum):
    """A source layout that lonplan reads."""

    AV2_MOTION = "av2_motion"
    AV2_SENSOR = "av2_sensor"
    COMMONROAD = "commonroad"
    LONPLAN_DATASET = "lonplan_dataset"


@dataclass(frozen=True)
class Source:
    """One readable scene: its layout and path (a file or a folder)."""

    layout: Layout
    path: Path

    def read(self) -> Scene:
        """Read this scene."""
        if self.layout in (Layout.AV2_MOTION, Layout.LONPLAN_DATASET):
            return read_av2_scenario(self.path)
        if self.layout is Layout.AV2_SENSOR:
            from lonplan.io.av2_sensor import read_av2_sensor_log

            return read_av2_sensor_log(self.path)
        from lonplan.io.commonroad import read_commonroad

        return read_commonroad(self.path)


def _is_sensor_log(folder: Path) -> bool:
    return (
        (folder / "annotations.feather").is_file()
        and (folder / "city_SE3_egovehicle.feather").is_file()
        and any((folder / "map").glob("log_map_archive_*.json"))
    )


def find_sources(path: str | os.PathLike[str]) -> list[Source]:
    """Every scene under ``path``, in a deterministic (sorted) order."""
    path = Path(path)
    if not path.exists():
        raise DataFormatError(f"{path}: no such file or folder")
    if path.is_file():
        if path.suffix.lower() == ".xml":
            return [Source(Layout.COMMONROAD, path)]
        if path.name == DATASET_MANIFEST or path.suffix == ".parquet":
            return find_sources(path.parent)
        raise DataFormatError(
            f"{path}: unknown layout (expected a CommonRoad .xml, an AV2 scenario or log "
            f"folder, or a lonplan dataset folder)"
        )
    if (path / DATASET_MANIFEST).is_file():
        scenes_dir = path / "scenes"
        folders = (
            sorted(p for p in scenes_dir.iterdir() if p.is_dir()) if scenes_dir.is_dir() else []
        )
        return [Source(Layout.LONPLAN_DATASET, p) for p in folders if scenario_files(p)]
    if scenario_files(path):
        return [Source(Layout.AV2_MOTION, path)]
    if _is_sensor_log(path):
        return [Source(Layout.AV2_SENSOR, path)]
    found: list[Source] = []
    for child in sorted(path.iterdir()):
        if child.name.startswith("."):
            continue
        if child.is_dir() or child.suffix.lower() == ".xml":
            try:
                found.extend(find_sources(child))
            except DataFormatError:
                continue
    if not found:
        raise DataFormatError(
            f"{path}: no scene found (no AV2 scenario or sensor log, CommonRoad XML, or "
            f"lonplan dataset below it)"
        )
    return found


def iter_scenes(path: str | os.PathLike[str]) -> Iterator[Scene]:
    """Read the scenes under ``path`` one at a time."""
    for source in find_sources(path):
        yield source.read()


def load_scenes(path: str | os.PathLike[str]) -> list[Scene]:
    """Read every scene under ``path``, detecting the layout (see the module docstring)."""
    return list(iter_scenes(path))
