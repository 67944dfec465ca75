"""Aggregation of per-actor-frame scores (lonplan.evaluation.summary) on hand-made grids."""

from __future__ import annotations

import numpy as np
import pytest

from lonplan.errors import ConfigError
from lonplan.evaluation import ArcGeometry, calibration
from lonplan.evaluation.summary import ScoredFrames, score_grids, summarize, summary_table

N = 20  # 20 x 20 grid of 1 m, actor at the centre facing +x (columns)
GEOM = ArcGeometry.centered((N, N), 1.0, (0.0, 1.0))
RANGES = (4.0, 8.0)
TIMES = np.array([1.0, 2.0])


def _truth(rows: slice, cols: slice) -> np.ndarray:
    z = np.zeros((N, N), bool)
    z[rows, cols] = True
    return z


# Three actor-frames in three scenes: a straight 2-row band ahead of the actor, of three lengths.
TRUTH = np.stack([_truth(slice(9, 11), slice(10, 10 + n)) for n in (4, 8, 10)])
# The footprint at 1 s and 2 s: the first and the last two columns of the band.
TRUTH_T = np.stack(
    [
        np.stack([_truth(slice(9, 11), slice(10, 12)), _truth(slice(9, 11), slice(8 + n, 10 + n))])
        for n in (4, 8, 10)
    ]
)


def _score(grids: dict[str, np.ndarray], **kwargs) -> ScoredFrames:
    names = list(grids)
    return score_grids(
        names,
        np.stack([np.broadcast_to(g, TRUTH.shape) for g in grids.values()]),
        TRUTH,
        TRUTH_T,
        GEOM,
        TIMES,
        scene_ids=kwargs.pop("scene_ids", ["s0", "s1", "s2"]),
        actor_ids=["a", "b", "c"],
        t_index=[10, 20, 30],
        in_intersection=kwargs.pop("in_intersection", [True, False, False]),
        ranges_m=RANGES,
        **kwargs,
    )


def test_perfect_and_half_predictions_have_known_scores():
    frames = _score({"perfect": TRUTH.astype(float), "half": np.full((N, N), 0.5)})
    m = summarize(frames, num_resamples=200)
    perfect, half = m["methods"]["perfect"], m["methods"]["half"]
    for key in ("overall", "positive", "negative", "pr_auc", "soft_iou"):
        assert perfect[key]["mean"] == pytest.approx(1.0)
        assert perfect[key]["low"] == pytest.approx(1.0) == perfect[key]["high"]
    assert perfect["brier"]["mean"] == 0.0
    assert perfect["ece"]["mean"] == 0.0
    for key in ("overall", "positive", "negative"):
        assert half[key]["mean"] == pytest.approx(0.5)
    assert half["brier"]["mean"] == pytest.approx(0.25)
    # Pooled: every cell has p = 0.5 and 44 of 1200 cells are occupied.
    f = TRUTH.sum() / TRUTH.size
    assert half["ece"]["mean"] == pytest.approx(abs(0.5 - f))
    assert half["ece_above"]["mean"] == pytest.approx(abs(0.5 - f))
    assert half["positive_share"] == pytest.approx(f)  # equal cell counts per frame
    # Soft-IoU of p = 0.5: sum(p z) / sum(p + z - p z) = 0.5 n_pos / (0.5 n + 0.5 n_pos).
    n_pos = TRUTH.sum(axis=(1, 2))
    expected = np.mean(0.5 * n_pos / (0.5 * N * N + 0.5 * n_pos))
    assert half["soft_iou"]["mean"] == pytest.approx(expected)
    assert m["n_actor_frames"] == 3 and m["n_scenes"] == 3
    assert perfect["n_actor_frames"] == 3 and perfect["n_missing"] == 0
    diff = m["differences"]["perfect - half"]
    assert diff["positive"]["mean"] == pytest.approx(0.5)
    assert diff["brier"]["mean"] == pytest.approx(-0.25)
    assert diff["ece"]["mean"] == pytest.approx(-abs(0.5 - f))


def test_overall_is_the_share_weighted_mix_per_frame_and_the_means_follow():
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 1, (3, N, N))
    frames = _score({"random": p})
    f = frames.positive_share[0]
    np.testing.assert_allclose(
        frames.overall[0], f * frames.positive[0] + (1 - f) * frames.negative[0], atol=1e-12
    )
    m = summarize(frames, num_resamples=50)["methods"]["random"]
    assert m["overall"]["mean"] == pytest.approx(frames.overall[0].mean())
    assert m["positive"]["mean"] == pytest.approx(frames.positive[0].mean())
    # A method's interval contains its mean.
    for key in ("overall", "positive", "negative", "pr_auc", "soft_iou", "brier", "ece"):
        assert m[key]["low"] - 1e-12 <= m[key]["mean"] <= m[key]["high"] + 1e-12


def test_pooled_calibration_equals_calibration_of_the_concatenated_cells():
    rng = np.random.default_rng(1)
    p = rng.beta(0.3, 3.0, (3, N, N))
    m = summarize(_score({"x": p}), num_resamples=20)["methods"]["x"]
    ref = calibration(p, TRUTH)
    assert m["ece"]["mean"] == pytest.approx(ref.ece, abs=1e-12)
    assert m["ece_above"]["mean"] == pytest.approx(ref.ece_above, abs=1e-12)
    assert m["brier"]["mean"] == pytest.approx(ref.brier, abs=1e-12)
    assert m["brier_above"] == pytest.approx(ref.brier_above, abs=1e-12)
    np.testing.assert_allclose(m["reliability"]["mean_predicted"], ref.mean_predicted, atol=1e-12)
    np.testing.assert_allclose(
        m["reliability"]["observed_frequency"], ref.observed_frequency, atol=1e-12
    )
    assert m["reliability"]["count"] == ref.count.tolist()


def test_ece_above_is_undefined_without_cells_above_the_threshold():
    m = summarize(_score({"low": np.full((N, N), 0.02)}), num_resamples=20)["methods"]["low"]
    f = TRUTH.sum() / TRUTH.size
    assert m["ece"]["mean"] == pytest.approx(abs(0.02 - f))
    assert np.isnan(m["ece_above"]["mean"]) and np.isnan(m["brier_above"])


def test_positive_likelihood_by_second_bands():
    # p = 1 on the first 4 columns of the band only: at 1 s every footprint is covered (1.0);
    # at 2 s the footprints end at columns 12-13, 16-17, 18-19: covered 1.0, 0.0, 0.0.
    p = _truth(slice(9, 11), slice(10, 14)).astype(float)
    m = summarize(_score({"short": p}), num_resamples=20)["methods"]["short"]
    bands = m["positive_by_time"]
    assert bands["times_s"] == [1.0, 2.0]
    assert bands["median"] == [1.0, 0.0]
    assert bands["p25"] == [1.0, 0.0]
    assert bands["p75"] == [1.0, 0.5]
    assert bands["count"] == [3, 3]


def test_modes_by_range_mean_and_share():
    # Two blobs 8 m ahead, one 4 m ahead in the first frame; nothing in the others.
    p = np.zeros((3, N, N))
    p[0, 4:7, 15:19] = 1.0  # right of the actor's line (rows < 10), ~8 m out
    p[0, 13:16, 15:19] = 1.0  # left of it
    p[0, 9:11, 13:15] = 1.0  # straight ahead at ~4 m
    frames = _score({"blobs": p})
    np.testing.assert_array_equal(frames.modes[0], [[1, 2], [0, 0], [0, 0]])
    m = summarize(frames, num_resamples=20)["methods"]["blobs"]["modes_by_range"]
    assert m["ranges_m"] == list(RANGES)
    assert m["mean"] == pytest.approx([1 / 3, 2 / 3])
    assert m["share_multimodal"] == pytest.approx([0.0, 1 / 3])


def test_missing_predictions_and_the_intersection_split():
    frames = _score(
        {"lon": TRUTH.astype(float), "ukf": np.zeros((N, N))},
        missing=[[False, False, False], [True, False, True]],
        scene_ids=["s0", "s0", "s1"],
    )
    m = summarize(frames, num_resamples=50)
    assert m["methods"]["ukf"]["n_missing"] == 2
    assert m["n_scenes"] == 2
    split = m["splits"]
    assert split["intersection"]["n_actor_frames"] == 1
    assert split["not_intersection"]["n_actor_frames"] == 2
    assert split["intersection"]["methods"]["lon"]["positive"]["mean"] == pytest.approx(1.0)
    assert split["not_intersection"]["methods"]["ukf"]["positive"]["mean"] == 0.0
    assert split["intersection"]["differences"]["lon - ukf"]["positive"]["mean"] == 1.0


def test_the_reference_method_is_lon_and_truth_gets_no_difference():
    grids = {"ukf": np.zeros((N, N)), "truth": TRUTH.astype(float), "lon": np.full((N, N), 0.1)}
    m = summarize(_score(grids), num_resamples=10)
    assert list(m["differences"]) == ["lon - ukf"]
    assert list(summarize(_score({"a": grids["ukf"], "b": grids["lon"]}), 10)["differences"]) == [
        "a - b"
    ]


def test_scored_frames_round_trip_concatenate_and_select():
    frames = _score({"a": TRUTH.astype(float), "b": np.full((N, N), 0.3)})
    again = ScoredFrames.from_arrays(frames.to_arrays())
    assert again.methods == frames.methods
    for name in ("overall", "modes", "cal_count", "scene_ids", "positive_by_time"):
        np.testing.assert_array_equal(getattr(again, name), getattr(frames, name))
    both = ScoredFrames.concatenate([frames, frames.select([2, 0])])
    assert both.num_frames == 5
    np.testing.assert_array_equal(both.t_index, [10, 20, 30, 30, 10])
    np.testing.assert_array_equal(both.overall[:, 3], frames.overall[:, 2])
    with pytest.raises(ValueError, match="cannot concatenate"):
        ScoredFrames.concatenate([frames, _score({"a": TRUTH.astype(float)})])


def test_calibration_threshold_must_be_a_bin_edge():
    with pytest.raises(ConfigError, match="edge"):
        _score({"a": TRUTH.astype(float)}, min_p=0.07)


def test_table_has_the_paper_shape():
    frames = _score({"ukf": np.full((N, N), 0.2), "lon": TRUTH.astype(float)})
    m = summarize(frames, num_resamples=20)
    table = summary_table(m, horizon_s=9.0)
    header = table.splitlines()[1]
    for column in ("Overall", "Positive", "Negative", "PR-AUC", "Soft-IoU", "ECE"):
        assert column in header
    assert "LaneOccupancyNet" in table and "Unscented Kalman Filter" in table
    assert "lon - ukf" in table
    assert "0.7482" in table  # the paper's LON positive likelihood, printed beside ours
    assert "paper" not in summary_table(m, horizon_s=6.0)
