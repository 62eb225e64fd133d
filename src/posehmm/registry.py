"""Model kinds: one table from a kind's name to its class, shared by the CLI, ``reproduce`` and model files.

A kind is the name a model file stores (``"hhmm-m"``) and the name ``posehmm fit --method`` and
``posehmm reproduce --methods`` take. The table sits at the bottom of the package and imports no
model: built-in kinds are declared here by the dotted path of their class, which is imported on
first use; the class itself registers with :func:`register_kind` when its module is imported, and
a third-party model kind does the same (then imports its module before use).

Examples:
    >>> from posehmm import registry
    >>> registry.canonical("ml")
    'hhmm-m'
    >>> registry.info("hhmm-a").label
    'HHMM-A'
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from .errors import InvalidValueError

__all__ = ["KindInfo", "declare", "register_kind", "canonical", "kinds", "info", "model_class", "create", "spellings"]


@dataclass(frozen=True)
class KindInfo:
    """One model kind.

    Attributes:
        name: the canonical name (stored in model files).
        target: ``"module:Class"`` of the class, imported on first use.
        label: the name tables and plots print (``"HHMM-M"``).
        aliases: other accepted spellings (``"ml"``).
        uses_states: the constructor takes ``num_states`` (the HMM family) or not (the baselines).
        description: one line for ``--help``.
    """

    name: str
    target: str
    label: str
    aliases: tuple[str, ...] = ()
    uses_states: bool = True
    description: str = ""


_KINDS: dict[str, KindInfo] = {}
_ALIASES: dict[str, str] = {}
_CLASSES: dict[str, type] = {}


def declare(name: str, target: str, *, label: str | None = None, aliases=(), uses_states: bool = True,
            description: str = "") -> KindInfo:
    """Add (or replace) a kind in the table; ``target`` is ``"module:Class"``."""
    entry = KindInfo(name, target, label or name, tuple(aliases), bool(uses_states), description)
    _KINDS[name] = entry
    for alias in entry.aliases:
        _ALIASES[alias] = name
    return entry


def register_kind(name: str, **declaration):
    """Class decorator: ``cls.kind = name`` and ``cls`` serves that kind (declared here if new)."""
    def wrap(cls):
        if name not in _KINDS or declaration:
            declare(name, f"{cls.__module__}:{cls.__qualname__}", **declaration)
        cls.kind = name
        _CLASSES[name] = cls
        return cls

    return wrap


def kinds() -> list[str]:
    """Canonical names of every known kind, in declaration order."""
    return list(_KINDS)


def spellings() -> list[str]:
    """Every accepted name: the canonical ones, then the aliases."""
    return list(_KINDS) + list(_ALIASES)


def canonical(name: str) -> str:
    """The canonical kind for ``name`` (a kind or an alias), else :class:`InvalidValueError`."""
    if name in _KINDS:
        return name
    if name in _ALIASES:
        return _ALIASES[name]
    raise InvalidValueError(f"unknown model kind {name!r}; choose one of {', '.join(kinds())} "
                            f"(aliases: {', '.join(f'{a}={k}' for a, k in _ALIASES.items())})")


def info(name: str) -> KindInfo:
    """The :class:`KindInfo` of a kind or alias."""
    return _KINDS[canonical(name)]


def model_class(name: str) -> type:
    """The class serving a kind (or alias), importing its module on first use."""
    kind = canonical(name)
    if kind not in _CLASSES:
        module, _, attr = _KINDS[kind].target.partition(":")
        cls = getattr(importlib.import_module(module), attr)
        _CLASSES.setdefault(kind, cls)
    return _CLASSES[kind]


def create(name: str, *, num_states: int, seed: int, **options):
    """A new, unfitted model of a kind: ``cls(num_states=..., seed=..., **options)`` (no
    ``num_states`` for kinds that do not use it)."""
    entry = info(name)
    cls = model_class(entry.name)
    if entry.uses_states:
        return cls(num_states=int(num_states), seed=int(seed), **options)
    return cls(seed=int(seed), **options)


declare("hmm", "posehmm.models.gaussian_hmm:GaussianHMM", label="HMM",
        description="plain Gaussian HMM by Baum-Welch")
declare("hhmm-m", "posehmm.models.hhmm:HHMM", label="HHMM-M", aliases=("ml",),
        description="hierarchical HMM by maximum likelihood (Algorithm 1: MAP-EM + empirical Bayes)")
declare("hhmm-a", "posehmm.models.hhmm:AdversarialHHMM", label="HHMM-A", aliases=("adversarial",),
        description="hierarchical HMM learned adversarially, started from HHMM-M")
declare("crbm", "posehmm.baselines.crbm:CRBM", label="CRBM", uses_states=False,
        description="conditional RBM (Taylor, Hinton & Roweis 2006)")
declare("erd", "posehmm.baselines.erd:ERD", label="ERD", uses_states=False,
        description="encoder-recurrent-decoder (Fragkiadaki et al. 2015)")
declare("tsbn", "posehmm.baselines.tsbn:TSBN", label="TSBN", uses_states=False,
        description="temporal sigmoid belief network (Gan et al. 2015)")
declare("gpdm", "posehmm.baselines.gpdm:GPDM", label="GPDM", uses_states=False,
        description="Gaussian process dynamical model (Wang, Fleet & Hertzmann 2008)")
