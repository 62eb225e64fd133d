"""posehmm: hierarchical Bayesian and adversarial hidden Markov models of human motion.

Importing :mod:`posehmm` is cheap: the JAX-backed subpackages (``posehmm.hmm``,
``posehmm.models``, ...) load on first attribute access. The layers and what each module owns:
``docs/architecture.md``.
"""

from __future__ import annotations

import importlib

from ._version import __version__ as __version__
from .runtime import tune_malloc as tune_malloc

__all__ = ["__version__", "tune_malloc", "hmm", "errors", "params", "registry", "learn", "models",
           "baselines", "data", "metrics"]

# "gradients" stays importable for one release: the deprecated alias of posehmm.hmm.gradients.

_LAZY = {"hmm", "gradients", "errors", "params", "registry", "learn", "models", "baselines", "data", "metrics",
         "priors", "viz", "datasets", "experiments"}


def __getattr__(name: str):
    if name in _LAZY:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'posehmm' has no attribute {name!r}")
