"""Gradient of the HMM log-likelihood :math:`\\nabla \\log P(X \\mid \\omega)` (method.md §4).

Three interchangeable methods, all returning an :class:`~posehmm.hmm.HMMParams`-shaped pytree of
the *unconstrained* partial derivatives: ``initial_probs`` and ``transition_matrix`` entries are
treated as free variables (use :func:`softmax_logit_grad` / :func:`logit_grads` to map them to
softmax logits), ``log_sigma`` is :math:`\\kappa = \\log\\sigma`.

* ``"fisher"`` (default): the Fisher identity
  :math:`\\nabla \\log P(X) = \\mathbb E_{p(Z \\mid X)}[\\nabla \\log P(X, Z)]` from one scaled
  forward-backward pass, :math:`O(TQ^2 + TQD)`.
* ``"forward"``: the supplement's forward-mode recursion, eqs. (7)-(16), with the corrections of
  method.md §4.3 (:math:`1/c_t` inside the sum over :math:`t`; the exact :math:`\\pi` gradient
  propagated through every step instead of the truncated eq. 7; eq. 16 read per dimension).
  It carries :math:`\\nabla\\phi_t` in :math:`O(Q \\cdot P)` memory, so it streams sequences of any
  length, but costs :math:`O(TQ^2P)` time. Kept as an independent oracle.
* ``"autodiff"``: ``jax.grad`` of :func:`posehmm.hmm.log_likelihood`.

Every method works on one sequence and ``jax.vmap``\\ s over a padded batch (``mask``). The checked
entry points are :func:`loglik_grad` and :func:`batch_loglik_grad` (this module is their one public
path); they are built on the entry points of :mod:`posehmm.hmm.emissions` and
:mod:`posehmm.hmm.inference` and the array kernels of :mod:`posehmm.hmm.kernels`.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ..errors import InvalidValueError
from .emissions import batch_moments, centre_point, emission_log_likelihoods, sequence_moments
from .inference import log_likelihood
from .kernels import as_mask, batch_smoother_summed, lik_ratios, smoother_kernel
from ..params import HMMParams
from .._jit import jit

__all__ = ["METHODS", "loglik_grad", "batch_loglik_grad", "softmax_logit_grad", "logit_grads"]

METHODS = ("fisher", "forward", "autodiff")


def _emission_grad_terms(params: HMMParams, x_t, o_t):
    """One frame's :math:`\\partial \\log f_q(x_t) / \\partial \\mu_{qd}` and ``/ \\partial \\kappa_{qd}``,
    both ``(Q, D)``, zero on unobserved channels (``o_t (D,)`` 0/1)."""
    prec = jnp.exp(-2.0 * params.log_sigma)                       # (Q, D)
    diff = x_t[None, :] - params.means                             # (Q, D)
    e_mu = diff * prec
    e_kappa = diff * e_mu - 1.0
    return e_mu * o_t, e_kappa * o_t


def _grad_fisher(params: HMMParams, x, mask, observed):
    """Fisher identity from one forward-backward pass; no division by ``pi`` or ``A``.

    With :math:`r_t(j) = f_j(x_t)\\hat\\beta_t(j)/c_t` (scale-free: computed from the max-shifted
    likelihoods and normalisers), :math:`\\gamma_1(i)/\\pi_i = r_1(i)` and
    :math:`\\sum_t \\xi_t(i,j)/A_{ij} = \\sum_{t<T} \\hat\\alpha_t(i) r_{t+1}(j)`, both finite when
    :math:`\\pi_i` or :math:`A_{ij}` is zero.
    """
    dtype = jnp.result_type(params.means)
    ll = emission_log_likelihoods(params, x, observed)
    m = as_mask(mask, ll.shape[0])
    _, _, gamma, g_pi, g_a = smoother_kernel(jnp.asarray(params.transition_matrix, dtype),
                                             jnp.asarray(params.initial_probs, dtype), ll, m)   # gamma 0 on padding
    if observed is None:
        occ = jnp.sum(gamma, axis=0)[:, None]                      # (Q, 1)
    else:
        occ = gamma.T @ jnp.asarray(observed, dtype)               # (Q, D)
    s1, s2 = sequence_moments(params.means, jnp.asarray(x, dtype), gamma, observed)  # about the centre
    return HMMParams(g_pi, g_a, *_emission_partials(params, occ, s1, s2))


def _emission_partials(params: HMMParams, occ, s1, s2):
    """``(g_mu, g_kappa)`` from the occupancy and the posterior moments about ``centre_point(means)``."""
    centre = centre_point(params.means)
    mc = params.means if centre is None else params.means - centre
    prec = jnp.exp(-2.0 * params.log_sigma)
    # sum_t gamma (x - mu) and sum_t gamma (x - mu)^2 from the centred moments.
    d1 = s1 - occ * mc
    d2 = s2 - 2.0 * mc * s1 + occ * mc * mc
    return d1 * prec, d2 * prec - occ


def _batch_grad_fisher(params: HMMParams, x, mask):
    """Summed Fisher gradient of a batch (see :func:`batch_loglik_grad`)."""
    dtype = jnp.result_type(params.means)
    x = jnp.asarray(x, dtype)
    ll = jax.vmap(emission_log_likelihoods, in_axes=(None, 0))(params, x)
    _, gamma, r1, counts = batch_smoother_summed(params.transition_matrix, params.initial_probs, ll,
                                                 jnp.asarray(mask, bool))
    occ = jnp.sum(gamma, axis=(0, 1))[:, None]
    s1, s2 = batch_moments(params.means, x, gamma)
    g_mu, g_kappa = _emission_partials(params, occ, s1, s2)
    return HMMParams(jnp.sum(r1, axis=0), counts, g_mu, g_kappa)


def _grad_forward(params: HMMParams, x, mask, observed):
    """Forward-mode recursion (method.md §4.2) on max-shifted likelihoods.

    Carry: :math:`\\phi_t` ``(Q,)`` and :math:`\\nabla\\phi_t` for every parameter block,
    ``(Q_state, *param_shape)``. With :math:`r = \\tilde f/\\tilde c` (invariant to the shift),
    :math:`\\hat\\alpha = \\phi r` and
    :math:`v_i = \\hat\\alpha_i \\nabla\\log f_i + r_i \\nabla\\phi_t(i)`, each valid step adds
    :math:`\\sum_i v_i` to the gradient and sets
    :math:`\\nabla\\phi_{t+1}(j) = \\sum_i A_{ij} v_i - \\phi_{t+1}(j)\\sum_i v_i + \\hat\\alpha\\,\\partial A_{\\cdot j}`.
    """
    dtype = jnp.result_type(params.means)
    ll = emission_log_likelihoods(params, x, observed)
    m = as_mask(mask, ll.shape[0])
    lik, _ = lik_ratios(ll)
    x = jnp.asarray(x, dtype)
    obs = jnp.ones_like(x) if observed is None else jnp.asarray(observed, dtype)
    a = jnp.asarray(params.transition_matrix, dtype)
    q, d = params.means.shape
    eye = jnp.eye(q, dtype=dtype)

    def propagate(v, s, phi_next):
        # sum_i A_ij v_i - phi_{t+1}(j) sum_i v_i, for v of shape (Q_state, ...).
        av = jnp.tensordot(a, v, axes=((0,), (0,)))
        return av - phi_next.reshape((q,) + (1,) * s.ndim) * s[None]

    def step(carry, inp):
        phi, g_pi, g_a, g_mu, g_kappa, acc = carry
        f, x_t, o_t, valid = inp
        em, ek = _emission_grad_terms(params, x_t, o_t)
        c = jnp.sum(phi * f)
        r = jnp.where(c > 0, f / jnp.where(c > 0, c, 1.0), 0.0)   # f_i / c_t
        alpha = phi * r
        phi_next = alpha @ a
        # pi block: no emission or A term.
        v_pi = r[:, None] * g_pi
        s_pi = jnp.sum(v_pi, axis=0)
        n_pi = propagate(v_pi, s_pi, phi_next)
        # A block: the d A_ij / d A_kl term adds alpha_k delta_jl.
        v_a = r[:, None, None] * g_a
        s_a = jnp.sum(v_a, axis=0)
        n_a = propagate(v_a, s_a, phi_next) + alpha[None, :, None] * eye[:, None, :]
        # Emission blocks: d log f_i / d theta_q is nonzero only for q = i (eq. 16 per dimension).
        v_mu = r[:, None, None] * g_mu + eye[:, :, None] * (alpha[:, None] * em)[None]
        s_mu = jnp.sum(v_mu, axis=0)
        n_mu = propagate(v_mu, s_mu, phi_next)
        v_k = r[:, None, None] * g_kappa + eye[:, :, None] * (alpha[:, None] * ek)[None]
        s_k = jnp.sum(v_k, axis=0)
        n_k = propagate(v_k, s_k, phi_next)
        new = (phi_next, n_pi, n_a, n_mu, n_k,
               HMMParams(acc[0] + s_pi, acc[1] + s_a, acc[2] + s_mu, acc[3] + s_k))
        out = jax.tree_util.tree_map(lambda n, o: jnp.where(valid, n, o), new, carry)
        return out, None

    zeros = HMMParams(jnp.zeros((q,), dtype), jnp.zeros((q, q), dtype),
                      jnp.zeros((q, d), dtype), jnp.zeros((q, d), dtype))
    phi0 = jnp.asarray(params.initial_probs, dtype)
    init = (phi0, eye, jnp.zeros((q, q, q), dtype), jnp.zeros((q, q, d), dtype),
            jnp.zeros((q, q, d), dtype), zeros)
    final, _ = lax.scan(step, init, (lik, x, obs, m))
    return final[-1]


def _grad_autodiff(params: HMMParams, x, mask, observed):
    return jax.grad(log_likelihood)(params, x, mask, observed)        # checks skipped: traced values


_KERNELS = {
    "fisher": jit(_grad_fisher),
    "forward": jit(_grad_forward),
    "autodiff": jit(_grad_autodiff),
}


def loglik_grad(params: HMMParams, x, mask=None, method: str = "fisher", *, observed=None) -> HMMParams:
    """Unconstrained gradient :math:`\\partial \\log P(X) / \\partial \\{\\pi, A, \\mu, \\kappa\\}` of one sequence.

    Args:
        params: the HMM (``Q`` states, ``D`` channels).
        x: ``(T, D)`` observations.
        mask: optional ``(T,)`` right-padded bool; False marks padding (no contribution).
        method: ``"fisher"`` (default, :math:`O(TQ^2+TQD)`), ``"forward"`` (the corrected supplement
            recursion, :math:`O(TQ^2P)` time, :math:`O(QP)` memory) or ``"autodiff"``.
        observed: optional ``(T, D)`` bool; unobserved channels are marginalised out.

    Returns:
        :class:`~posehmm.hmm.HMMParams` of partials with the shapes of ``params``.
        ``jax.vmap`` over ``x`` and ``mask`` for a padded batch.
    """
    from .._validate import check_inputs

    if not isinstance(method, str) or method not in _KERNELS:
        raise InvalidValueError(f"loglik_grad: method must be one of {', '.join(map(repr, METHODS))}, "
                                f"got {method!r}")
    check_inputs(params, x, mask, observed)
    return _KERNELS[method](params, x, mask, observed)


def batch_loglik_grad(params: HMMParams, x, mask=None, method: str = "fisher") -> HMMParams:
    """Gradient of a padded batch's total log-likelihood, for one model shared by all sequences.

    Args:
        params: the HMM.
        x: ``(N, T, D)`` padded observations.
        mask: optional ``(N, T)`` right-padded bool.
        method: as in :func:`loglik_grad`. ``"fisher"`` runs one batched forward-backward and, for a
            large batch, sums the emission moments as flat ``(Q, N*T) @ (N*T, D)`` products a block
            of sequences at a time; the others sum the per-sequence gradients.

    Returns:
        :class:`~posehmm.hmm.HMMParams` of :math:`\\sum_n \\partial \\log P(X_n) / \\partial \\theta`
        (the sum of ``jax.vmap(loglik_grad)`` over the batch).

    The checks of ``params``, ``x`` and ``mask`` (finite frames, right-padded masks) run on concrete
    values; under ``jit`` or ``vmap`` only the shapes are checked.
    """
    from .._validate import check_params, is_concrete
    from ..errors import ShapeError

    if not isinstance(method, str) or method not in _KERNELS:
        raise InvalidValueError(f"batch_loglik_grad: method must be one of {', '.join(map(repr, METHODS))}, "
                                f"got {method!r}")
    shape = jnp.shape(x)
    if len(shape) != 3 or shape[0] < 1 or shape[1] < 1:
        raise ShapeError(f"batch_loglik_grad: x must be a non-empty padded batch (N, T, D), got shape {shape}")
    if mask is None:
        mask = jnp.ones(shape[:2], bool)
    if jnp.shape(mask) != shape[:2]:
        raise ShapeError(f"batch_loglik_grad: mask must have shape {shape[:2]} (N, T), got {jnp.shape(mask)}")
    concrete = is_concrete(params, x, mask)
    if concrete:
        _, d = check_params(params)
        if shape[2] != d:
            raise ShapeError(f"batch_loglik_grad: x has {shape[2]} channels but the model expects emission_dim={d}")
    # The per-sequence checks of x and mask run inside the same compiled program (no extra pass or
    # host transfer of the data); the result is only returned if they pass.
    grads, finite, padded = _batch_grad_checked(params, x, mask, method)
    if concrete:
        finite, padded = np.asarray(finite), np.asarray(padded)
        bad = np.flatnonzero(~padded)
        if bad.size:
            raise InvalidValueError(f"batch_loglik_grad: mask[{bad[0]}] must be right-padded with a valid first "
                                    "frame (valid frames first, then padding)")
        bad = np.flatnonzero(~finite)
        if bad.size:
            raise InvalidValueError(f"batch_loglik_grad: x[{bad[0]}] contains NaN or inf "
                                    f"({bad.size} of {shape[0]} sequences do); expected finite observations")
    return grads


@partial(jit, static_argnames="method")
def _batch_grad_checked(params, x, mask, method):
    mask = jnp.asarray(mask, bool)
    finite = jnp.all(jnp.isfinite(x), axis=(1, 2))
    padded = mask[:, 0] & ~jnp.any(~mask[:, :-1] & mask[:, 1:], axis=1)
    if method == "fisher":
        return _batch_grad_fisher(params, x, mask), finite, padded
    grads = jax.vmap(lambda xx, mm: _KERNELS[method](params, xx, mm, None))(x, mask)
    return jax.tree_util.tree_map(lambda v: jnp.sum(v, axis=0), grads), finite, padded


def softmax_logit_grad(probs, grad, axis: int = -1) -> jax.Array:
    """Chain rule from unconstrained simplex partials to softmax logits (method.md §4.3.5).

    For :math:`p = \\mathrm{softmax}(u)` along ``axis``:
    :math:`\\partial/\\partial u = p \\odot (g - \\langle p, g\\rangle)`.
    """
    probs = jnp.asarray(probs)
    grad = jnp.asarray(grad, probs.dtype)
    return probs * (grad - jnp.sum(probs * grad, axis=axis, keepdims=True))


def logit_grads(params: HMMParams, grads: HMMParams) -> HMMParams:
    """``grads`` with ``initial_probs`` and each row of ``transition_matrix`` mapped to softmax-logit
    gradients; ``means`` and ``log_sigma`` are returned unchanged."""
    return HMMParams(softmax_logit_grad(params.initial_probs, grads.initial_probs),
                     softmax_logit_grad(params.transition_matrix, grads.transition_matrix, axis=-1),
                     grads.means, grads.log_sigma)
