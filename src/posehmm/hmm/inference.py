"""Scaled forward filter, backward pass and smoother for one sequence (vmap for batches).

Notation follows the supplement (eqs. 3-10): :math:`\\phi_t(i) = P(z_t=i \\mid x_{1:t-1})`
is the predicted distribution, :math:`c_t = P(x_t \\mid x_{1:t-1})` the normaliser, so that
:math:`\\log P(X) = \\sum_t \\log c_t`. Emission likelihoods are shifted by their per-frame
maximum before exponentiation (and their ratios floored near the smallest normal number), so
nothing underflows however long the sequence or however improbable a frame.

Padding: ``mask`` (T,) marks valid frames; it must be right-padded. A padded frame leaves the
filter carry unchanged, contributes ``log c_t = 0``, zero smoothed probability and no transitions.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .kernels import batch_smoother_summed, forward_kernel, lik_ratios, smoother_kernel
from .emissions import emission_kernel
from ..params import HMMParams


class Filtered(NamedTuple):
    """Result of :func:`forward_filter` for one sequence.

    Attributes:
        log_likelihood: scalar :math:`\\log P(x_{1:T})`.
        predicted_probs: ``(T, Q)`` :math:`\\phi_t`.
        filtered_probs: ``(T, Q)`` :math:`P(z_t \\mid x_{1:t})`.
        log_normalizers: ``(T,)`` :math:`\\log c_t` (0 at padded frames).
        next_predicted: ``(Q,)`` :math:`\\phi_{T+1}`; pass it as ``initial_predicted`` to continue
            filtering the next chunk of the same sequence.
    """

    log_likelihood: jax.Array
    predicted_probs: jax.Array
    filtered_probs: jax.Array
    log_normalizers: jax.Array
    next_predicted: jax.Array


class Posterior(NamedTuple):
    """Result of :func:`posteriors` for one sequence.

    Attributes:
        log_likelihood: scalar :math:`\\log P(x_{1:T})`.
        smoothed_probs: ``(T, Q)`` :math:`\\gamma_t(i) = P(z_t=i \\mid x_{1:T})` (0 at padded frames).
        transition_counts: ``(Q, Q)`` :math:`\\sum_{t<T} \\xi_t(i, j)`, expected transition counts.
        filtered_probs: ``(T, Q)`` :math:`P(z_t \\mid x_{1:t})`.
        log_normalizers: ``(T,)`` :math:`\\log c_t`.
    """

    log_likelihood: jax.Array
    smoothed_probs: jax.Array
    transition_counts: jax.Array
    filtered_probs: jax.Array
    log_normalizers: jax.Array


def _emissions(params: HMMParams, x, mask, observed):
    """``(ll (T, Q), m (T,))``: emission log-likelihoods and the mask (all True if ``None``)."""
    ll = emission_kernel(params, x, observed)
    m = jnp.ones((ll.shape[0],), bool) if mask is None else jnp.asarray(mask, bool)
    return ll, m


def _prepare(params: HMMParams, x, mask, observed):
    """``(lik (T, Q), shift (T,), m (T,))``: likelihoods over their per-frame maximum ``exp(shift)``
    (see :func:`posehmm.hmm.kernels.lik_ratios`)."""
    ll, m = _emissions(params, x, mask, observed)
    lik, shift = lik_ratios(ll)
    return lik, shift, m


def _forward(params: HMMParams, ll, m, initial_predicted):
    """``(phis, alphas, log_c, phi_last)`` of the scaled forward recursion on log-likelihoods ``ll``."""
    phi0 = params.initial_probs if initial_predicted is None else initial_predicted
    return forward_kernel(jnp.asarray(params.transition_matrix, ll.dtype), jnp.asarray(phi0, ll.dtype), ll, m)


def forward_filter_kernel(params, x, mask, observed, initial_predicted):
    """:func:`forward_filter` without checks or jit (``mask``, ``observed``, ``initial_predicted`` may be None)."""
    ll, m = _emissions(params, x, mask, observed)
    phis, alphas, log_c, phi_last = _forward(params, ll, m, initial_predicted)
    return Filtered(jnp.sum(log_c), phis, alphas, log_c, phi_last)


def log_likelihood_kernel(params, x, mask, observed):
    """:func:`log_likelihood` without checks or jit: scalar :math:`\\log P(x_{1:T})`."""
    return forward_filter_kernel(params, x, mask, observed, None).log_likelihood


def _smooth(params: HMMParams, ll, m):
    """Forward-backward on log-likelihoods ``ll`` (see :func:`posehmm.hmm.kernels._smoother_plain`):
    ``(alphas (T, Q), log_c (T,), gamma (T, Q), r1 (Q,), counts (Q, Q))``."""
    return smoother_kernel(jnp.asarray(params.transition_matrix, ll.dtype), jnp.asarray(params.initial_probs, ll.dtype),
                           ll, m)


def batch_smooth_summed_kernel(params: HMMParams, x, mask):
    """Emissions and smoother of a padded batch ``x (N, T, D)``, ``mask (N, T)`` under one model:
    ``(log_c (N, T), gamma (N, T, Q), r1 (N, Q), counts (Q, Q))``, counts summed over the batch
    (see :func:`posehmm.hmm.kernels.batch_smoother_summed`)."""
    ll, m = jax.vmap(_emissions, in_axes=(None, 0, 0, None))(params, x, mask, None)
    return batch_smoother_summed(params.transition_matrix, params.initial_probs, ll, m)


def posteriors_kernel(params, x, mask, observed):
    """:func:`posteriors` without checks or jit: a :class:`Posterior`."""
    ll, m = _emissions(params, x, mask, observed)
    alphas, log_c, gamma, _, counts = _smooth(params, ll, m)
    return Posterior(jnp.sum(log_c), gamma, jnp.asarray(params.transition_matrix, ll.dtype) * counts, alphas, log_c)


_forward_filter_jit = jax.jit(forward_filter_kernel)
_log_likelihood_jit = jax.jit(log_likelihood_kernel)
_posteriors_jit = jax.jit(posteriors_kernel)


def forward_filter(params: HMMParams, x, mask=None, observed=None, initial_predicted=None) -> Filtered:
    """Scaled forward recursion (supplement eq. 10) for one sequence.

    Args:
        params: the HMM.
        x: ``(T, D)`` observations.
        mask: optional ``(T,)`` bool, right-padded; False marks padding.
        observed: optional ``(T, D)`` bool; False channels are marginalised out.
        initial_predicted: optional ``(Q,)`` :math:`\\phi_1` replacing ``params.initial_probs``
            (``Filtered.next_predicted`` of the previous chunk to filter a long sequence in pieces).

    Returns:
        :class:`Filtered`.
    """
    from .._validate import check_inputs, check_probability_vector, is_concrete

    check_inputs(params, x, mask, observed)
    if initial_predicted is not None and is_concrete(initial_predicted):
        check_probability_vector("initial_predicted", initial_predicted)
    return _forward_filter_jit(params, x, mask, observed, initial_predicted)


def log_likelihood(params: HMMParams, x, mask=None, observed=None) -> jax.Array:
    """Marginal log-likelihood :math:`\\log P(x_{1:T} \\mid \\theta)` of one sequence (scalar).

    ``mask`` and ``observed`` are as in :func:`forward_filter`. Differentiable with ``jax.grad``.
    """
    from .._validate import check_inputs

    check_inputs(params, x, mask, observed)
    return _log_likelihood_jit(params, x, mask, observed)


def posteriors(params: HMMParams, x, mask=None, observed=None) -> Posterior:
    """Forward-backward smoother for one sequence: :class:`Posterior` with
    ``smoothed_probs (T, Q)`` and ``transition_counts (Q, Q)``. Cost :math:`O(TQ^2 + TQD)`."""
    from .._validate import check_inputs

    check_inputs(params, x, mask, observed)
    return _posteriors_jit(params, x, mask, observed)
