"""Process settings: :func:`tune_malloc` (fast repeated engine calls) and :func:`enable_x64` (float64)."""

from __future__ import annotations

import os
import sys

# glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

TRIM_THRESHOLD = 1 << 30
MMAP_THRESHOLD = 32 << 20


def tune_malloc(trim_threshold: int = TRIM_THRESHOLD, mmap_threshold: int = MMAP_THRESHOLD) -> bool:
    """Keep freed memory in glibc's heap instead of returning it to the OS after every call.

    Each compiled XLA program allocates its temporaries as one block per call and frees it on
    return. With glibc's defaults the freed top of the heap is trimmed (given back) as soon as it
    exceeds twice the last large block, so the next call maps it again and takes a page fault for
    every 4 KiB of it: measured, a Viterbi pass over a (64, 256, 62) float32 batch (9 MiB of
    temporaries) took 2324 faults and 4.8 ms per call, and 0 faults and 2.4 ms after this call.
    It sets a fixed mmap threshold (``mmap_threshold``; glibc's maximum is 32 MiB, so blocks
    above it are still fresh mappings) and trims the heap only above ``trim_threshold`` bytes of
    free top, so a process may keep up to that much freed memory resident.

    Affects the whole process (every library in it). The ``posehmm`` command calls it at start;
    set ``POSEHMM_DEFAULT_MALLOC=1`` to leave glibc's defaults. The same settings, for a process
    started from outside: ``GLIBC_TUNABLES=glibc.malloc.trim_threshold=1073741824:glibc.malloc.mmap_threshold=33554432``.

    Returns:
        True if both settings were applied (Linux with glibc), False otherwise (a no-op elsewhere;
        values above 2**31 - 1 are clamped to it).
    """
    if not sys.platform.startswith("linux") or os.environ.get("POSEHMM_DEFAULT_MALLOC") == "1":
        return False
    import ctypes                            # here, so `import posehmm` stays free of it

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):       # not glibc (musl, ...)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    c_int_max = 2**31 - 1                    # mallopt takes an int
    trim_ok = mallopt(_M_TRIM_THRESHOLD, min(int(trim_threshold), c_int_max))
    mmap_ok = mallopt(_M_MMAP_THRESHOLD, min(int(mmap_threshold), c_int_max))
    return bool(trim_ok) and bool(mmap_ok)


def enable_x64() -> None:
    """Compute in float64 (JAX's ``jax_enable_x64``): the one place posehmm switches it on.

    The ``posehmm`` command calls it before every command that computes, so its numbers are
    float64 (the paper's protocol and the tests' oracles). Library functions never flip it; a
    Python user decides, as with any JAX program. Before JAX is imported it only sets
    ``JAX_ENABLE_X64``, which JAX reads when it is imported, so a command that refuses its flags
    never pays for importing JAX.
    """
    if "jax" not in sys.modules:
        os.environ["JAX_ENABLE_X64"] = "1"
        return
    import jax

    jax.config.update("jax_enable_x64", True)


def require_x64(what: str) -> None:
    """Raise :class:`~posehmm.errors.InvalidValueError` unless float64 is on (for float64-only protocols)."""
    import jax

    from .errors import InvalidValueError

    if not jax.config.read("jax_enable_x64"):
        raise InvalidValueError(f"{what} computes in float64; call posehmm.runtime.enable_x64() first "
                                "(the posehmm command does)")
