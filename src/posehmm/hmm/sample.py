"""Ancestral sampling from a Gaussian HMM."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax

from .params import HMMParams


@partial(jax.jit, static_argnames="num_timesteps")
def _sample(key, params: HMMParams, num_timesteps: int):
    # One uniform draw for the states and one normal draw for the noise: a random-number call inside
    # the scan would compile the generator into the loop body (about 1 s of compile per shape).
    ku, kx = jax.random.split(key)
    dtype = jnp.result_type(params.means)
    u = jax.random.uniform(ku, (num_timesteps,), dtype)
    q = params.means.shape[0]

    def inverse_cdf(probs):
        """``(cdf[:-1], last)``: a draw is ``min(#{k: cdf[k] <= u}, last)``, ``last`` the highest state of
        positive probability (a cumulative sum that rounds below 1 must not reach a zero-probability tail)."""
        last = q - 1 - jnp.argmax(probs[..., ::-1] > 0, axis=-1)
        return jnp.cumsum(probs, axis=-1)[..., :-1], last.astype(jnp.int32)

    cdf_pi, last_pi = inverse_cdf(params.initial_probs)
    cdf_a, last_a = inverse_cdf(params.transition_matrix)
    z0 = jnp.minimum(jnp.sum(cdf_pi <= u[0]).astype(jnp.int32), last_pi)

    def step(z, u_t):
        z_next = jnp.minimum(jnp.sum(cdf_a[z] <= u_t).astype(jnp.int32), last_a[z])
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
    """
    from .._validate import check_params, is_concrete
    from ..errors import InvalidValueError

    num_timesteps = int(num_timesteps)
    if num_timesteps < 1:
        raise InvalidValueError(f"num_timesteps must be >= 1, got {num_timesteps}")
    if is_concrete(params):
        check_params(params)
    return _sample(key, params, num_timesteps)
