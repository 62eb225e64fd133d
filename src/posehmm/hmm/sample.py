"""Ancestral sampling from a Gaussian HMM: the checked :func:`sample` (jitted once per shape and length;
the parameter checks are skipped on traced values, so ``jax.vmap`` over keys and parameters calls it
directly), and the inverse-CDF helpers the HHMM-A generator shares."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from ..params import HMMParams
from .._jit import jit


def inverse_cdf_table(probs):
    """``(cdf[..., :-1], total, last)`` of the rows (last axis) of ``probs``, for :func:`inverse_cdf_draw`.
    ``total`` renormalises rows that sum to 1 only within rounding; ``last``, the highest state of
    positive probability, keeps a draw off a zero-probability tail when the cumulative sum rounds
    below the total."""
    cdf = jnp.cumsum(probs, axis=-1)
    last = probs.shape[-1] - 1 - jnp.argmax(probs[..., ::-1] > 0, axis=-1)
    return cdf[..., :-1], cdf[..., -1], last.astype(jnp.int32)


def inverse_cdf_draw(table, u):
    """The state ``k`` with ``cdf[k-1] <= u * total < cdf[k]`` for each row of an
    :func:`inverse_cdf_table`, ``u`` uniform in [0, 1) with the table's leading shape; int32."""
    cdf, total, last = table
    return jnp.minimum(jnp.sum(cdf <= (u * total)[..., None], axis=-1).astype(jnp.int32), last)


@partial(jit, static_argnames="num_timesteps")
def _sample(key, params: HMMParams, num_timesteps: int):
    # States by inverse CDF on one uniform draw made before the scan: a random-number call inside
    # the loop body costs compile time (0.96 -> 0.75 s per shape, measured) and ~3x the run time.
    ku, kx = jax.random.split(key)
    dtype = jnp.result_type(params.means)
    with jax.numpy_dtype_promotion("standard"):     # probabilities in at least float32, whatever the means
        pdt = jnp.promote_types(jnp.result_type(params.initial_probs, params.transition_matrix), jnp.float32)
    u = jax.random.uniform(ku, (num_timesteps,), pdt)
    a_rows = inverse_cdf_table(params.transition_matrix.astype(pdt))
    z0 = inverse_cdf_draw(inverse_cdf_table(params.initial_probs.astype(pdt)), u[0])

    def step(z, u_t):
        z_next = inverse_cdf_draw(tuple(r[z] for r in a_rows), u_t)
        return z_next, z_next

    _, zs = lax.scan(step, z0, u[1:])
    states = jnp.concatenate([z0[None], zs])
    eps = jax.random.normal(kx, (num_timesteps, params.means.shape[-1]), dtype)
    x = params.means[states] + jnp.exp(params.log_sigma[states]) * eps
    return states, x


def sample(key: jax.Array, params: HMMParams, num_timesteps: int) -> tuple[jax.Array, jax.Array]:
    """Draw one sequence.

    Args:
        key: a JAX PRNG key.
        params: the HMM.
        num_timesteps: ``T >= 1``.

    Returns:
        ``(states, x)``: ``(T,)`` int32 states and ``(T, D)`` observations.

    ``num_timesteps`` must be a Python int (static: one compiled program per length).
    """
    from .._validate import check_params, is_concrete
    from ..errors import InvalidValueError

    num_timesteps = int(num_timesteps)
    if num_timesteps < 1:
        raise InvalidValueError(f"num_timesteps must be >= 1, got {num_timesteps}")
    if is_concrete(params):
        check_params(params)
    return _sample(key, params, num_timesteps)
