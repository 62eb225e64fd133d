"""Data-driven initialisation (method.md §2.5): k-means on frames, then per-cluster statistics.

The clustering is :func:`scipy.cluster.vq.kmeans2` with k-means++ seeding, restarted ``n_init``
times from one generator seeded by ``seed`` (so a seed gives the same clusters every time); the
restart with the lowest inertia wins. :func:`cluster_statistics` turns the labelled frames into
HMM parameters; :func:`kmeans_params` (NumPy arrays) and :func:`kmeans_init` (an ``HMMParams``)
are the two entry points.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from scipy.cluster.vq import kmeans2, vq

from ..errors import InvalidValueError

__all__ = ["kmeans", "cluster_statistics", "kmeans_params", "kmeans_init", "MAX_INIT_FRAMES"]

MAX_INIT_FRAMES = 5000
"""k-means runs on at most this many frames (a seeded random subset); all frames are then labelled."""


def kmeans(x: np.ndarray, k: int, *, seed: int = 0, n_init: int = 10, max_iter: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """k-means (:func:`scipy.cluster.vq.kmeans2`, k-means++ seeding), best of ``n_init`` restarts.

    Every restart runs Lloyd iterations until no label changes (at most ``max_iter``); the restart
    with the lowest inertia (sum of squared distances to the nearest centre) is kept. An empty
    cluster keeps its previous centre.
    The restarts draw from one ``numpy.random.Generator`` seeded with ``seed``: deterministic.

    Args:
        x: ``(M, D)`` points. k: number of clusters (``<= M``).

    Returns:
        ``(centres (k, D), labels (M,))``, each point labelled with its nearest centre.
    """
    x = np.asarray(x, dtype=np.float64)
    m = x.shape[0]
    if k < 1 or k > m:
        raise InvalidValueError(f"k-means needs 1 <= k <= number of frames ({m}), got k={k}")
    if not np.all(np.isfinite(x)):
        raise InvalidValueError("k-means needs finite points (NaN or inf found)")
    rng = np.random.default_rng(seed)
    best = (np.inf, None, None)
    for _ in range(max(int(n_init), 1)):
        with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
            # Fewer than k distinct points: k-means++ divides 0 by 0 and some clusters stay empty.
            warnings.filterwarnings("ignore", message="One of the clusters is empty", category=UserWarning)
            centres, labels = kmeans2(x, int(k), iter=1, minit="++", rng=rng, check_finite=False)
            # kmeans2 has no convergence test (its ``thresh`` is unused): one Lloyd step per call
            # until the labels stop changing, at most ``max_iter`` steps.
            for _ in range(int(max_iter) - 1):
                centres, new = kmeans2(x, centres, iter=1, minit="matrix", check_finite=False)
                if np.array_equal(new, labels):
                    break
                labels = new
        labels, dist = vq(x, centres, check_finite=False)
        inertia = float(np.sum(dist * dist))
        if inertia < best[0]:
            best = (inertia, centres, labels.astype(np.int64))
    return best[1], best[2]


def cluster_statistics(frames: np.ndarray, labels: np.ndarray, lengths: Sequence[int], centres: np.ndarray, *,
                       min_variance: float = 1e-3, smoothing: float = 1.0):
    """HMM parameters from frames labelled by cluster (method.md §2.5), as float64 NumPy arrays.

    Per cluster: the mean of its frames (its centre when it has none) and their diagonal variance
    plus ``min_variance`` (the global variance for clusters of < 2 frames); :math:`\\pi` from the
    first-frame labels and :math:`A` from label transitions, each with ``smoothing`` pseudo-counts
    per entry so no entry is zero.

    Args:
        frames: ``(M, D)`` the frames of all sequences, concatenated.
        labels: ``(M,)`` cluster of each frame, in ``[0, Q)``.
        lengths: frame count of each sequence (summing to ``M``), in the order of ``frames``.
        centres: ``(Q, D)`` cluster centres.

    Returns:
        ``(initial_probs (Q,), transition_matrix (Q, Q), means (Q, D), variances (Q, D))``.
    """
    frames = np.asarray(frames, dtype=np.float64)
    q = centres.shape[0]
    glob = frames.var(axis=0)
    means = np.array(centres, dtype=np.float64)
    var = np.empty_like(means)
    for j in range(q):
        members = frames[labels == j]
        if members.shape[0] > 0:
            means[j] = members.mean(axis=0)
        var[j] = members.var(axis=0) if members.shape[0] > 1 else glob
    var = np.maximum(var, 0.0) + min_variance
    pi = np.full(q, float(smoothing))
    a = np.full((q, q), float(smoothing))
    for lab in np.split(labels, np.cumsum(lengths)[:-1]):
        pi[lab[0]] += 1
        np.add.at(a, (lab[:-1], lab[1:]), 1.0)
    return pi / pi.sum(), a / a.sum(axis=1, keepdims=True), means, var


def _cluster_frames(seqs: Sequence[np.ndarray], q: int, seed: int, n_init: int, max_frames: int | None):
    """``(frames, labels, lengths, centres)``: k-means on (a seeded subset of) all frames."""
    frames = np.concatenate([np.asarray(s, np.float64) for s in seqs], axis=0)
    total = frames.shape[0]
    if q > total:
        raise InvalidValueError(f"num_states={q} exceeds the number of training frames ({total}); "
                                "use fewer states or more data")
    if max_frames is None or total <= max_frames:
        centres, labels = kmeans(frames, q, seed=seed, n_init=n_init)
    else:
        rng = np.random.default_rng(seed)
        sub = frames[np.sort(rng.choice(total, max_frames, replace=False))]
        centres, _ = kmeans(sub, q, seed=seed, n_init=n_init)
        labels = vq(frames, centres, check_finite=False)[0].astype(np.int64)
    return frames, labels, [np.shape(s)[0] for s in seqs], centres


def kmeans_params(seqs: Sequence[np.ndarray], num_states: int, *, seed: int = 0, n_init: int = 10,
                  min_variance: float = 1e-3, max_frames: int = MAX_INIT_FRAMES):
    """Initial HMM parameters from k-means (method.md §2.5), as float64 NumPy arrays.

    :func:`kmeans` (``n_init`` restarts) on all frames, or on a seeded random subset of
    ``max_frames`` frames for large data; every frame then gets its nearest centre, and
    :func:`cluster_statistics` (one pseudo-count per entry of :math:`\\pi` and :math:`A`) gives
    the parameters.

    Returns:
        ``(initial_probs (Q,), transition_matrix (Q, Q), means (Q, D), variances (Q, D))``.

    Raises:
        InvalidValueError: ``num_states`` larger than the number of frames.
    """
    frames, labels, lengths, centres = _cluster_frames(seqs, int(num_states), seed, n_init, max_frames)
    return cluster_statistics(frames, labels, lengths, centres, min_variance=min_variance)


def kmeans_init(sequences: Sequence[np.ndarray], num_states: int, *, seed: int = 0, n_init: int = 10,
                min_variance: float = 1e-3, smoothing: float = 1.0):
    """Initial :class:`~posehmm.hmm.HMMParams` from k-means on all frames.

    :func:`kmeans` on every frame, then :func:`cluster_statistics` with additive ``smoothing``
    for ``initial_probs`` and ``transition_matrix``. Returns ``(params, labels_per_sequence)``.
    """
    import jax.numpy as jnp

    from ..params import HMMParams

    frames, labels, lengths, centres = _cluster_frames(sequences, int(num_states), seed, n_init, None)
    pi, a, means, var = cluster_statistics(frames, labels, lengths, centres, min_variance=min_variance,
                                           smoothing=smoothing)
    params = HMMParams(jnp.asarray(pi), jnp.asarray(a), jnp.asarray(means), jnp.asarray(0.5 * np.log(var)))
    return params, np.split(labels, np.cumsum(lengths)[:-1])
