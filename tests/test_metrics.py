"""Metric functions (posehmm.metrics) against hand-computed values, NumPy and scikit-image."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from skimage.metrics import structural_similarity

from posehmm import metrics
from posehmm.errors import InvalidValueError, PosehmmError, ShapeError

RTOL, ATOL = 1e-10, 1e-12  # float64 identities


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(seed)


# =========================================================================== reconstruction


def test_pcc_of_linear_function_is_one_and_of_negation_minus_one():
    true = _rng(0).normal(size=(20, 3))
    pred = np.stack([2.0 * true[:, 0] + 3.0, -0.5 * true[:, 1], true[:, 2] ** 3], axis=1)
    hidden = metrics.hide_mask(20, 3, [0, 1, 2])
    r = metrics.pcc_per_channel(true, pred, hidden)
    np.testing.assert_allclose(r[:2], [1.0, -1.0], rtol=RTOL, atol=ATOL)
    expected = np.corrcoef(true[:10, 2], pred[:10, 2])[0, 1]
    np.testing.assert_allclose(r[2], expected, rtol=RTOL, atol=ATOL)
    assert abs(r[2]) < 1.0 - 1e-3  # a cubic is not a linear function of its argument


def test_pcc_matches_corrcoef_with_per_channel_hidden_frames():
    rng = _rng(1)
    true = rng.normal(size=(30, 5))
    pred = 0.6 * true + rng.normal(size=(30, 5))
    hidden = rng.random((30, 5)) < 0.5
    pred_with_nan = np.where(hidden, pred, np.nan)  # entries outside `hidden` are never read
    r = metrics.pcc_per_channel(true, pred_with_nan, hidden)
    for d in range(5):
        h = hidden[:, d]
        np.testing.assert_allclose(r[d], np.corrcoef(true[h, d], pred[h, d])[0, 1], rtol=RTOL, atol=ATOL)


def test_pcc_is_nan_where_undefined():
    true = _rng(2).normal(size=(8, 5))
    pred = true + 0.1
    true[:, 1] = 4.0           # true constant over hidden frames
    pred[:, 2] = -1.0          # prediction constant
    hidden = np.ones((8, 5), dtype=bool)
    hidden[:, 3] = False       # not hidden
    hidden[1:, 4] = False      # one hidden frame only
    r = metrics.pcc_per_channel(true, pred, hidden)
    np.testing.assert_allclose(r[0], 1.0, rtol=RTOL, atol=ATOL)
    assert np.isnan(r[1:]).all()


def test_pcc_of_a_constant_with_float_rounding_is_undefined():
    # a posterior mean sum_q gamma_tq mu_q with equal state means is constant up to rounding
    rng = _rng(12)
    gammas = rng.dirichlet(np.ones(3), size=10)
    rounded = gammas @ np.full(3, 0.1)
    assert np.unique(rounded).size > 1 and rounded.std() < 1e-15   # the rounding is really there
    signal = np.linspace(-1.0, 1.0, 10)
    hidden = np.ones((10, 2), dtype=bool)
    r = metrics.pcc_per_channel(np.stack([signal, rounded], 1), np.stack([rounded, signal], 1), hidden)
    assert np.isnan(r).all()   # constant prediction (channel 0) and constant truth (channel 1)


def test_reconstruction_scores_by_hand():
    # sequence A: both channels hidden in the first half (frames 0-2 of 6)
    true_a = np.array([[1, 0], [2, 1], [3, 0], [9, 9], [9, 9], [9, 9]], dtype=float)
    pred_a = np.array([[1, 0], [2, -1], [4, 0], [0, 0], [0, 0], [0, 0]], dtype=float)
    hid_a = metrics.hide_mask(6, 2, [0, 1])
    # channel 0: x = [1,2,3], y = [1,2,4]: r = 3 / sqrt(2 * 42/9) = 9 / sqrt(84); channel 1: r = -1
    r_a = [9.0 / math.sqrt(84.0), -1.0]
    pcc_a = sum(r_a) / 2
    mse_a = (1.0 + 4.0) / 6.0
    # sequence B: channel 1 hidden in frames 0-1 of 4: true [1,3], pred [2,5]: r = 1, errors 1 and 2
    true_b = np.array([[0, 1], [0, 3], [0, 7], [0, 8]], dtype=float)
    pred_b = np.array([[5, 2], [5, 5], [5, 5], [5, 5]], dtype=float)
    hid_b = metrics.hide_mask(4, 2, [1])
    pcc_b, mse_b = 1.0, (1.0 + 4.0) / 2.0

    out = metrics.reconstruction_scores([(true_a, pred_a, hid_a), (true_b, pred_b, hid_b)])
    np.testing.assert_allclose(out["per_sequence"][0]["pcc_per_channel"], r_a, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose([s["pcc"] for s in out["per_sequence"]], [pcc_a, pcc_b], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose([s["mse"] for s in out["per_sequence"]], [mse_a, mse_b], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["pcc"], (pcc_a + pcc_b) / 2, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["pcc_std"], abs(pcc_a - pcc_b) / 2, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["mse"], 10.0 / 8.0, rtol=RTOL, atol=ATOL)  # pooled over 8 hidden entries
    np.testing.assert_allclose(out["mse_sequence_mean"], (mse_a + mse_b) / 2, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["mse_std"], abs(mse_a - mse_b) / 2, rtol=RTOL, atol=ATOL)
    assert out["num_sequences"] == out["num_sequences_pcc"] == 2
    assert out["num_hidden_entries"] == 8
    assert out["per_sequence"][1]["hidden_channels"] == [1]


def test_constant_prediction_counts_zero_or_is_excluded_and_constant_truth_is_excluded():
    true = np.array([[1.0, 5.0, 1.0], [2.0, 5.0, 3.0], [4.0, 5.0, 2.0]])
    pred = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 0.0], [4.0, 3.0, 0.0]])  # ch2: constant prediction
    hidden = np.ones((3, 3), dtype=bool)
    zero = metrics.reconstruction_scores([(true, pred, hidden)])
    np.testing.assert_allclose(zero["pcc"], (1.0 + 0.0) / 2, rtol=RTOL, atol=ATOL)   # ch1 (true constant) excluded
    assert zero["num_undefined_channels"] == 1 and zero["num_constant_prediction_channels"] == 1
    excl = metrics.reconstruction_scores([(true, pred, hidden)], constant_prediction="exclude")
    np.testing.assert_allclose(excl["pcc"], 1.0, rtol=RTOL, atol=ATOL)
    # a sequence whose every channel is undefined is left out of the PCC mean, not of the MSE
    flat = metrics.reconstruction_scores([(true[:, 1:2], pred[:, 1:2], hidden[:, 1:2])])
    assert math.isnan(flat["pcc"]) and flat["num_sequences_pcc"] == 0
    np.testing.assert_allclose(flat["mse"], (16 + 9 + 4) / 3, rtol=RTOL, atol=ATOL)


def test_hide_mask():
    m = metrics.hide_mask(5, 4, [2, 0])
    expected = np.zeros((5, 4), dtype=bool)
    expected[:3, [0, 2]] = True  # ceil(5 / 2) = 3 frames
    np.testing.assert_array_equal(m, expected)
    assert metrics.hide_mask(60, 4, [1]).sum() == 30
    np.testing.assert_array_equal(metrics.hide_mask(3, 2, [1], frames="all"), [[False, True]] * 3)


@pytest.mark.parametrize("args, kwargs, needle", [
    ((5, 4, [4]), {}, "channel_idx"),
    ((5, 4, [-1]), {}, "channel_idx"),
    ((5, 4, []), {}, "channel_idx"),
    ((5, 4, [0.5]), {}, "channel_idx"),
    ((0, 4, [0]), {}, "num_frames"),
    ((5, 4, [0]), {"frames": "second-half"}, "frames"),
])
def test_hide_mask_bad_input(args, kwargs, needle):
    with pytest.raises(InvalidValueError, match=needle):
        metrics.hide_mask(*args, **kwargs)


def test_reconstruction_bad_input_names_the_argument():
    t = _rng(3).normal(size=(6, 2))
    h = metrics.hide_mask(6, 2, [0])
    good = (t, t + 1.0, h)
    with pytest.raises(ShapeError, match=r"sequences\[1\]\.pred"):
        metrics.reconstruction_scores([good, (t, t[:5], h)])
    t_nan = t.copy()
    t_nan[1, 0] = np.nan
    with pytest.raises(InvalidValueError, match=r"sequences\[0\]\.true.*non-finite"):
        metrics.reconstruction_scores([(t_nan, t, h)])
    t_nan_observed = t.copy()
    t_nan_observed[1, 1] = np.nan  # NaN on an observed entry is never read
    assert np.isfinite(metrics.reconstruction_scores([(t_nan_observed, t, h)])["mse"])
    with pytest.raises(InvalidValueError, match="hides no entry"):
        metrics.reconstruction_scores([(t, t, np.zeros((6, 2), dtype=bool))])
    with pytest.raises(InvalidValueError, match="hidden"):
        metrics.reconstruction_scores([(t, t, h * 2)])
    with pytest.raises(ShapeError, match="hidden"):
        metrics.pcc_per_channel(t, t, h[:, :1])
    with pytest.raises(ShapeError, match="true"):
        metrics.pcc_per_channel(t[:, 0], t[:, 0], h[:, 0])
    with pytest.raises(InvalidValueError, match="non-empty"):
        metrics.reconstruction_scores([])
    with pytest.raises(InvalidValueError, match="constant_prediction"):
        metrics.reconstruction_scores([good], constant_prediction="drop")
    with pytest.raises(InvalidValueError, match="empty"):
        metrics.pcc_per_channel(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2), dtype=bool))


# =========================================================================== SSIM


def _skimage_ssim(a_td: np.ndarray, b_td: np.ndarray, data_range: float) -> float:
    """scikit-image's SSIM on D x T images over the common length, with the documented window."""
    n = min(len(a_td), len(b_td))
    a, b = a_td[:n].T, b_td[:n].T
    side = min(a.shape)
    win = min(7, side if side % 2 else side - 1)
    return structural_similarity(a, b, data_range=data_range, win_size=win)


def _smooth(rng: np.random.Generator, t: int, d: int) -> np.ndarray:
    """A smooth random (T, D) sequence (so SSIM values are spread, not all near 0)."""
    x = np.cumsum(rng.normal(size=(t, d)), axis=0)
    return (x - x.mean()) / x.std()


@pytest.mark.parametrize("shape", [(30, 8), (12, 5), (9, 4), (40, 3)])
def test_ssim_matrix_matches_scikit_image(shape):
    rng = _rng(4)
    seqs = [_smooth(rng, *shape) for _ in range(3)] + [rng.normal(size=shape), _smooth(rng, shape[0] + 4, shape[1])]
    data_range = 6.5
    ref = _smooth(rng, shape[0] + 2, shape[1]) * 1.5
    got_within = metrics.largest_ssim(seqs, data_range=data_range)
    got_ref = metrics.largest_ssim(seqs, [ref, seqs[0] * 0.5], data_range=data_range)
    for i, x in enumerate(seqs):
        others = [_skimage_ssim(x, y, data_range) for j, y in enumerate(seqs) if j != i]
        np.testing.assert_allclose(got_within[i], max(others), rtol=RTOL, atol=ATOL)
        vs_ref = max(_skimage_ssim(x, y, data_range) for y in (ref, seqs[0] * 0.5))
        np.testing.assert_allclose(got_ref[i], vs_ref, rtol=RTOL, atol=ATOL)


def test_identical_images_have_ssim_one_and_self_is_excluded():
    rng = _rng(5)
    x, y, z = (_smooth(rng, 20, 7) for _ in range(3))
    got = metrics.largest_ssim([x, x.copy(), y, z])
    np.testing.assert_allclose(got[:2], 1.0, rtol=RTOL, atol=ATOL)  # the duplicate, by position
    r = max(float(s.max()) for s in (x, y, z)) - min(float(s.min()) for s in (x, y, z))
    np.testing.assert_allclose(got[2], max(_skimage_ssim(y, o, r) for o in (x, z)), rtol=RTOL, atol=ATOL)
    assert got[2] < 0.99
    # a lone sequence against itself would be 1: the within-set reading needs at least two
    with pytest.raises(InvalidValueError, match="at least 2"):
        metrics.average_largest_ssim([x])


def test_largest_ssim_finds_the_known_nearest_neighbour():
    rng = _rng(6)
    ref = [_smooth(rng, 25, 9) for _ in range(4)]
    source = [2, 0, 3, 1, 2]
    gen = [ref[k] + 0.05 * rng.normal(size=ref[k].shape) for k in source]
    data_range = 8.0
    got = metrics.largest_ssim(gen, ref, data_range)
    for i, k in enumerate(source):
        scores = [_skimage_ssim(gen[i], r, data_range) for r in ref]
        assert int(np.argmax(scores)) == k
        np.testing.assert_allclose(got[i], scores[k], rtol=RTOL, atol=ATOL)
        assert got[i] > 0.9 > max(s for j, s in enumerate(scores) if j != k)
    np.testing.assert_allclose(metrics.average_largest_ssim(gen, ref, data_range), got.mean(), rtol=RTOL, atol=ATOL)


def test_ssim_layouts_default_range_and_training_row():
    rng = _rng(7)
    seqs = [_smooth(rng, 15, 6) for _ in range(4)]
    r = max(float(s.max()) for s in seqs) - min(float(s.min()) for s in seqs)
    td = metrics.average_largest_ssim(seqs)
    np.testing.assert_allclose(td, metrics.average_largest_ssim(seqs, data_range=r), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(td, metrics.average_largest_ssim([s.T for s in seqs], layout="DT"),
                               rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(td, metrics.average_largest_ssim(np.stack(seqs)), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(metrics.ssim_training(seqs), td, rtol=RTOL, atol=ATOL)


def test_ssim_bad_input():
    rng = _rng(8)
    a, b = rng.normal(size=(10, 4)), rng.normal(size=(10, 5))
    with pytest.raises(ShapeError, match=r"generated\[1\] has 5 channels"):
        metrics.average_largest_ssim([a, b])
    with pytest.raises(ShapeError, match="reference"):
        metrics.average_largest_ssim([a, a], [b])
    bad = a.copy()
    bad[3, 2] = np.inf
    with pytest.raises(InvalidValueError, match=r"generated\[0\].*non-finite"):
        metrics.average_largest_ssim([bad, a])
    with pytest.raises(InvalidValueError, match=r"reference\[0\]"):
        metrics.ssim_training([np.full((10, 4), np.nan), a])
    with pytest.raises(InvalidValueError, match="at least 3 x 3"):
        metrics.average_largest_ssim([a[:, :2], a[:, 1:3]])
    with pytest.raises(InvalidValueError, match="data_range"):
        metrics.average_largest_ssim([np.ones((8, 4)), np.ones((8, 4))])
    with pytest.raises(InvalidValueError, match="win_size"):
        metrics.average_largest_ssim([a, a], win_size=4)
    with pytest.raises(InvalidValueError, match="layout"):
        metrics.average_largest_ssim([a, a], layout="NTD")
    with pytest.raises(InvalidValueError, match="at least 1"):
        metrics.average_largest_ssim([], [a])


# =========================================================================== MMD, windows, diversity


def _mmd_brute(a, b, sigma):
    k = lambda x, y: math.exp(-float(np.sum((x - y) ** 2)) / (2 * sigma * sigma))  # noqa: E731
    n, m = len(a), len(b)
    kaa = sum(k(a[i], a[j]) for i in range(n) for j in range(n) if i != j) / (n * (n - 1))
    kbb = sum(k(b[i], b[j]) for i in range(m) for j in range(m) if i != j) / (m * (m - 1))
    kab = sum(k(a[i], b[j]) for i in range(n) for j in range(m)) / (n * m)
    return kaa + kbb - 2 * kab


def test_mmd_matches_brute_force_double_loop():
    rng = _rng(9)
    a, b = rng.normal(size=(4, 3)), rng.normal(size=(5, 3)) + 0.7
    np.testing.assert_allclose(metrics.mmd_rbf(a, b, bandwidth=1.3), _mmd_brute(a, b, 1.3), rtol=RTOL, atol=ATOL)
    pooled = np.concatenate([a, b])
    dists = [float(np.linalg.norm(pooled[i] - pooled[j])) for i in range(9) for j in range(i + 1, 9)]
    sigma = float(np.median(dists))
    np.testing.assert_allclose(metrics.median_bandwidth(a, b), sigma, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(metrics.mmd_rbf(a, b), _mmd_brute(a, b, sigma), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(metrics.mmd_rbf(a, a.copy(), bandwidth=1.0), _mmd_brute(a, a, 1.0),
                               rtol=RTOL, atol=ATOL)


def test_mmd_is_unbiased_for_one_distribution_and_positive_for_a_shift():
    rng = _rng(10)
    # 400 replicates of tiny samples: the unbiased estimator averages to 0 (the biased V-statistic
    # would average about 2 (1 - E k) / n ~ 0.1 here); 5 standard errors: failure rate ~ 6e-7
    draws = np.array([metrics.mmd_rbf(rng.normal(size=(8, 2)), rng.normal(size=(8, 2)), bandwidth=1.0)
                      for _ in range(400)])
    assert abs(draws.mean()) < 5 * draws.std(ddof=1) / math.sqrt(draws.size)
    assert draws.std() > 0.01  # the replicates really vary
    same = metrics.mmd_rbf(rng.normal(size=(200, 2)), rng.normal(size=(200, 2)))
    shifted = metrics.mmd_rbf(rng.normal(size=(200, 2)), rng.normal(size=(200, 2)) + 1.0)
    assert abs(same) < 0.02
    assert shifted > 0.1


def test_mmd_all_identical_points_is_zero():
    a = np.ones((3, 2))
    assert metrics.median_bandwidth(a, a) == 1.0
    np.testing.assert_allclose(metrics.mmd_rbf(a, a), 0.0, rtol=RTOL, atol=ATOL)


def test_mmd_bad_input():
    a = np.zeros((4, 3))
    with pytest.raises(ShapeError, match="b has 2 features"):
        metrics.mmd_rbf(a, np.zeros((4, 2)))
    with pytest.raises(InvalidValueError, match="b needs at least 2 points"):
        metrics.mmd_rbf(a, np.zeros((1, 3)))
    with pytest.raises(InvalidValueError, match="a has 1 non-finite"):
        metrics.mmd_rbf(np.array([[0, 0, np.nan], [1, 1, 1]]), a)
    with pytest.raises(InvalidValueError, match="bandwidth"):
        metrics.mmd_rbf(a, a, bandwidth=0.0)
    with pytest.raises(ShapeError, match="a must be a 2-D"):
        metrics.mmd_rbf(np.zeros(4), a)


def test_cut_windows_and_stack_frames():
    x = np.arange(14.0).reshape(7, 2)   # frames [0,1], [2,3], ...
    y = np.arange(100.0, 104.0).reshape(2, 2)
    w = metrics.cut_windows([x, y], 3)
    np.testing.assert_array_equal(w, [[0, 1, 2, 3, 4, 5], [6, 7, 8, 9, 10, 11]])  # y is too short
    w2 = metrics.cut_windows([x], 3, stride=2)
    np.testing.assert_array_equal(w2[:, :2], [[0, 1], [4, 5], [8, 9]])
    np.testing.assert_array_equal(metrics.cut_windows([x.T], 3, layout="DT"), w[:2])
    np.testing.assert_array_equal(metrics.stack_frames([x, y]), np.concatenate([x, y]))
    with pytest.raises(InvalidValueError, match="width=8 exceeds every sequence"):
        metrics.cut_windows([x, y], 8)
    with pytest.raises(InvalidValueError, match="stride"):
        metrics.cut_windows([x], 3, stride=0)


def test_diversity_by_hand():
    x0, x1, x2 = np.zeros((5, 2)), np.full((5, 2), 2.0), np.full((3, 2), -1.0)
    # pairs over the common length: (0,1) -> 2, (0,2) -> 1, (1,2) -> 3
    np.testing.assert_allclose(metrics.diversity([x0, x1, x2]), 2.0, rtol=RTOL, atol=ATOL)
    x3 = np.zeros((4, 2))
    x3[:, 0] = [1.0, -1.0, 1.0, -1.0]   # RMS over (t, d) against zeros: sqrt(4 / 8)
    np.testing.assert_allclose(metrics.diversity([np.zeros((4, 2)), x3]), math.sqrt(0.5), rtol=RTOL, atol=ATOL)
    with pytest.raises(InvalidValueError, match="at least 2"):
        metrics.diversity([x0])


def test_synthesis_scores_agree_with_the_parts():
    rng = _rng(11)
    gen = [_smooth(rng, 24, 5) for _ in range(4)]
    ref = [_smooth(rng, 30, 5) for _ in range(3)]
    out = metrics.synthesis_scores(gen, ref, window=6, max_points=50)
    r = max(float(s.max()) for s in ref) - min(float(s.min()) for s in ref)   # the reference's range
    np.testing.assert_allclose(out["data_range"], r, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["ssim_vs_generated"], metrics.average_largest_ssim(gen, data_range=r),
                               rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["ssim_vs_reference"], metrics.average_largest_ssim(gen, ref, r),
                               rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["ssim_training"], metrics.ssim_training(ref), rtol=RTOL, atol=ATOL)
    # frames: 96 generated -> 50 evenly spaced; 90 reference -> 50; windows: 16 and 15, none thinned
    assert out["mmd"]["num_points_frames"] == [50, 50] and out["mmd"]["num_points_windows"] == [16, 15]
    wa, wb = metrics.cut_windows(gen, 6), metrics.cut_windows(ref, 6)
    np.testing.assert_allclose(out["mmd"]["windows"], metrics.mmd_rbf(wa, wb), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["mmd"]["bandwidth_windows"], metrics.median_bandwidth(wa, wb), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["diversity"], metrics.diversity(gen), rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(out["diversity_training"], metrics.diversity(ref), rtol=RTOL, atol=ATOL)
    assert out["num_generated"] == 4 and out["num_reference"] == 3 and out["mmd"]["window"] == 6
    with pytest.raises(InvalidValueError, match="generated: width=40"):
        metrics.synthesis_scores(gen, ref, window=40)
    with pytest.raises(ShapeError, match="reference has 4 channels"):
        metrics.synthesis_scores(gen, [s[:, :4] for s in ref])


# =========================================================================== likelihood


def test_per_frame_log_likelihood_by_hand():
    total, lengths = [-120.0, -60.0], [60, 20]          # per frame: -2 and -3
    np.testing.assert_allclose(metrics.per_sequence_log_likelihood(total, lengths), [-2.0, -3.0],
                               rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(metrics.per_frame_log_likelihood(total, lengths), -2.5, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(metrics.per_frame_log_likelihood(total, lengths, num_channels=2), -1.25,
                               rtol=RTOL, atol=ATOL)
    s = metrics.log_likelihood_summary(total, np.array(lengths), num_channels=2)
    np.testing.assert_allclose([s["mean"], s["std"], s["pooled"]], [-1.25, 0.25, -180.0 / 160.0],
                               rtol=RTOL, atol=ATOL)
    assert s["normalization"] == "per_frame_per_channel" and s["num_frames"] == 80 and s["num_sequences"] == 2
    np.testing.assert_allclose(metrics.per_frame_log_likelihood(-30.0, 10), -3.0, rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(metrics.per_frame_log_likelihood([-30.0], [10.0]), -3.0, rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("total, lengths, kwargs, exc, needle", [
    ([-1.0, -2.0], [3], {}, ShapeError, "lengths"),
    ([], [], {}, ShapeError, "total_log_likelihoods"),
    ([-1.0, np.nan], [3, 4], {}, InvalidValueError, "total_log_likelihoods"),
    ([-1.0, -np.inf], [3, 4], {}, InvalidValueError, "total_log_likelihoods"),
    ([-1.0, -2.0], [3, 0], {}, InvalidValueError, r"lengths\[1\]"),
    ([-1.0, -2.0], [3, 2.5], {}, InvalidValueError, "lengths"),
    ([-1.0, -2.0], [3, 4], {"num_channels": 0}, InvalidValueError, "num_channels"),
])
def test_likelihood_bad_input(total, lengths, kwargs, exc, needle):
    with pytest.raises(exc, match=needle):
        metrics.per_frame_log_likelihood(total, lengths, **kwargs)


# =========================================================================== package


def test_errors_are_posehmm_errors_and_import_is_light():
    assert issubclass(ShapeError, PosehmmError) and issubclass(InvalidValueError, PosehmmError)
    code = "import sys, posehmm.metrics; print(any(m in sys.modules for m in ('jax', 'skimage', 'matplotlib')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_rmse_deg_undoes_the_scaling_of_angle_channels():
    """rmse_deg = RMSE of (pred - true) * degrees_per_unit over hidden entries of angle channels only."""
    from posehmm.metrics.reconstruction import reconstruction_scores

    rng = np.random.default_rng(3)
    true = rng.normal(size=(10, 3))
    pred = true + np.array([0.5, -1.0, 7.0])                    # channel 2: not an angle (NaN scale)
    hidden = np.zeros((10, 3), bool)
    hidden[:5] = True
    scale = np.array([4.0, 2.0, np.nan])
    out = reconstruction_scores([(true, pred, hidden), (true, true, hidden)], degrees_per_unit=scale)
    want_first = np.sqrt(((0.5 * 4.0) ** 2 + (1.0 * 2.0) ** 2) / 2)
    assert out["per_sequence"][0]["rmse_deg"] == pytest.approx(want_first, rel=1e-12)
    assert out["per_sequence"][1]["rmse_deg"] == 0.0
    assert out["rmse_deg"] == pytest.approx(want_first / np.sqrt(2), rel=1e-12)   # pooled over both
    assert "rmse_deg" not in reconstruction_scores([(true, pred, hidden)])
    with pytest.raises(ShapeError, match="degrees_per_unit must have shape"):
        reconstruction_scores([(true, pred, hidden)], degrees_per_unit=scale[:2])


def test_pipeline_degrees_per_unit_is_the_angle_channels_scale():
    from posehmm.data.preprocess import Pipeline, PreprocessConfig
    from posehmm.datasets import demo_dataset

    motions = demo_dataset(subjects=(1,), trials=1, seconds=1.0)
    pipe = Pipeline.fit(motions, PreprocessConfig(target_fps=30.0))
    deg = pipe.degrees_per_unit()
    names = pipe.feature_names
    assert deg.shape == (pipe.feature_dim,)
    for i, name in enumerate(names):
        is_angle = name.rsplit("_", 1)[-1] in ("rx", "ry", "rz")
        assert np.isfinite(deg[i]) == is_angle, name
    x = np.asarray(pipe.transform_many(motions)[0])
    back = pipe.inverse(x + 1.0 / np.where(np.isfinite(deg), deg, 1.0), wrap=False).channels   # +1 degree
    base = pipe.inverse(x, wrap=False).channels
    kept_angles = [pipe.kept[i] for i in range(pipe.dim) if np.isfinite(deg[i])]
    np.testing.assert_allclose((back - base)[:, kept_angles], 1.0, atol=1e-9)
