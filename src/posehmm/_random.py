"""Seeds and keys: every random step takes an int seed or a JAX PRNG key, and these turn one into the other."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .errors import InvalidValueError

__all__ = ["as_key", "host_rng"]


def as_key(seed_or_key) -> jax.Array:
    """A PRNG key from an ``int`` seed or an existing key (raw ``uint32[2]`` or typed)."""
    if isinstance(seed_or_key, (int, np.integer)) and not isinstance(seed_or_key, bool):
        return jax.random.PRNGKey(int(seed_or_key))
    if hasattr(seed_or_key, "dtype") and jnp.issubdtype(seed_or_key.dtype, jax.dtypes.prng_key):
        return seed_or_key
    try:
        key = jnp.asarray(seed_or_key)
    except TypeError:
        raise InvalidValueError(f"seed must be an int or a JAX PRNG key, got {type(seed_or_key).__name__}") from None
    if key.shape != (2,) or key.dtype != jnp.uint32:
        raise InvalidValueError(f"seed must be an int or a JAX PRNG key, got {type(seed_or_key).__name__} "
                                f"with shape {key.shape} and dtype {key.dtype}")
    return key


def host_rng(seed_or_key) -> np.random.Generator:
    """A NumPy generator for host-side draws, seeded from an ``int`` or the words of a PRNG key."""
    if isinstance(seed_or_key, (int, np.integer)) and not isinstance(seed_or_key, bool):
        return np.random.default_rng(int(seed_or_key))
    key = as_key(seed_or_key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    return np.random.default_rng(np.asarray(key, dtype=np.uint32).ravel().tolist())
