import json

import pytest

from lonplan.models.inference import load_model, shipped_model_path
from lonplan.pipeline import AV2_T_INDEX, bundled_scene, run_demo


def test_shipped_model_loads_within_its_budget():
    assert shipped_model_path().stat().st_size < 5_000_000
    model = load_model()
    assert model.config.name == "lite" and model.card["steps"] > 0


def test_bundled_scene_has_an_sdv_and_a_recorded_future():
    scene = bundled_scene()
    assert scene.sdv_id is not None and scene.num_steps > AV2_T_INDEX + 60
    assert scene.track(scene.sdv_id).valid[AV2_T_INDEX]


def test_demo_on_the_bundled_real_scene(tmp_path):
    summary = run_demo(tmp_path, simulate=False)
    (entry,) = summary["scenes"]
    assert entry["t_index"] == AV2_T_INDEX
    assert entry["coverage"]["share_with_paths"] > 0.5
    assert entry["prediction_9s"]["actors"] > 0 and 0 < entry["prediction_9s"]["max_p"] <= 1

    mlp = entry["most_likely_paths"]
    assert mlp["actors"] >= 1 and mlp["paths"] >= mlp["actors"]
    assert mlp["probability_sum_max"] <= 1 + 1e-9 and 0 < mlp["top_probability_mean"] <= 1
    assert mlp["speed_range_mps"][0] >= 0 and 0 <= mlp["min_ade_k3_m"] <= mlp["ade_top_m"] < 10

    cost = entry["cost_map"]
    assert cost["predictor"] == "lon" and cost["served_by"]["lon"] > 5
    assert cost["grid"] == [400, 400] and cost["time_bins"] == 9
    assert 0.5 < cost["occupancy_max"] <= 1 and 0 < cost["offroad_share"] < 1

    plan = entry["plan"]
    assert plan["status"] in {"optimal", "optimal_inaccurate"} and plan["ok"]
    assert plan["violations"] == [] and 0 < plan["distance_m"] < 160
    assert plan["speed_range_mps"][0] >= -1e-6 and plan["speed_range_mps"][1] <= 20.05
    assert plan["path_qp_ms"] > 0 and plan["speed_qp_ms"] > 0
    assert "mtp" in entry  # the MTP comparison, or why it was skipped

    for figure in (
        entry["figure"],
        entry["prediction_9s"]["figure"],
        mlp["figure"],
        mlp["timing_figure"],
        cost["figure"],
        plan["figure"],
    ):
        assert (tmp_path / figure.split("/")[-1]).stat().st_size > 10_000, figure
    written = json.loads((tmp_path / "summary.json").read_text())
    assert written["scenes"][0]["scene_id"] == entry["scene_id"]
    assert written["scenes"][0]["plan"]["status"] == plan["status"]
    assert written["seconds"] > 0


@pytest.mark.slow  # a second cost map and plan, and figures: about 15 s on 2 cores
def test_demo_compares_with_mtp_where_a_model_exists(tmp_path):
    """The MTP branch, on an untrained checkpoint (meaningless numbers, real types)."""
    import numpy as np
    import torch

    from lonplan.config import MTP_LITE
    from lonplan.features import ACTOR_FEATURES, PATH_FEATURES, FeatureNormalizer
    from lonplan.models.checkpoint import save_checkpoint
    from lonplan.models.inference import predict_all
    from lonplan.models.mtp import MTPNet
    from lonplan.pipeline import _plan_stages

    torch.manual_seed(0)
    a, p = len(ACTOR_FEATURES), len(PATH_FEATURES)
    ones = np.ones
    normalizer = FeatureNormalizer(
        np.zeros(a, np.float32), ones(a, np.float32), np.zeros(p, np.float32), ones(p, np.float32)
    )
    checkpoint = tmp_path / "mtp_untrained.pt"
    save_checkpoint(checkpoint, "mtp", MTPNet(MTP_LITE).eval(), MTP_LITE, normalizer)

    scene = bundled_scene()
    preds = predict_all(scene, AV2_T_INDEX, horizon_s=9.0)
    out = _plan_stages(scene, AV2_T_INDEX, preds, tmp_path, mtp_model=checkpoint)
    mtp = out["mtp"]
    assert mtp["model"] == checkpoint.name and mtp["cost_map"]["predictor"] == "mtp"
    assert mtp["cost_map"]["served_by"].get("mtp", 0) > 0
    assert mtp["plan"]["predictor"] == "mtp" and mtp["plan"]["status"]
    missing = _plan_stages(scene, AV2_T_INDEX, preds, tmp_path, mtp_model=tmp_path / "none.pt")
    assert "skipped" in missing["mtp"]
