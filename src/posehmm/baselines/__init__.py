"""The paper's comparison baselines (method.md §6): CRBM, ERD, GPDM and TSBN.

All four share the HHMM models' interface, so the experiment harness treats them alike::

    model = CRBM(num_hidden=100, seed=0).fit(sequences)   # list of (T_n, D) z-scored arrays
    filled = model.reconstruct(x, observed)                          # (T, D); observed entries kept
    generated = model.sample(seed, num_sequences, num_timesteps).x   # (N, T, D)
    model.save("crbm.npz"); same = Baseline.load("crbm.npz")

They implement :class:`posehmm.models.base.MotionModel` and are registered kinds of
:mod:`posehmm.registry`. ``sample`` returns generated frames only (the CRBM's and ERD's seed windows, drawn from the
training data under the sample seed, are not included). ``score`` raises for three of them:
none has a likelihood comparable with the HMMs' (the CRBM's partition function is intractable, the
ERD is a deterministic regressor, the GPDM is fitted by MAP over latents). The TSBN's ``score`` is
the importance-weighted lower bound on its log-likelihood (``TSBN.likelihood_is_bound``).

Importing this package imports JAX (and equinox/optax for ERD); keep CLI imports lazy.
"""

from __future__ import annotations

from .._deprecation import moved
from .common import Baseline
from .crbm import CRBM
from .erd import ERD
from .gpdm import GPDM
from .tsbn import TSBN

__all__ = ["CRBM", "ERD", "GPDM", "TSBN", "Baseline", "load"]


def load(path) -> Baseline:
    """Read any baseline model file written by ``save`` (the method is read from the file)."""
    return Baseline.load(path)


def _baseline_classes() -> dict:
    from .. import registry

    return {k: registry.model_class(k) for k in registry.kinds() if not registry.info(k).uses_states}


__getattr__ = moved(__name__, {"METHODS": ("posehmm.registry.model_class(kind)", _baseline_classes),
                               "FitInfo": "posehmm.models.base:FitInfo"})
