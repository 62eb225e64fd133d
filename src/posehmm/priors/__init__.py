"""Conjugate priors of the hierarchical HMM: Dirichlet rows of ``A`` and Gaussian state means, and
:func:`log_prior`, the one :math:`\\log P(\\theta \\mid \\hat\\alpha)` that MAP-EM and the HHMM-A
generator both use."""

from . import dirichlet as dirichlet
from . import gaussian as gaussian

__all__ = ["dirichlet", "gaussian", "log_prior"]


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

    lp_a = jnp.sum(dirichlet.log_density_of_logs(log_transition, concentration), axis=-1)
    return lp_a + gaussian.log_density(means, prior_means, prior_log_scale)
