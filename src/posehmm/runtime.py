"""Process settings: :func:`tune_malloc` (fast repeated engine calls), :func:`enable_x64` (float64) and
:func:`use_compilation_cache` (compiled programs kept across runs)."""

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


def compilation_cache_dir():
    """Where the ``posehmm`` command keeps compiled programs: ``$XDG_CACHE_HOME/posehmm/jax`` (default
    ``~/.cache/posehmm/jax``)."""
    from pathlib import Path

    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "posehmm" / "jax"


def use_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache for this process and the processes it starts, unless
    the user chose one (``JAX_COMPILATION_CACHE_DIR`` set) or opted out (``POSEHMM_NO_COMPILATION_CACHE=1``);
    returns the folder used, or None.

    Compilation is most of a short command's time on CPU (``posehmm fill`` on a 40 s take: 9 s cold,
    3.5 s with the cache warm; an HHMM-A fit 17 s cold, 1.3 s with its programs compiled), so the
    ``posehmm`` command calls this at start: the cache is :func:`compilation_cache_dir`, every program
    is kept (``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS=0`` unless set). Set through the environment
    before JAX is imported, so ``reproduce --jobs`` workers share it. A folder that cannot be created
    leaves the cache off. Library calls never turn it on.
    """
    if os.environ.get("JAX_COMPILATION_CACHE_DIR") or os.environ.get("POSEHMM_NO_COMPILATION_CACHE") == "1":
        return os.environ.get("JAX_COMPILATION_CACHE_DIR") or None
    folder = compilation_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    if not os.access(folder, os.W_OK):
        return None
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(folder)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    if "jax" in sys.modules:
        import jax

        jax.config.update("jax_compilation_cache_dir", str(folder))
        jax.config.update("jax_persistent_cache_min_compile_time_secs",
                          float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
    return str(folder)


def require_x64(what: str) -> None:
    """Raise :class:`~posehmm.errors.InvalidValueError` unless float64 is on (for float64-only protocols)."""
    import jax

    from .errors import InvalidValueError

    if not jax.config.read("jax_enable_x64"):
        raise InvalidValueError(f"{what} computes in float64; call posehmm.runtime.enable_x64() first "
                                "(the posehmm command does)")
