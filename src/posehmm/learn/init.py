"""Data-driven initialisation (method.md §2.5): k-means on frames, then per-cluster statistics."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InvalidValueError


def kmeans(x: np.ndarray, k: int, *, seed: int = 0, n_init: int = 10, max_iter: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """Lloyd's k-means with k-means++ seeding, best of ``n_init`` restarts.

    Args:
        x: ``(M, D)`` points. k: number of clusters (``<= M``).

    Returns:
        ``(centres (k, D), labels (M,))``.
    """
    x = np.asarray(x, dtype=np.float64)
    m = x.shape[0]
    if k < 1 or k > m:
        raise InvalidValueError(f"k-means needs 1 <= k <= number of frames ({m}), got k={k}")
    rng = np.random.default_rng(seed)
    xx = np.einsum("md,md->m", x, x)
    best = (np.inf, None, None)
    for _ in range(n_init):
        centres = np.empty((k, x.shape[1]))
        centres[0] = x[rng.integers(m)]
        d2 = np.maximum(xx - 2 * x @ centres[0] + centres[0] @ centres[0], 0.0)
        for j in range(1, k):
            p = d2 / d2.sum() if d2.sum() > 0 else np.full(m, 1.0 / m)
            centres[j] = x[rng.choice(m, p=p)]
            d2 = np.minimum(d2, np.maximum(xx - 2 * x @ centres[j] + centres[j] @ centres[j], 0.0))
        labels = np.zeros(m, dtype=np.int64)
        for it in range(max_iter):
            dist = xx[:, None] - 2 * x @ centres.T + np.einsum("kd,kd->k", centres, centres)[None]
            new = np.argmin(dist, axis=1)
            if it > 0 and np.array_equal(new, labels):
                break
            labels = new
            for j in range(k):
                members = labels == j
                if members.any():
                    centres[j] = x[members].mean(axis=0)
                else:  # re-seed an empty cluster at the worst-fitted point
                    centres[j] = x[np.argmax(dist[np.arange(m), labels])]
        inertia = float(np.maximum(dist[np.arange(m), labels], 0).sum())
        if inertia < best[0]:
            best = (inertia, centres.copy(), labels.copy())
    return best[1], best[2]


def kmeans_init(sequences: Sequence[np.ndarray], num_states: int, *, seed: int = 0, n_init: int = 10,
                min_variance: float = 1e-3, smoothing: float = 1.0):
    """Initial :class:`~posehmm.hmm.HMMParams` from k-means on all frames.

    Means and diagonal variances (plus ``min_variance``) per cluster; ``initial_probs`` from the
    first-frame labels and ``transition_matrix`` from label transitions, both with additive
    ``smoothing`` so no entry is zero. Returns ``(params, labels_per_sequence)``.
    """
    import jax.numpy as jnp

    from ..params import HMMParams

    seqs = [np.asarray(s, dtype=np.float64) for s in sequences]
    frames = np.concatenate(seqs, axis=0)
    centres, labels = kmeans(frames, num_states, seed=seed, n_init=n_init)
    q = num_states
    var = np.empty_like(centres)
    glob = frames.var(axis=0)
    for j in range(q):
        members = frames[labels == j]
        var[j] = members.var(axis=0) if members.shape[0] > 1 else glob
    var = np.maximum(var, 0.0) + min_variance
    splits = np.cumsum([s.shape[0] for s in seqs])[:-1]
    per_seq = np.split(labels, splits)
    pi = np.full(q, smoothing)
    a = np.full((q, q), smoothing)
    for lab in per_seq:
        pi[lab[0]] += 1
        np.add.at(a, (lab[:-1], lab[1:]), 1.0)
    pi /= pi.sum()
    a /= a.sum(axis=1, keepdims=True)
    params = HMMParams(jnp.asarray(pi), jnp.asarray(a), jnp.asarray(centres), jnp.asarray(0.5 * np.log(var)))
    return params, per_seq


MAX_INIT_FRAMES = 5000
"""k-means runs on at most this many frames (a seeded random subset); all frames are then labelled."""


def kmeans_params(seqs: Sequence[np.ndarray], num_states: int, *, seed: int = 0, n_init: int = 10,
                  min_variance: float = 1e-3, max_frames: int = MAX_INIT_FRAMES):
    """Initial HMM parameters from k-means (method.md §2.5), as float64 NumPy arrays.

    k-means (``n_init`` restarts) on all frames, or on a seeded random subset of ``max_frames``
    frames for large data; every frame then gets its nearest centre. Per cluster: mean and
    diagonal variance plus ``min_variance`` (the global variance for clusters of < 2 frames);
    :math:`\\pi` from first-frame labels and :math:`A` from label transitions, each with one
    pseudo-count per entry.

    Returns:
        ``(initial_probs (Q,), transition_matrix (Q, Q), means (Q, D), variances (Q, D))``.

    Raises:
        InvalidValueError: ``num_states`` larger than the number of frames.
    """
    q = int(num_states)
    frames = np.concatenate([np.asarray(s, np.float64) for s in seqs], axis=0)
    total = frames.shape[0]
    if q > total:
        raise InvalidValueError(f"num_states={q} exceeds the number of training frames ({total}); "
                                "use fewer states or more data")
    rng = np.random.default_rng(seed)
    sub = frames if total <= max_frames else frames[np.sort(rng.choice(total, max_frames, replace=False))]
    centres, _ = kmeans(sub, q, seed=seed, n_init=n_init)
    cc = np.einsum("kd,kd->k", centres, centres)
    labels = np.argmin(cc[None, :] - 2.0 * frames @ centres.T, axis=1)
    glob = frames.var(axis=0)
    means = centres.copy()
    var = np.empty_like(centres)
    for j in range(q):
        members = frames[labels == j]
        if members.shape[0] > 0:
            means[j] = members.mean(axis=0)
        var[j] = members.var(axis=0) if members.shape[0] > 1 else glob
    var = np.maximum(var, 0.0) + min_variance
    pi = np.ones(q)
    a = np.ones((q, q))
    offset = 0
    for s in seqs:
        lab = labels[offset: offset + s.shape[0]]
        offset += s.shape[0]
        pi[lab[0]] += 1
        np.add.at(a, (lab[:-1], lab[1:]), 1.0)
    return pi / pi.sum(), a / a.sum(axis=1, keepdims=True), means, var
