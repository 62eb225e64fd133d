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

from ._batched import backward_kernel, forward_kernel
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


def _backward(params: HMMParams, lik, alphas, m):
    r"""Scaled backward pass that cannot overflow.

    :math:`\hat\beta_t = A (\tilde f_{t+1} \odot \hat\beta_{t+1}) / z_t` with
    :math:`z_t = \hat\alpha_t^\top A (\tilde f_{t+1} \odot \hat\beta_{t+1})` (which equals
    :math:`\tilde c_{t+1}` in exact arithmetic, so :math:`\hat\alpha_t^\top\hat\beta_t = 1`).
    Messages of states the filter gives (numerically) zero probability can still grow without bound
    when a frame is very improbable; they (and ``r``) are clipped at :math:`\sqrt{\text{max float}}`,
    which changes nothing they are multiplied by. Then, with :math:`W_t = \tilde f_{t+1} \odot \hat\beta_{t+1}`:

    * :math:`\gamma_t = \hat\alpha_t \odot \hat\beta_t / (\hat\alpha_t^\top \hat\beta_t)`;
    * :math:`\xi_t(i, j) = \hat\alpha_t(i) A_{ij} r_{t+1}(j)` with :math:`r_{t+1} = W_t / z_t`;
    * :math:`r_1 = \tilde f_1 \odot \hat\beta_1 / \pi^\top(\tilde f_1 \odot \hat\beta_1) = \gamma_1 / \pi`.

    Returns ``(gamma (T, Q), r (T, Q))``, both zero at padded frames.
    """
    dtype = lik.dtype
    big = float(np.sqrt(np.finfo(dtype).max))

    def safe_div(num, den):
        return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0)

    betas, r_next = backward_kernel(params.transition_matrix, lik, alphas, m)
    mf = m.astype(dtype)[:, None]
    gamma = safe_div(alphas * betas, jnp.sum(alphas * betas, axis=-1, keepdims=True)) * mf
    w0 = lik[0] * betas[0]
    r0 = jnp.minimum(safe_div(w0, jnp.dot(jnp.asarray(params.initial_probs, dtype), w0)), big)
    return gamma, jnp.concatenate([r0[None], r_next], axis=0)


def _posteriors(params, x, mask, observed, features=None):
    lik, shift, m = _prepare(params, x, mask, observed, features)
    _, alphas, _, log_c, _ = _forward(params, lik, shift, m, None)
    gamma, r = _backward(params, lik, alphas, m)
    xi_sum = params.transition_matrix * (alphas[:-1].T @ r[1:])
    return Posterior(jnp.sum(log_c), gamma, xi_sum, alphas, log_c)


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
