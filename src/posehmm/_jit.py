"""``jit``: ``jax.jit`` (or ``eqx.filter_jit``) with per-program XLA options, probed once.

The HMM family's programs (the engine's entry points, EM, MAP-EM, the generator, the HHMM-A step,
the trajectory solvers) are compiled with :data:`FAST_COMPILE`: most of a fit's cold time on CPU is
XLA compiling them. Without XLA:CPU's MLIR fusion emitters (the older LLVM-IR emitters) they compile
20-30 % faster and run as fast; the results differ from the emitters' only in the last bits of
float64. Measured on 2 cores (benchmarks/bench_compile.py, real walking, 40 x 60 x 48, Q = 10): all the
programs of a fit compile 1.44x faster for the HMM, 1.39x for HHMM-M, 1.25x for HHMM-A (14.0 s ->
11.2 s), with the same run time; the HMM, HHMM-M and HHMM-A part of ``posehmm reproduce`` on walking
took 261 s instead of 311 s, with the same tables.

Set ``POSEHMM_DEFAULT_XLA=1`` to compile them with XLA's defaults instead (benchmarks/bench_compile.py
compares the two). An option this jaxlib does not know is left out (probed by compiling a one-op program, as XLA
refuses an unknown option): the program then compiles with XLA's defaults. A call that is being
staged into another program (under ``jit``, ``scan``, ``make_jaxpr``, or a ``vmap`` or ``grad`` inside
one) uses the plain ``jax.jit`` of the function, which the caller's program inlines (JAX accepts
compiler options on top-level programs only); an eager ``vmap`` keeps the options.
"""

from __future__ import annotations

import functools
import os

import jax

__all__ = ["FAST_COMPILE", "jit", "accepted_options"]

FAST_COMPILE: dict = {"xla_cpu_use_fusion_emitters": False}
"""XLA options of the HMM family's programs (see the module docstring)."""


@functools.cache
def _accepted(items: tuple) -> dict:
    accepted = {}
    for name, value in items:
        try:
            jax.jit(lambda x: x + 1, compiler_options={name: value}).lower(1.0).compile()
        except Exception:  # noqa: BLE001 - an unknown option, or a jax without compiler_options
            continue
        accepted[name] = value
    return accepted


def accepted_options(options: dict) -> dict:
    """The entries of ``options`` that this jaxlib's XLA accepts (probed once per set of options)."""
    return _accepted(tuple(sorted(options.items())))


def _staging_tracer_type():
    try:
        from jax.interpreters.partial_eval import DynamicJaxprTracer
    except ImportError:                  # a jax without it: every tracer takes the plain path
        return jax.core.Tracer
    return DynamicJaxprTracer


_STAGING = _staging_tracer_type()


def _staged(args, kwargs) -> bool:
    """Whether an argument is being staged into another program (``jit``, ``scan``, ``make_jaxpr``).
    Other tracers (an eager ``vmap``, whose batching rule runs the program at top level with its
    options, or an eager ``grad``, which the ``ValueError`` fallback handles) try the top level."""
    return any(isinstance(leaf, _STAGING) for leaf in jax.tree_util.tree_leaves((args, kwargs)))


class Jit:
    """``fun`` compiled with the accepted ``options`` when called at top level (an eager ``vmap``
    included), and as the plain ``jax.jit`` (or ``eqx.filter_jit``) of ``fun`` when staged into another
    program. Both are built at
    the first call (the probe compiles, so not at import); attributes such as ``lower`` and
    ``_cache_size`` are the top-level program's."""

    def __init__(self, fun, options: dict | None, jit_kwargs: dict, filter_jit: bool):
        functools.update_wrapper(self, fun)
        self._fun, self._options, self._kwargs, self._filter = fun, options, jit_kwargs, filter_jit
        self._top = self._nested = None

    def _make(self, options: dict):
        kwargs = {**self._kwargs, **({"compiler_options": options} if options else {})}
        if self._filter:
            import equinox as eqx

            return eqx.filter_jit(self._fun, **kwargs)
        return jax.jit(self._fun, **kwargs)

    def _top_level(self):
        if self._top is None:
            options = self._options
            if options is None:                  # the HMM family's default
                options = {} if os.environ.get("POSEHMM_DEFAULT_XLA") == "1" else FAST_COMPILE
            self._top = self._make(accepted_options(options))
        return self._top

    def _plain(self):
        if self._nested is None:
            self._nested = self._make({})
        return self._nested

    def __call__(self, *args, **kwargs):
        if _staged(args, kwargs):
            return self._plain()(*args, **kwargs)
        try:
            return self._top_level()(*args, **kwargs)
        except ValueError as exc:            # staged after all (a vmap or grad under a jit, a closure)
            if "compiler_options" not in str(exc):
                raise
            return self._plain()(*args, **kwargs)

    def __get__(self, obj, objtype=None):   # a decorated method binds like a function
        return self if obj is None else functools.partial(self, obj)

    def __getattr__(self, name):            # lower, eval_shape, trace, _cache_size, ...
        if name.startswith("__") or name in ("_fun", "_options", "_kwargs", "_filter", "_top", "_nested"):
            raise AttributeError(name)
        return getattr(self._top_level(), name)


def jit(fun=None, *, options: dict | None = None, filter: bool = False, **jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` (``filter=True``: ``eqx.filter_jit``) compiled with ``options``
    (default :data:`FAST_COMPILE`, or XLA's defaults under ``POSEHMM_DEFAULT_XLA=1``) where this
    jaxlib accepts them. Use as ``@jit``, ``@partial(jit, static_argnames=...)`` or ``jit(fun, ...)``."""
    if fun is None:
        return functools.partial(jit, options=options, filter=filter, **jit_kwargs)
    return Jit(fun, options, jit_kwargs, filter)
