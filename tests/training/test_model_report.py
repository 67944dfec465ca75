import json

import numpy as np

from lonplan.evaluation.cells import BaseRate, speed_bin
from lonplan.evaluation.model_report import model_report, parse_eval_sets
from lonplan.training.samples import read_shard, shard_paths
from tests.training.test_inference import tiny_model  # noqa: F401  (fixture)


def test_base_rate_is_the_smoothed_training_frequency(tiny_samples):
    shards = list(shard_paths(tiny_samples, "train"))
    base = BaseRate.fit(shards)
    pos = np.zeros_like(base.rate)
    cnt = np.zeros_like(base.rate)
    for path, _ in shards:
        d = read_shard(path)
        b = speed_bin(d["frame_speed_mps"][d["sample_frame"]])
        for s, lab in enumerate(d["labels"]):
            pos[:, b[s]] += lab == 1
            cnt[:, b[s]] += lab >= 0
    np.testing.assert_allclose(base.rate, (pos + 0.5) / (cnt + 1.0))
    assert (base.count == cnt).all()


def test_model_report_writes_loss_and_calibration(tiny_model, tiny_samples, tmp_path):  # noqa: F811
    sets = parse_eval_sets([f"val={tiny_samples}:val", f"all={tiny_samples}"])
    report = model_report(tiny_model, tiny_samples, sets, tmp_path)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert on_disk["sets"].keys() == {"val", "all"}
    for entry in report["sets"].values():
        assert [row["horizon_s"] for row in entry["loss"]] == [3.0, 6.0, 9.0]
        for row in entry["loss"]:
            assert (
                row["cells"] > 0
                and np.isfinite(row["bce_lon"])
                and np.isfinite(row["bce_base_rate"])
            )
        assert 0 <= entry["calibration"]["9"]["brier"] <= 1
    assert (tmp_path / "reliability.png").stat().st_size > 5000
    assert "BCE LON" in (tmp_path / "report.txt").read_text()
