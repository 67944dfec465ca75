"""Bad inputs: every reader raises a typed error whose message names the file and element.

Each case builds its bad input in ``tmp_path`` from the real samples and returns the call
that must fail; the table holds the expected error type and message.
"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq
import pytest

from lonplan.errors import DataFormatError, MapError, MapWarning, SceneError
from lonplan.io import load_scenes
from lonplan.io.av2_map import read_av2_map
from lonplan.io.av2_scenario import read_av2_scenario
from lonplan.io.av2_sensor import read_av2_sensor_log
from lonplan.io.commonroad import read_commonroad

DATA = Path(__file__).resolve().parents[1] / "data"
MF_ID = "0a1e6f0a-1817-4a98-b02e-db8c9327d151"
MF = DATA / "av2/motion_forecasting" / MF_ID
LOG_ID = "7fab2350-7eaf-3b7e-a39d-6937a4c1bede"
LOG = DATA / "av2/sensor_logs" / LOG_ID
US101 = DATA / "commonroad/USA_US101-23_1_T-1.xml"
needs_commonroad = pytest.mark.skipif(
    importlib.util.find_spec("commonroad") is None, reason="needs lonplan[commonroad]"
)

Call = Callable[[], object]
# The cropped AV2 maps reference lanes outside the crop; that MapWarning is expected here.
pytestmark = pytest.mark.filterwarnings("ignore::lonplan.errors.MapWarning")


def _copy(src: Path, tmp: Path) -> Path:
    dst = tmp / src.name
    shutil.copytree(src, dst)
    return dst


def _rewrite_feather(path: Path, edit: Callable[[pa.Table], pa.Table]) -> None:
    feather.write_feather(edit(feather.read_table(path)), path)


def _replace_column(table: pa.Table, name: str, values: np.ndarray) -> pa.Table:
    return table.set_column(table.column_names.index(name), name, pa.array(values))


# --- layouts and files ----------------------------------------------------------------------


def unknown_layout_folder(tmp: Path) -> Call:
    folder = tmp / "random_files"
    folder.mkdir()
    (folder / "notes.txt").write_text("hello")
    (folder / "data.csv").write_text("a,b\n1,2\n")
    return lambda: load_scenes(folder)


def unknown_layout_file(tmp: Path) -> Call:
    path = tmp / "notes.txt"
    path.write_text("hello")
    return lambda: load_scenes(path)


def sensor_log_without_poses(tmp: Path) -> Call:
    log = _copy(LOG, tmp)
    (log / "city_SE3_egovehicle.feather").unlink()
    return lambda: read_av2_sensor_log(log)


def sensor_log_without_poses_via_load(tmp: Path) -> Call:
    log = _copy(LOG, tmp)
    (log / "city_SE3_egovehicle.feather").unlink()
    return lambda: load_scenes(log)


def unreadable_annotations(tmp: Path) -> Call:
    log = _copy(LOG, tmp)
    (log / "annotations.feather").write_bytes(b"not a feather file")
    return lambda: read_av2_sensor_log(log)


# --- columns and values ---------------------------------------------------------------------


def annotations_without_column(tmp: Path) -> Call:
    log = _copy(LOG, tmp)
    _rewrite_feather(log / "annotations.feather", lambda t: t.drop_columns(["tx_m"]))
    return lambda: read_av2_sensor_log(log)


def poses_without_column(tmp: Path) -> Call:
    log = _copy(LOG, tmp)
    _rewrite_feather(log / "city_SE3_egovehicle.feather", lambda t: t.drop_columns(["qw"]))
    return lambda: read_av2_sensor_log(log)


def scenario_without_column(tmp: Path) -> Call:
    folder = _copy(MF, tmp)
    parquet = folder / f"scenario_{MF_ID}.parquet"
    pq.write_table(pq.read_table(parquet).drop_columns(["heading"]), parquet)
    return lambda: load_scenes(folder)


def nan_state_in_parquet(tmp: Path) -> Call:
    folder = _copy(MF, tmp)
    parquet = folder / f"scenario_{MF_ID}.parquet"
    table = pq.read_table(parquet)
    x = table.column("position_x").to_numpy().copy()
    x[np.flatnonzero(table.column("track_id").to_numpy(zero_copy_only=False) == "AV")[5]] = np.nan
    pq.write_table(_replace_column(table, "position_x", x), parquet)
    return lambda: load_scenes(folder)


def nan_in_annotations(tmp: Path) -> Call:
    log = _copy(LOG, tmp)

    def edit(table: pa.Table) -> pa.Table:
        ty = table.column("ty_m").to_numpy().copy()
        ty[7] = np.nan
        return _replace_column(table, "ty_m", ty)

    _rewrite_feather(log / "annotations.feather", edit)
    return lambda: read_av2_sensor_log(log)


def duplicate_cuboid(tmp: Path) -> Call:
    log = _copy(LOG, tmp)
    _rewrite_feather(log / "annotations.feather", lambda t: pa.concat_tables([t, t.slice(3, 1)]))
    return lambda: read_av2_sensor_log(log)


def poses_too_far_from_annotations(tmp: Path) -> Call:
    log = _copy(LOG, tmp)

    def edit(table: pa.Table) -> pa.Table:
        ns = table.column("timestamp_ns").to_numpy()
        keep = np.ones(len(ns), dtype=bool)
        # Drop every pose within 60 ms of one annotation timestamp in the middle of the log.
        annotations = feather.read_table(log / "annotations.feather")
        t_mid = np.unique(annotations.column("timestamp_ns").to_numpy())[80]
        keep &= np.abs(ns - t_mid) > 60_000_000
        return table.filter(pa.array(keep))

    _rewrite_feather(log / "city_SE3_egovehicle.feather", edit)
    return lambda: read_av2_sensor_log(log)


# --- maps -----------------------------------------------------------------------------------


def _map_path(folder: Path) -> Path:
    return folder / f"log_map_archive_{MF_ID}.json"


def _edit_map(tmp: Path, edit: Callable[[dict], None]) -> Path:
    folder = _copy(MF, tmp)
    data = json.loads(_map_path(folder).read_text())
    edit(data)
    _map_path(folder).write_text(json.dumps(data))
    return folder


def malformed_map_json(tmp: Path) -> Call:
    folder = _copy(MF, tmp)
    _map_path(folder).write_text('{"lane_segments": {"1": ')
    return lambda: load_scenes(folder)


def map_without_lane_segments(tmp: Path) -> Call:
    folder = _edit_map(tmp, lambda d: d.pop("lane_segments"))
    return lambda: read_av2_map(_map_path(folder))


def lane_with_one_distinct_point(tmp: Path) -> Call:
    def edit(data: dict) -> None:
        seg = data["lane_segments"]["205119120"]
        seg["left_lane_boundary"] = [seg["left_lane_boundary"][0]] * 3

    folder = _edit_map(tmp, edit)
    return lambda: read_av2_map(_map_path(folder))


def dangling_reference_strict(tmp: Path) -> Call:
    def edit(data: dict) -> None:
        data["lane_segments"]["205119120"]["successors"] = [999999999]

    folder = _edit_map(tmp, edit)
    return lambda: read_av2_map(_map_path(folder), strict=True)


# --- CommonRoad -----------------------------------------------------------------------------


def _edit_xml(tmp: Path, edit: Callable[[str], str]) -> Path:
    path = tmp / US101.name
    path.write_text(edit(US101.read_text()))
    return path


def truncated_commonroad(tmp: Path) -> Call:
    path = _edit_xml(tmp, lambda s: s[: len(s) // 2])
    return lambda: load_scenes(path)


def commonroad_bad_number(tmp: Path) -> Call:
    path = _edit_xml(tmp, lambda s: s.replace("<x>", "<x>abc", 1))
    return lambda: read_commonroad(path)


def commonroad_value_without_exact(tmp: Path) -> Call:
    path = _edit_xml(
        tmp, lambda s: re.sub(r"<time>\s*<exact>5</exact>", "<time><foo>5</foo>", s, count=1)
    )
    return lambda: read_commonroad(path)


def commonroad_nan_position(tmp: Path) -> Call:
    def edit(s: str) -> str:
        start = s.index("<trajectory>")
        return s[:start] + re.sub(r"<x>[^<]*</x>", "<x>nan</x>", s[start:], count=1)

    path = _edit_xml(tmp, edit)
    return lambda: read_commonroad(path)


def commonroad_other_version(tmp: Path) -> Call:
    path = _edit_xml(
        tmp, lambda s: s.replace('commonRoadVersion="2018b"', 'commonRoadVersion="2017a"')
    )
    return lambda: read_commonroad(path)


def commonroad_not_commonroad(tmp: Path) -> Call:
    path = tmp / "other.xml"
    path.write_text("<?xml version='1.0'?><osm version='0.6'/>")
    return lambda: read_commonroad(path)


CASES = [
    (unknown_layout_folder, DataFormatError, r"random_files: no scene found"),
    (unknown_layout_file, DataFormatError, r"notes\.txt: unknown layout"),
    (sensor_log_without_poses, DataFormatError, rf"{LOG_ID}: .*missing city_SE3_egovehicle"),
    (sensor_log_without_poses_via_load, DataFormatError, rf"{LOG_ID}: no scene found"),
    (unreadable_annotations, DataFormatError, r"annotations\.feather: unreadable feather"),
    (annotations_without_column, DataFormatError, r"annotations\.feather: missing .*'tx_m'"),
    (poses_without_column, DataFormatError, r"city_SE3_egovehicle\.feather: missing .*'qw'"),
    (scenario_without_column, DataFormatError, rf"scenario_{MF_ID}\.parquet: missing .*heading"),
    (nan_state_in_parquet, SceneError, rf"scenario_{MF_ID}\.parquet: track 'AV': xy_m is NaN"),
    (nan_in_annotations, DataFormatError, r"annotations\.feather: column 'ty_m' has NaN.*row 7"),
    (duplicate_cuboid, DataFormatError, r"annotations\.feather: track '.*' has several cuboids"),
    (
        poses_too_far_from_annotations,
        DataFormatError,
        r"city_SE3_egovehicle\.feather: no ego pose within 50 ms of 1 annotation timestamps",
    ),
    (malformed_map_json, DataFormatError, rf"log_map_archive_{MF_ID}\.json: malformed map JSON"),
    (map_without_lane_segments, DataFormatError, r"\.json: no 'lane_segments'"),
    (
        lane_with_one_distinct_point,
        MapError,
        r"\.json: lane_segments\[205119120\].*left_boundary_m has fewer than two distinct",
    ),
    (dangling_reference_strict, MapError, r"\.json: .*205119120 -> 999999999"),
    pytest.param(
        truncated_commonroad,
        DataFormatError,
        r"USA_US101-23_1_T-1\.xml: malformed CommonRoad XML \(ParseError: .*line \d+",
        marks=needs_commonroad,
    ),
    pytest.param(
        commonroad_bad_number,
        DataFormatError,
        r"USA_US101-23_1_T-1\.xml: malformed CommonRoad XML in <lanelet id='\d+'> / <point>",
        marks=needs_commonroad,
    ),
    pytest.param(
        commonroad_value_without_exact,
        DataFormatError,
        r"\.xml: malformed CommonRoad XML in <obstacle id='\d+'> / <time> .*neither <exact>",
        marks=needs_commonroad,
    ),
    pytest.param(
        commonroad_nan_position,
        DataFormatError,
        r"\.xml: dynamic obstacle \d+ step \d+: position is NaN",
        marks=needs_commonroad,
    ),
    pytest.param(
        commonroad_other_version,
        DataFormatError,
        r"\.xml: commonRoadVersion '2017a' is not supported",
        marks=needs_commonroad,
    ),
    pytest.param(
        commonroad_not_commonroad,
        DataFormatError,
        r"other\.xml: root element is <osm>",
        marks=needs_commonroad,
    ),
]


def _case_id(case: object) -> str:
    values = getattr(case, "values", case)
    return values[0].__name__.replace("_", "-")  # type: ignore[index]


@pytest.mark.parametrize(("build", "error", "message"), CASES, ids=[_case_id(c) for c in CASES])
def test_bad_input_raises_a_typed_error(tmp_path, build, error, message):
    call = build(tmp_path)
    with pytest.raises(error, match=message):
        call()


def test_dangling_reference_warns_and_is_dropped(tmp_path):
    def edit(data: dict) -> None:
        data["lane_segments"]["205119120"]["successors"] = [999999999]

    folder = _edit_map(tmp_path, edit)
    with pytest.warns(MapWarning, match=r"205119120 -> 999999999"):
        lane_map = read_av2_map(_map_path(folder))
    assert "999999999" not in lane_map.lane("205119120").successors


def test_good_copies_read(tmp_path):
    """The copies the cases start from are good: the faults above are the only ones."""
    assert read_av2_sensor_log(_copy(LOG, tmp_path)).sdv_id == "AV"
    assert read_av2_scenario(_copy(MF, tmp_path / "mf")).sdv_id == "AV"
