"""Visualisation (matplotlib, imported lazily inside the functions).

* :mod:`posehmm.viz.animate`: stick-figure animations (GIF/MP4) and key-frame strips (PNG).
* :mod:`posehmm.viz.reconstruction`: true and imputed traces of a reconstruction (PNG/PDF/SVG).
* :mod:`posehmm.viz.training`: the adversarial learner's training curves (PNG/PDF/SVG).
* :mod:`posehmm.viz.viewer`: the self-contained interactive HTML viewer (``posehmm view``).
"""

from __future__ import annotations

import importlib

__all__ = ["animate", "reconstruction", "training", "viewer"]


def __getattr__(name: str):
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'posehmm.viz' has no attribute {name!r}")
