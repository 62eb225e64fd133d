"""The package's layers point one way, and every model kind honours the common protocol.

Layers, bottom to top (docs/architecture.md): foundation -> params -> engine (hmm) -> priors ->
learn -> models -> baselines -> data -> datasets -> metrics -> viz -> experiments -> cli. A module
may import its own layer or any below it, module-level and function-level imports alike.

The one dependency by name is the model registry's table of built-in kinds (``"module:Class"``
strings imported on first use, the plugin mechanism that keeps the registry at the bottom); the
test checks that every such target exists and serves its kind.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

import posehmm
from posehmm import registry

SRC = Path(posehmm.__file__).parent

LAYERS = [
    {"__init__", "_version", "errors", "_validate", "_files", "_progress", "_random", "runtime", "configs",
     "registry"},
    {"params", "transform"},
    {"hmm", "gradients"},
    {"priors"},
    {"learn"},
    {"models"},
    {"baselines"},
    {"data"},
    {"datasets"},
    {"metrics"},
    {"viz"},
    {"experiments"},
    {"cli"},
]
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}


def _unit(module: str) -> str:
    """The layer unit of a dotted ``posehmm.X...`` name: the subpackage or top-level module X."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    return ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)


def _imports(path: Path, module: str | None = None) -> list[tuple[int, str]]:
    """``(line, posehmm.module)`` for every import of the package in ``path``, at any depth."""
    module = module or _module_name(path)
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "posehmm"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.split(".")[0] != "posehmm":
                continue
            if node.module is None or mod == "posehmm":    # from .. import registry / from posehmm import cli
                out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, mod))
    return out


MODULES = sorted(p for p in SRC.rglob("*.py"))


def test_every_unit_has_a_layer():
    units = {_unit(".".join(p.relative_to(SRC.parent).with_suffix("").parts)) for p in MODULES}
    assert units <= set(RANK), f"modules without a layer: {sorted(units - set(RANK))}"


def test_imports_point_down():
    bad = []
    for path in MODULES:
        src = _unit(".".join(path.relative_to(SRC.parent).with_suffix("").parts))
        for line, target in _imports(path):
            dst = _unit(target)
            if RANK[dst] > RANK[src]:
                bad.append(f"{path.relative_to(SRC)}:{line} ({src}, layer {RANK[src]}) imports {target} "
                           f"(layer {RANK[dst]})")
    assert not bad, "imports that point up:\n" + "\n".join(bad)


def test_no_import_cycle_between_units():
    edges: dict[str, set[str]] = {}
    for path in MODULES:
        src = _unit(_module_name(path))
        for _, target in _imports(path):
            if _unit(target) != src:
                edges.setdefault(src, set()).add(_unit(target))

    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for nxt in edges.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    cycles = sorted(u for u in edges if u in reach(u))
    assert not cycles, f"units on an import cycle: {cycles}"


def test_the_layer_check_sees_function_level_and_relative_imports(tmp_path):
    """The checker itself finds relative, nested and package-level imports."""
    f = tmp_path / "fake.py"
    f.write_text("from ..params import HMMParams\n\ndef g():\n    from ..models import hhmm\n    from .. import cli\n"
                 "    from posehmm import viz\n    import posehmm.experiments\n")
    found = sorted(t for _, t in _imports(f, "posehmm.learn.fake"))
    assert found == ["posehmm.cli", "posehmm.experiments", "posehmm.models", "posehmm.params", "posehmm.viz"]
    assert [RANK[_unit(t)] > RANK["learn"] for t in found] == [True, True, True, False, True]


@pytest.mark.parametrize("kind", registry.kinds())
def test_every_kind_implements_the_protocol(kind):
    from posehmm.models.base import MotionModel

    cls = registry.model_class(kind)
    assert issubclass(cls, MotionModel) and cls.kind == kind
    for name in ("fit", "score", "sample", "reconstruct", "save", "load", "to_file", "from_file"):
        assert callable(getattr(cls, name)), name
    for name in ("fit", "sample", "reconstruct", "to_file", "from_file"):
        assert getattr(cls, name) is not getattr(MotionModel, name), f"{kind} does not implement {name}"
    assert "callback" in inspect.signature(cls.fit).parameters and "progress" in inspect.signature(cls.fit).parameters
    if cls.has_likelihood:
        assert cls.score is not MotionModel.score


def test_aliases_resolve_and_unknown_kinds_are_named():
    from posehmm.errors import InvalidValueError

    assert registry.canonical("ml") == "hhmm-m" and registry.canonical("adversarial") == "hhmm-a"
    assert [registry.info(k).label for k in ("hmm", "hhmm-m", "hhmm-a")] == ["HMM", "HHMM-M", "HHMM-A"]
    with pytest.raises(InvalidValueError, match="unknown model kind 'nope'.*hhmm-m"):
        registry.canonical("nope")
