"""Conjugate priors of the hierarchical HMM: Dirichlet rows of ``A`` and Gaussian state means, and
:func:`log_prior`, the one :math:`\\log P(\\theta \\mid \\hat\\alpha)`: MAP-EM sums its terms
(:func:`log_prior_terms`) over a batch, the HHMM-A generator differentiates it."""

from . import dirichlet as dirichlet
from . import gaussian as gaussian

__all__ = ["dirichlet", "gaussian", "log_prior", "log_prior_terms"]


def log_prior_terms(concentration, prior_means, prior_log_scale, log_transition, means):
    """The two parts of :func:`log_prior`: ``(dirichlet (..., Q), gaussian (...))``, the
    log-density of every row of :math:`A` and of all the means of each :math:`\\theta` (MAP-EM sums
    them over a batch, counting a tied mean prior once)."""
    return (dirichlet.log_density_of_logs(log_transition, concentration),
            gaussian.log_density(means, prior_means, prior_log_scale))


def log_prior(concentration, prior_means, prior_log_scale, log_transition, means):
    """:math:`\\log P(\\theta \\mid \\hat\\alpha)` of :math:`\\theta = (A, \\mu)`: Dirichlet rows
    :math:`A_{q\\cdot} \\sim \\mathrm{Dir}(\\eta_{q\\cdot})` plus diagonal Gaussian means
    :math:`\\mu_{qd} \\sim \\mathcal N(\\mu_{0,qd}, s_{0,qd}^2)`.

    Args:
        concentration: ``(Q, Q)`` :math:`\\eta`; prior_means, prior_log_scale: ``(Q, D)``.
        log_transition: ``(..., Q, Q)`` :math:`\\log A` (``-inf`` where :math:`A = 0`).
        means: ``(..., Q, D)``.

    Returns:
        ``(...)``: one log-density per :math:`\\theta`.
    """
    import jax.numpy as jnp

    rows, gauss = log_prior_terms(concentration, prior_means, prior_log_scale, log_transition, means)
    return jnp.sum(rows, axis=-1) + gauss
