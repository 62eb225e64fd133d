"""k-means initialisation (posehmm.learn.init): SciPy's kmeans2, restarts, and the shared statistics."""

from __future__ import annotations

import numpy as np
import pytest

from posehmm.errors import InvalidValueError
from posehmm.learn.init import cluster_statistics, kmeans, kmeans_init, kmeans_params


def _blobs(seed: int, n: int = 600, k: int = 4, d: int = 3, spread: float = 10.0):
    rng = np.random.default_rng(seed)
    centres = np.concatenate([np.zeros((1, d)), np.eye(d), -np.eye(d)])[:k] * spread  # pairwise >= spread apart
    truth = rng.integers(0, k, n)
    return centres[truth] + rng.normal(size=(n, d)), truth, centres


def test_kmeans_is_deterministic_per_seed_and_finds_separated_clusters():
    x, truth, centres = _blobs(0)
    c1, l1 = kmeans(x, 4, seed=3)
    c2, l2 = kmeans(x, 4, seed=3)
    np.testing.assert_array_equal(c1, c2)
    np.testing.assert_array_equal(l1, l2)
    # Same partition as the truth (up to a relabelling) and centres near the true ones.
    pairs = {(int(a), int(b)) for a, b in zip(l1, truth)}
    assert len(pairs) == 4
    order = [next(a for a, b in pairs if b == j) for j in range(4)]
    np.testing.assert_allclose(c1[order], centres, atol=0.3)
    # Labels are the nearest centres.
    d2 = ((x[:, None, :] - c1[None]) ** 2).sum(-1)
    np.testing.assert_array_equal(l1, d2.argmin(1))


def test_more_restarts_never_increase_the_inertia():
    x, _, _ = _blobs(1, n=400, k=6, spread=3.0)

    def inertia(n_init):
        c, lab = kmeans(x, 6, seed=0, n_init=n_init)
        return ((x - c[lab]) ** 2).sum()

    assert inertia(10) <= inertia(1) + 1e-9


def test_degenerate_data_gives_no_warning():
    x = np.repeat(np.arange(3.0), 4)[:, None]  # 3 distinct points, 5 clusters
    c, lab = kmeans(x, 5, seed=0)               # warnings are errors in this suite
    assert c.shape == (5, 1) and set(np.unique(c[lab]).tolist()) == {0.0, 1.0, 2.0}
    pi, a, means, var = kmeans_params([x], 5, seed=0)
    assert np.all(np.isfinite(means)) and np.all(var > 0)


def test_kmeans_rejects_bad_input():
    with pytest.raises(InvalidValueError, match="1 <= k"):
        kmeans(np.zeros((3, 2)), 4)
    with pytest.raises(InvalidValueError, match="finite"):
        kmeans(np.array([[0.0], [np.nan]]), 1)
    with pytest.raises(InvalidValueError, match="exceeds the number of training frames"):
        kmeans_params([np.zeros((3, 2))], 4)


def test_init_and_params_share_the_cluster_statistics():
    x, _, _ = _blobs(2, n=500)
    seqs = [x[:200], x[200:350], x[350:]]
    pi, a, means, var = kmeans_params(seqs, 4, seed=5, min_variance=1e-2)
    params, labels = kmeans_init(seqs, 4, seed=5, min_variance=1e-2)
    np.testing.assert_allclose(np.asarray(params.initial_probs), pi, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(params.transition_matrix), a, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(params.means), means, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(params.log_sigma), 0.5 * np.log(var), rtol=1e-12)
    assert [lab.shape[0] for lab in labels] == [200, 150, 150]
    # The statistics by hand: counts plus one pseudo-count, member means and variances.
    lab = np.concatenate(labels)
    counts = np.ones((4, 4))
    for s in labels:
        np.add.at(counts, (s[:-1], s[1:]), 1.0)
    np.testing.assert_allclose(a, counts / counts.sum(1, keepdims=True), rtol=1e-12)
    first = np.ones(4)
    for s in labels:
        first[s[0]] += 1
    np.testing.assert_allclose(pi, first / first.sum(), rtol=1e-12)
    for j in range(4):
        np.testing.assert_allclose(means[j], x[lab == j].mean(0), rtol=1e-12)
        np.testing.assert_allclose(var[j], x[lab == j].var(0) + 1e-2, rtol=1e-12)


def test_cluster_statistics_smoothing_and_small_clusters():
    frames = np.array([[0.0], [0.1], [5.0], [9.0]])
    labels = np.array([0, 0, 1, 2])
    centres = np.array([[0.05], [5.0], [9.0]])
    pi, a, means, var = cluster_statistics(frames, labels, [2, 2], centres, min_variance=0.5, smoothing=0.1)
    np.testing.assert_allclose(pi, np.array([1.1, 1.1, 0.1]) / 2.3)
    np.testing.assert_allclose(a[0], np.array([1.1, 0.1, 0.1]) / 1.3)
    np.testing.assert_allclose(means.ravel(), [0.05, 5.0, 9.0])
    np.testing.assert_allclose(var.ravel(), [0.0025 + 0.5, frames.var() + 0.5, frames.var() + 0.5])


def test_large_data_clusters_a_seeded_subset_and_labels_every_frame():
    x, truth, _ = _blobs(4, n=3000)
    p1 = kmeans_params([x[:1000], x[1000:]], 4, seed=1, max_frames=500)
    p2 = kmeans_params([x[:1000], x[1000:]], 4, seed=1, max_frames=500)
    for u, v in zip(p1, p2):
        np.testing.assert_array_equal(u, v)
    full = kmeans_params([x[:1000], x[1000:]], 4, seed=1)
    # Separated clusters: the subset finds the same clusters, so the statistics agree.
    order = np.argsort(p1[2][:, 0])
    ref = np.argsort(full[2][:, 0])
    np.testing.assert_allclose(p1[2][order], full[2][ref], atol=1e-9)
