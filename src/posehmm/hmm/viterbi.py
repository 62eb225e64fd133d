"""Most probable state path (max-product in log space) for one sequence: the checked :func:`viterbi`
(checks skipped on traced values) over :func:`posehmm.hmm.kernels.viterbi_kernel`."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .emissions import emission_log_likelihoods
from .kernels import as_mask, viterbi_kernel
from ..params import HMMParams
from .._jit import jit


def _viterbi(params: HMMParams, x, mask):
    ll = emission_log_likelihoods(params, x)
    m = as_mask(mask, ll.shape[0])
    with jax.numpy_dtype_promotion("standard"):
        log_a = jnp.log(params.transition_matrix)
        log_pi = jnp.log(params.initial_probs)
    path, log_prob = viterbi_kernel(log_a.astype(ll.dtype), log_pi.astype(ll.dtype), ll, m)
    return jnp.where(m, path, -1).astype(jnp.int32), log_prob


_viterbi_jit = jit(_viterbi)


def viterbi(params: HMMParams, x, mask=None) -> tuple[jax.Array, jax.Array]:
    """Viterbi decoding.

    Args:
        params: the HMM.
        x: ``(T, D)`` observations.
        mask: optional ``(T,)`` right-padded bool.

    Returns:
        ``(states, log_prob)``: ``(T,)`` int32 most probable path (``-1`` at padded frames) and
        :math:`\\max_z \\log P(x, z)`.
    """
    from .._validate import check_inputs

    check_inputs(params, x, mask, None)
    return _viterbi_jit(params, x, mask)
