"""Random, well-conditioned HMMs for demos, tests and benchmarks (:class:`~posehmm.params.HMMParams` lives in :mod:`posehmm.params`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..params import HMMParams

__all__ = ["random_params"]


def random_params(key, num_states: int, emission_dim: int, *, dtype=None,
                  spread: float = 3.0, self_transition: float = 0.8) -> HMMParams:
    """A random, well-conditioned HMM (for demos, tests and benchmarks).

    Args:
        key: a JAX PRNG key or an int seed (drawn with NumPy, so no compilation per shape).
        num_states, emission_dim: ``Q`` and ``D``.
        spread: means are drawn from ``N(0, spread^2)``; standard deviations from ``U[0.5, 1.5]``.
        self_transition: weight of the diagonal of the transition matrix.
        dtype: of the leaves; default float64 when ``jax_enable_x64`` is on, else float32.
    """
    import numpy as np

    if dtype is None:
        dtype = jnp.float64 if jax.config.read("jax_enable_x64") else jnp.float32

    if isinstance(key, int):
        seed = key
    else:
        seed = np.asarray(jax.random.key_data(key)).astype(np.uint64).ravel().tolist()
    rng = np.random.default_rng(seed)
    q = num_states
    pi = rng.dirichlet(np.full(q, 5.0))
    a = self_transition * np.eye(q) + (1.0 - self_transition) * rng.dirichlet(np.ones(q), size=q)
    a /= a.sum(axis=1, keepdims=True)
    means = spread * rng.standard_normal((q, emission_dim))
    log_sigma = np.log(rng.uniform(0.5, 1.5, size=(q, emission_dim)))
    return HMMParams(*(jnp.asarray(v, dtype=dtype) for v in (pi, a, means, log_sigma)))
