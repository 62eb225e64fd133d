"""Scaled forward filter, backward pass and smoother for one sequence (vmap for batches).

Notation follows the supplement (eqs. 3-10): :math:`\\phi_t(i) = P(z_t=i \\mid x_{1:t-1})`
is the predicted distribution, :math:`c_t = P(x_t \\mid x_{1:t-1})` the normaliser, so that
:math:`\\log P(X) = \\sum_t \\log c_t`. Emission likelihoods are shifted by their per-frame
maximum before exponentiation (and their ratios floored near the smallest normal number), so
nothing underflows however long the sequence or however improbable a frame.

Padding: ``mask`` (T,) marks valid frames; it must be right-padded. A padded frame leaves the
filter carry unchanged, contributes ``log c_t = 0``, zero smoothed probability and no transitions.

The checked entry points :func:`forward_filter`, :func:`log_likelihood` and :func:`posteriors` validate
concrete input (readable errors) and run a program jitted once per shape; on traced values (inside a
caller's ``jit``, ``vmap`` or ``grad``) the checks are skipped, so compiled code calls them directly.
The recursions themselves are the array kernels of :mod:`posehmm.hmm.kernels`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .emissions import emission_log_likelihoods
from .kernels import as_mask, forward_kernel, smoother_kernel
from ..params import HMMParams
from .._jit import jit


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


def _forward_filter(params: HMMParams, x, mask, observed, initial_predicted) -> Filtered:
    ll = emission_log_likelihoods(params, x, observed)
    m = as_mask(mask, ll.shape[0])
    phi0 = params.initial_probs if initial_predicted is None else initial_predicted
    phis, alphas, log_c, phi_last = forward_kernel(jnp.asarray(params.transition_matrix, ll.dtype),
                                                   jnp.asarray(phi0, ll.dtype), ll, m)
    return Filtered(jnp.sum(log_c), phis, alphas, log_c, phi_last)


def _log_likelihood(params: HMMParams, x, mask, observed) -> jax.Array:
    return _forward_filter(params, x, mask, observed, None).log_likelihood


def _posteriors(params: HMMParams, x, mask, observed) -> Posterior:
    ll = emission_log_likelihoods(params, x, observed)
    m = as_mask(mask, ll.shape[0])
    a = jnp.asarray(params.transition_matrix, ll.dtype)
    alphas, log_c, gamma, _, counts = smoother_kernel(a, jnp.asarray(params.initial_probs, ll.dtype), ll, m)
    return Posterior(jnp.sum(log_c), gamma, a * counts, alphas, log_c)


# Module-level jits: repeated calls with the same shapes compile nothing new. Under a caller's own
# jit, vmap or grad the checks below are skipped and these are traced into the caller's program.
_forward_filter_jit = jit(_forward_filter)
_log_likelihood_jit = jit(_log_likelihood)
_posteriors_jit = jit(_posteriors)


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
