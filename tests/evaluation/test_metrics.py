"""Evaluation metrics on hand-made grids with known answers."""

from __future__ import annotations

from contextlib import nullcontext as does_not_raise

import numpy as np
import pytest

from lonplan.evaluation import (
    ArcGeometry,
    arc_profiles,
    average_precision,
    calibration,
    count_modes,
    occupancy_likelihoods,
    percentile_bands,
    positive_likelihood_per_second,
    pr_auc,
    scene_bootstrap,
    soft_iou,
    split_by_intersection,
)

# A 4 x 4 case: truth is the top-left 2 x 2 block.
P4 = np.array(
    [
        [0.9, 0.8, 0.0, 0.0],
        [0.5, 0.2, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.1],
        [0.0, 0.0, 0.0, 0.0],
    ]
)
Z4 = np.zeros((4, 4), bool)
Z4[:2, :2] = True


# --- likelihoods ---------------------------------------------------------------------------------


def test_likelihoods_on_a_4x4_grid():
    lk = occupancy_likelihoods(P4, Z4)
    assert lk.overall == pytest.approx((2.4 + 11.9) / 16)
    assert lk.positive == pytest.approx(0.6)
    assert lk.negative == pytest.approx(11.9 / 12)
    assert lk.positive_share == pytest.approx(0.25)


def test_overall_is_the_share_weighted_mix_of_positive_and_negative():
    rng = np.random.default_rng(0)
    p = rng.uniform(size=(50, 30, 40)) ** 3
    z = rng.uniform(size=p.shape) < rng.uniform(0.001, 0.2, size=(50, 1, 1))
    lk = occupancy_likelihoods(p, z)
    assert lk.overall.shape == (50,)
    f = lk.positive_share
    np.testing.assert_allclose(lk.overall, f * lk.positive + (1 - f) * lk.negative, atol=1e-14)
    for i in (0, 17):  # the batch equals frame by frame
        one = occupancy_likelihoods(p[i], z[i])
        assert one.overall == pytest.approx(lk.overall[i], abs=1e-15)


def test_undefined_likelihoods_are_nan():
    lk = occupancy_likelihoods(np.full((3, 3), 0.2), np.zeros((3, 3), bool))
    assert np.isnan(lk.positive) and lk.negative == pytest.approx(0.8)


@pytest.mark.parametrize(
    ("p", "z", "expectation"),
    [
        (P4, Z4, does_not_raise()),
        (P4, Z4.astype(int), does_not_raise()),
        (P4 + 0.5, Z4, pytest.raises(ValueError, match=r"\[0, 1\]")),
        (np.where(Z4, np.nan, P4), Z4, pytest.raises(ValueError, match="NaN")),
        (P4, Z4[:3], pytest.raises(ValueError, match="one shape")),
        (P4, Z4 * 2, pytest.raises(ValueError, match="boolean or 0/1")),
    ],
    ids=["ok", "int-truth", "out-of-range", "nan", "shape", "not-binary"],
)
def test_input_checks(p, z, expectation):
    with expectation:
        occupancy_likelihoods(p, z)


def test_positive_likelihood_per_second_and_bands():
    p = np.zeros((5, 5))
    p[2, 0:5] = [1.0, 0.8, 0.6, 0.4, 0.2]
    z_t = np.zeros((4, 5, 5), bool)
    for s in range(3):
        z_t[s, 2, s : s + 2] = True  # the footprint moves one cell per second
    out = positive_likelihood_per_second(p, z_t)
    np.testing.assert_allclose(out[:3], [0.9, 0.7, 0.5])
    assert np.isnan(out[3])  # left the grid
    batch = positive_likelihood_per_second(np.stack([p, p * 0.5]), np.stack([z_t, z_t]))
    np.testing.assert_allclose(batch[1, :3], [0.45, 0.35, 0.25])
    values = np.array([[0.1, 0.2], [0.3, np.nan], [0.5, 0.6], [0.7, 0.8], [0.9, 1.0]])
    bands = percentile_bands(values)
    np.testing.assert_allclose(bands.median, [0.5, 0.7])
    np.testing.assert_allclose(bands.p25, [0.3, 0.5])
    np.testing.assert_allclose(bands.p75, [0.7, 0.85])
    assert bands.count.tolist() == [5, 4]
    assert np.isnan(percentile_bands(np.full((3, 1), np.nan)).median[0])


# --- modes ---------------------------------------------------------------------------------------

GRID = 150
GEOM = ArcGeometry.centered((GRID, GRID), 1.0, forward_rc=(0.0, 1.0))  # faces +col


def _actor_xy():
    """Actor-frame coordinates of the cell centers: x along +col, y along -row."""
    rows, cols = np.mgrid[0:GRID, 0:GRID].astype(float)
    return cols - 74.5, 74.5 - rows


def _tube(points, sigma=1.5, height=0.8):
    """p falling off as a Gaussian of the distance to a polyline (actor frame)."""
    x, y = _actor_xy()
    q = np.stack([x, y], -1)[..., None, :]
    a, b = np.asarray(points[:-1], float), np.asarray(points[1:], float)
    ab = b - a
    t = np.clip(((q - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    d = np.linalg.norm(q - (a + t[..., None] * ab), axis=-1).min(-1)
    return height * np.exp(-0.5 * (d / sigma) ** 2)


def _blob(range_m, angle_deg, sigma=2.0, height=0.8):
    x, y = _actor_xy()
    a = np.deg2rad(angle_deg)
    d2 = (x - range_m * np.cos(a)) ** 2 + (y - range_m * np.sin(a)) ** 2
    return height * np.exp(-0.5 * d2 / sigma**2)


def test_two_blobs_on_a_30m_arc_give_two_modes_and_one_where_they_merge():
    apart = np.minimum(1.0, _blob(30, -40) + _blob(30, 35))
    assert count_modes(apart, GEOM, ranges_m=(10, 30, 50)).tolist() == [0, 2, 0]
    # 2.6 m apart with sigma 2 m (less than 2 sigma): their sum has a single peak.
    merged = np.minimum(1.0, _blob(30, -2.5) + _blob(30, 2.5))
    assert count_modes(merged, GEOM, ranges_m=(30,)).tolist() == [1]


def test_a_fork_has_one_mode_before_the_split_and_two_after():
    stem = _tube([(0, 0), (15, 0)])
    left = _tube([(15, 0), (15 + 60 * np.cos(0.6), 60 * np.sin(0.6))])
    right = _tube([(15, 0), (15 + 60 * np.cos(-0.6), 60 * np.sin(-0.6))])
    p = np.maximum(stem, np.maximum(left, right))
    modes = count_modes(p, GEOM, ranges_m=(8, 12, 30, 50))
    assert modes.tolist() == [1, 1, 2, 2]


def test_peak_at_the_arc_end_counts_thanks_to_the_padding():
    p = _blob(30, 90)  # straight to the left: the profile rises to the arc's end
    profiles, angles = arc_profiles(p, GEOM, ranges_m=(30,))
    assert profiles.shape == (1, 181) and np.argmax(profiles[0]) == 180
    assert np.isclose(angles[-1], np.pi / 2)
    assert count_modes(p, GEOM, ranges_m=(30,)).tolist() == [1]
    assert count_modes(p, GEOM, ranges_m=(30,), pad_ends=False).tolist() == [0]
    # Behind the actor is not on the forward arc.
    assert count_modes(_blob(30, 180), GEOM, ranges_m=(30,)).tolist() == [0]


def test_prominence_threshold_and_batches():
    low, high = _blob(30, 0, height=0.025), _blob(30, 0, height=0.035)
    batch = np.stack([low, high, np.minimum(1.0, _blob(30, -40) + _blob(30, 35))])
    modes = count_modes(batch, GEOM, ranges_m=(30,))
    assert modes.tolist() == [[0], [1], [2]]
    # One geometry per grid: the same blob seen by an actor facing -row (rotated 90 degrees).
    turned = ArcGeometry.centered((GRID, GRID), 1.0, forward_rc=(-1.0, 0.0))
    blob_up = _blob(30, 90)  # ahead of the turned actor
    per = count_modes(np.stack([blob_up, blob_up]), [GEOM, turned], ranges_m=(20, 30))
    assert per.tolist() == [[0, 1], [0, 1]]


def test_arc_geometry_checks():
    with pytest.raises(ValueError, match="forward_rc"):
        ArcGeometry(1.0, np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="resolution_m"):
        ArcGeometry(0.0, np.zeros(2), np.ones(2))
    assert np.allclose(ArcGeometry(1.0, np.zeros(2), np.array([3.0, 4.0])).forward_rc, [0.6, 0.8])


# --- PR-AUC, AP, soft-IoU ----------------------------------------------------------------------


def _keras_pr_auc_reference(p, z, num_thresholds=100):
    """tf.keras.metrics.AUC(curve='PR', summation_method='interpolation'), written plainly."""
    eps = 1e-7
    thr = [-eps] + [(i + 1) / (num_thresholds - 1) for i in range(num_thresholds - 2)] + [1 + eps]
    p, z = p.ravel(), z.ravel().astype(bool)
    tp = np.array([np.sum(z & (p > t)) for t in thr], float)
    fp = np.array([np.sum(~z & (p > t)) for t in thr], float)
    fn = np.array([np.sum(z & ~(p > t)) for t in thr], float)
    total = 0.0
    for i in range(num_thresholds - 1):
        dtp = tp[i] - tp[i + 1]
        p0, p1 = tp[i] + fp[i], tp[i + 1] + fp[i + 1]
        slope = dtp / (p0 - p1) if p0 - p1 > 0 else 0.0
        intercept = tp[i + 1] - slope * p1
        ratio = p0 / p1 if (p0 > 0 and p1 > 0) else 1.0
        den = tp[i + 1] + fn[i + 1]
        total += slope * (dtp + intercept * np.log(ratio)) / den if den > 0 else 0.0
    return total


def test_average_precision_hand_made_with_ties():
    p = np.zeros((4, 4))
    z = np.zeros((4, 4), bool)
    p[0, 0], z[0, 0] = 0.9, True
    p[0, 1] = 0.8
    p[0, 2], z[0, 2] = 0.5, True
    p[0, 3] = 0.1
    z[3, 3] = True  # a positive in the tie of 12 zeros
    expected = (1.0 + 2.0 / 3.0 + 3.0 / 16.0) / 3.0
    assert average_precision(p, z) == pytest.approx(expected)
    assert average_precision(P4, Z4) == pytest.approx(1.0)
    assert np.isnan(average_precision(P4, np.zeros_like(Z4)))


def test_pr_auc_perfect_random_and_against_the_keras_formula():
    rng = np.random.default_rng(1)
    z = rng.uniform(size=(3, 60, 60)) < 0.1
    perfect = np.where(z, 0.7, 0.3)
    assert pr_auc(perfect, z) == pytest.approx(1.0)
    assert average_precision(perfect, z) == pytest.approx(1.0)
    noise = rng.uniform(size=z.shape)
    base = z.mean(axis=(1, 2))
    np.testing.assert_allclose(pr_auc(noise, z), base, atol=0.02)
    np.testing.assert_allclose(average_precision(noise, z), base, atol=0.02)
    informative = np.clip(0.3 * z + 0.7 * rng.uniform(size=z.shape) ** 2, 0, 1)
    got = pr_auc(informative, z)
    for i in range(3):
        assert got[i] == pytest.approx(_keras_pr_auc_reference(informative[i], z[i]), abs=1e-12)


def test_soft_iou():
    assert soft_iou(P4, Z4) == pytest.approx(2.4 / 4.1)
    assert soft_iou(Z4.astype(float), Z4) == pytest.approx(1.0)
    assert soft_iou(np.zeros((4, 4)), np.zeros((4, 4), bool)) == 0.0


# --- calibration ---------------------------------------------------------------------------------


def test_calibration_hand_made():
    cal = calibration([0.1, 0.1, 0.9, 0.9], [0, 1, 1, 1], num_bins=10, min_p=0.5)
    assert cal.count[1] == 2 and cal.count[9] == 2 and cal.count.sum() == 4
    assert cal.mean_predicted[1] == pytest.approx(0.1)
    assert cal.observed_frequency[1] == pytest.approx(0.5)
    assert cal.observed_frequency[9] == pytest.approx(1.0)
    assert cal.ece == pytest.approx(0.5 * 0.4 + 0.5 * 0.1)
    assert cal.brier == pytest.approx((0.01 + 0.81 + 0.01 + 0.01) / 4)
    assert cal.ece_above == pytest.approx(0.1) and cal.brier_above == pytest.approx(0.01)
    assert cal.count_above == 2
    assert calibration([1.0], [1]).count[-1] == 1  # p = 1 falls in the last bin


def test_calibration_of_calibrated_and_perfect_sets():
    rng = np.random.default_rng(2)
    p = rng.uniform(size=400_000)
    z = rng.uniform(size=p.shape) < p
    cal = calibration(p, z)
    assert cal.ece < 0.005 and cal.ece_above < 0.005
    assert cal.brier == pytest.approx(1 / 6, abs=0.003)  # E[p (1 - p)], the refinement term
    np.testing.assert_allclose(cal.observed_frequency, cal.mean_predicted, atol=0.01)
    exact = calibration(z.astype(float), z)
    assert exact.brier == 0.0 and exact.ece == 0.0
    assert np.isnan(calibration([0.01], [0]).ece_above)


# --- bootstrap and splits ------------------------------------------------------------------------


def _frames(num_scenes=12, per_scene=30, seed=3):
    rng = np.random.default_rng(seed)
    scene_ids = np.repeat([f"s{i}" for i in range(num_scenes)], per_scene)
    scene_effect = np.repeat(rng.normal(0, 0.1, num_scenes), per_scene)
    values = 0.6 + scene_effect + rng.normal(0, 0.05, len(scene_ids))
    return scene_ids, values


def test_bootstrap_identical_methods_and_constant_shift():
    scene_ids, values = _frames()
    out = scene_bootstrap(
        {"lon": values, "same": values.copy(), "shifted": values - 0.125},
        scene_ids,
        num_resamples=500,
        seed=7,
        differences=[("lon", "same"), ("lon", "shifted")],
    )
    same = out["lon - same"]
    assert same.low <= 0.0 <= same.high and same.width == 0.0
    shift = out["lon - shifted"]
    assert shift.mean == pytest.approx(0.125)
    assert shift.low == pytest.approx(0.125, abs=1e-12)
    assert shift.high == pytest.approx(0.125, abs=1e-12)
    lon = out["lon"]
    assert lon.low < lon.mean < lon.high and lon.num_scenes == 12
    assert lon.num_actor_frames == 360 and lon.confidence == 0.95
    again = scene_bootstrap({"lon": values}, scene_ids, num_resamples=500, seed=7)
    assert again["lon"] == lon  # seeded


def test_bootstrap_resamples_whole_scenes():
    # Ten scenes of 100 frames; only one scene holds any signal.
    scene_ids = np.repeat(np.arange(10), 100)
    values = (scene_ids == 4).astype(float)
    out = scene_bootstrap({"m": values}, scene_ids, num_resamples=2000, seed=0)["m"]
    assert out.mean == pytest.approx(0.1)
    # That scene is missing from (9/10)^10 = 35 % of scene resamples, so the interval reaches 0;
    # resampling frames independently would give about 0.1 +- 0.02.
    assert out.low == 0.0 and out.high >= 0.25


def test_bootstrap_input_checks():
    scene_ids, values = _frames()
    with pytest.raises(ValueError, match="NaN"):
        scene_bootstrap({"a": np.where(values > 0.7, np.nan, values)}, scene_ids)
    with pytest.raises(ValueError, match="shape"):
        scene_bootstrap({"a": values[:-1]}, scene_ids)
    with pytest.raises(ValueError, match="no method 'b'"):
        scene_bootstrap({"a": values}, scene_ids, differences=[("a", "b")])


def test_split_by_intersection():
    scene_ids, values = _frames()
    mask = np.arange(len(values)) % 3 == 0
    parts = split_by_intersection({"lon": values, "mtp": values * 0.5}, scene_ids, mask)
    inside, outside = parts["intersection"], parts["not_intersection"]
    assert len(inside.index) + len(outside.index) == len(values)
    np.testing.assert_array_equal(inside.values_by_method["lon"], values[mask])
    np.testing.assert_array_equal(outside.scene_ids, scene_ids[~mask])
    out = scene_bootstrap(inside.values_by_method, inside.scene_ids, num_resamples=100)
    assert out["mtp"].mean == pytest.approx(values[mask].mean() * 0.5)
    with pytest.raises(ValueError, match="mask"):
        split_by_intersection({"lon": values}, scene_ids, mask[:-1])
