"""Every model kind's configuration in one place, with each field's bounds.

One frozen dataclass per kind (or per learning stage), whose fields are the kind's constructor
arguments; :mod:`posehmm.configs.fields` declares the bounds once, and the model classes,
model files, ``reproduce --baseline-option`` and ``posehmm fit``'s flags take them from there.
:mod:`posehmm.registry` names each kind's configs. Plain Python: importing this package loads
neither JAX nor NumPy, so ``posehmm --help`` stays fast and flag values are refused before JAX
loads.
"""

from __future__ import annotations

from .adversarial import AdversarialConfig
from .baselines import CRBMConfig, ERDConfig, GPDMConfig, TSBNConfig
from .fields import Bounds, Flag, check, check_values, option
from .hmm import EBConfig, HMMConfig

__all__ = ["AdversarialConfig", "CRBMConfig", "ERDConfig", "GPDMConfig", "TSBNConfig", "EBConfig", "HMMConfig",
           "Bounds", "Flag", "check", "check_values", "option"]
