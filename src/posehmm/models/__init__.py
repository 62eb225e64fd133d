"""Models: every kind implements :class:`~posehmm.models.base.MotionModel` (fit, score, sample,
reconstruct, save/load) and is registered in :mod:`posehmm.registry`.

* :class:`HHMM` (HHMM-M) and :class:`AdversarialHHMM` (HHMM-A) in :mod:`posehmm.models.hhmm`;
* :class:`GaussianHMM` (the plain HMM) in :mod:`posehmm.models.gaussian_hmm`;
* model files (:func:`save`, :func:`load`) in :mod:`posehmm.models.io`.

Names load lazily, so importing the package costs nothing until a model is used.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "HHMM": "hhmm", "AdversarialHHMM": "hhmm",
    "GaussianHMM": "gaussian_hmm",
    "MotionModel": "base", "FitInfo": "base", "Score": "base", "Samples": "base",
    "load": "io", "save": "io",
}
_PARAMS = ("HHMMHyper", "SequenceParams")

__all__ = list(_EXPORTS) + list(_PARAMS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    if name in _PARAMS:
        return getattr(importlib.import_module("posehmm.params"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
