"""Deprecated alias of :mod:`posehmm.hmm.gradients`, the one public path of the gradients (they are
part of the engine). Every name read from here warns :class:`DeprecationWarning`; the alias goes in
the next release."""

from __future__ import annotations

import warnings

__all__: list[str] = []

_NAMES = ("METHODS", "loglik_grad", "batch_loglik_grad", "softmax_logit_grad", "logit_grads")


def __getattr__(name: str):
    if name in _NAMES:
        warnings.warn(f"posehmm.gradients is deprecated; import {name} from posehmm.hmm.gradients",
                      DeprecationWarning, stacklevel=2)
        from .hmm import gradients

        return getattr(gradients, name)
    raise AttributeError(f"module 'posehmm.gradients' has no attribute {name!r}")
