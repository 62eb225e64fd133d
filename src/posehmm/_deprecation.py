"""Names that moved, kept one release: a module ``__getattr__`` that returns each from its new home
with a :class:`DeprecationWarning` naming it."""

from __future__ import annotations

import importlib
import warnings

__all__ = ["moved"]


def moved(module: str, names: dict):
    """A module-level ``__getattr__`` for ``module`` that serves ``names`` with a
    :class:`DeprecationWarning` and raises :class:`AttributeError` for anything else.

    ``names`` maps an old name to ``"new.module:attr"``, or to ``(what to use instead, factory)``
    for a value that has no single new home (``factory()`` builds it)."""

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        target = names[name]
        if isinstance(target, tuple):
            instead, factory = target
        else:
            path, _, attr = target.partition(":")
            instead = f"{path}.{attr}"

            def factory():
                return getattr(importlib.import_module(path), attr)
        warnings.warn(f"{module}.{name} is deprecated and goes in the next release; use {instead}",
                      DeprecationWarning, stacklevel=2)
        return factory()

    return __getattr__
