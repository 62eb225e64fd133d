"""Parameter pytree of a diagonal-Gaussian HMM."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class HMMParams(NamedTuple):
    """Parameters of a Gaussian HMM with diagonal covariances (an immutable pytree).

    Attributes:
        initial_probs: ``(Q,)`` initial state distribution :math:`\\pi`.
        transition_matrix: ``(Q, Q)`` row-stochastic :math:`A_{ij} = P(z_{t+1}=j \\mid z_t=i)`.
        means: ``(Q, D)`` state means :math:`\\mu`.
        log_sigma: ``(Q, D)`` log standard deviations :math:`\\kappa = \\log\\sigma`.

    The engine computes in the dtype of ``means`` (``initial_probs`` and ``transition_matrix`` are
    cast to it), so a model may keep its probabilities in a wider dtype than its emissions.
    """

    initial_probs: jax.Array
    transition_matrix: jax.Array
    means: jax.Array
    log_sigma: jax.Array

    @property
    def num_states(self) -> int:
        return self.means.shape[-2]

    @property
    def emission_dim(self) -> int:
        return self.means.shape[-1]

    @property
    def variances(self) -> jax.Array:
        """``(Q, D)`` diagonal variances :math:`\\sigma^2`."""
        return jnp.exp(2.0 * self.log_sigma)

    def astype(self, dtype) -> "HMMParams":
        """All leaves cast to ``dtype``."""
        return HMMParams(*(jnp.asarray(leaf, dtype=dtype) for leaf in self))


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
