"""Parameter pytrees: the Gaussian HMM, the HHMM's hyperparameters and its per-sequence parameters.

One module for every parameter container, below the engine and the learners (method.md §1.2):

* :class:`HMMParams` — one Gaussian HMM :math:`\\{\\pi, A, \\mu, \\kappa = \\log\\sigma\\}`, what the engine runs on;
* :class:`HHMMHyper` — the HHMM's hyperparameters :math:`\\hat\\alpha` and non-random parameters :math:`\\hat\\theta`;
* :class:`SequenceParams` — one sequence's random :math:`\\theta_n = \\{A_n, \\mu_n\\}`;
* :func:`prior_mean` and :func:`hmm_params` connect them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["HMMParams", "HHMMHyper", "SequenceParams", "prior_mean", "hmm_params"]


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


class HHMMHyper(NamedTuple):
    """Hyperparameters and non-random parameters :math:`\\alpha = \\{\\hat\\alpha, \\hat\\theta\\}` of the HHMM.

    Per sequence, :math:`A_{n,q\\cdot} \\sim \\mathrm{Dir}(\\eta_{q\\cdot})` and
    :math:`\\mu_{n,q} \\sim \\mathcal N(\\mu_{0,q}, \\mathrm{diag}\\, s_{0,q}^2)`; :math:`\\pi` and
    :math:`\\sigma` are shared by all sequences.

    Attributes:
        initial_probs: ``(Q,)`` :math:`\\pi` (non-random).
        log_sigma: ``(Q, D)`` :math:`\\kappa = \\log\\sigma` of the emissions (non-random).
        concentration: ``(Q, Q)`` Dirichlet concentrations :math:`\\eta`, one row per state.
        prior_means: ``(Q, D)`` :math:`\\mu_0`.
        prior_log_scale: ``(Q, D)`` :math:`\\log s_0`.
    """

    initial_probs: jax.Array
    log_sigma: jax.Array
    concentration: jax.Array
    prior_means: jax.Array
    prior_log_scale: jax.Array

    @property
    def num_states(self) -> int:
        return self.prior_means.shape[-2]

    @property
    def emission_dim(self) -> int:
        return self.prior_means.shape[-1]


class SequenceParams(NamedTuple):
    """Per-sequence random parameters :math:`\\theta_n = \\{A_n, \\mu_n\\}` (leading batch axis optional).

    Attributes:
        transition_matrix: ``(..., Q, Q)``.
        means: ``(..., Q, D)``.
    """

    transition_matrix: jax.Array
    means: jax.Array


def prior_mean(hyper: HHMMHyper) -> SequenceParams:
    """:math:`E[\\theta \\mid \\hat\\alpha]`: row-normalised :math:`\\eta` and :math:`\\mu_0`."""
    eta = hyper.concentration
    return SequenceParams(eta / jnp.sum(eta, axis=-1, keepdims=True), hyper.prior_means)


def hmm_params(hyper: HHMMHyper, theta: SequenceParams):
    """The bottom-layer :class:`HMMParams` of one sequence."""
    return HMMParams(hyper.initial_probs, theta.transition_matrix, theta.means, hyper.log_sigma)
