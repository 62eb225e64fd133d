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
import numpy as np

from ._batched import forward_kernel, smoother_kernel
from .emissions import _emission_ll
from .params import HMMParams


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


def _prepare(params: HMMParams, x, mask, observed, features=None):
    ll = _emission_ll(params, x, observed, features)             # (T, Q)
    t = ll.shape[0]
    m = jnp.ones((t,), bool) if mask is None else jnp.asarray(mask, bool)
    shift = jnp.max(ll, axis=-1)                                  # (T,)
    # Likelihood ratios to the best state are floored just above the smallest normal number, so
    # c_t = sum_i phi_t(i) f_i never underflows to 0 even when every state the chain can reach has
    # a likelihood e^-700 (float64; e^-79 in float32) times smaller than an unreachable one.
    floor = float(np.log(np.finfo(ll.dtype).tiny)) + 8.0
    lik = jnp.exp(jnp.maximum(ll - shift[:, None], floor))        # (T, Q), max entry 1 per frame
    return lik, shift, m


def _forward(params: HMMParams, lik, shift, m, initial_predicted):
    phi0 = params.initial_probs if initial_predicted is None else initial_predicted
    phis, alphas, cs, phi_last = forward_kernel(params.transition_matrix, jnp.asarray(phi0, lik.dtype), lik, m)
    log_c = jnp.where(m, jnp.log(cs) + shift, 0.0)
    return phis, alphas, cs, log_c, phi_last


def _forward_filter(params, x, mask, observed, initial_predicted):
    lik, shift, m = _prepare(params, x, mask, observed)
    phis, alphas, _, log_c, phi_last = _forward(params, lik, shift, m, initial_predicted)
    return Filtered(jnp.sum(log_c), phis, alphas, log_c, phi_last)


def _log_likelihood(params, x, mask, observed):
    return _forward_filter(params, x, mask, observed, None).log_likelihood


def _smooth(params: HMMParams, lik, shift, m):
    """Forward-backward on max-shifted likelihoods (see :func:`posehmm.hmm._batched._smoother_plain`):
    ``(alphas (T, Q), log_c (T,), gamma (T, Q), r1 (Q,), counts (Q, Q))``."""
    alphas, cs, gamma, r1, counts = smoother_kernel(
        params.transition_matrix, jnp.asarray(params.initial_probs, lik.dtype), lik, m)
    return alphas, jnp.where(m, jnp.log(cs) + shift, 0.0), gamma, r1, counts


def _posteriors(params, x, mask, observed, features=None):
    lik, shift, m = _prepare(params, x, mask, observed, features)
    alphas, log_c, gamma, _, counts = _smooth(params, lik, shift, m)
    return Posterior(jnp.sum(log_c), gamma, params.transition_matrix * counts, alphas, log_c)


_forward_filter_jit = jax.jit(_forward_filter)
_log_likelihood_jit = jax.jit(_log_likelihood)
_posteriors_jit = jax.jit(_posteriors)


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
