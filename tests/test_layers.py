"""The package's layers: imports only go down (model ← io ← sync, animation ← calibrate,
sim ← fusion ← evaluation, sinks ← live, viewer, pipeline ← batch ← commands), so each
stage can be read, tested and reused without the ones above it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

#: Never fuses (not even in a subprocess): runs while the suite compiles the kernels.
USES_KERNELS = False

SRC = Path(__file__).resolve().parents[1] / "src" / "skelfuse"

#: Layer of each sub-package; a module may import its own package and any lower layer.
#: The package root (``errors``, ``__version__``) is below everything.
LAYERS = {
    "": 0,
    "data": 0,
    "model": 1,
    "io": 2,
    "sync": 3,
    "animation": 3,
    "calibrate": 4,
    "sim": 4,
    "fusion": 5,
    "evaluation": 6,
    "sinks": 6,
    "live": 7,
    "viewer": 7,
    "pipeline": 7,
    "batch": 8,
    "commands": 9,
    "__main__": 10,  # python -m skelfuse: runs the command line
}
ROOT_MODULES = {"errors", "__init__"}


def _package(module: str) -> str:
    """``skelfuse.fusion.kernel.ticks`` -> ``fusion``; root modules -> ``""``."""
    parts = module.split(".")[1:]
    if parts and parts[0] == "__main__":
        return "__main__"
    if not parts or parts[0] in ROOT_MODULES:
        return ""
    return parts[0]


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module) of every skelfuse import in ``path``, nested ones included."""
    relative = path.relative_to(SRC.parent).with_suffix("")
    module = ".".join(relative.parts)
    here = module.split(".")
    if path.name != "__init__.py":
        here = here[:-1]
    else:
        module = module.removesuffix(".__init__")
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[: len(here) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("skelfuse"):
                if target == "skelfuse" or _package(target) == "":
                    # "from .. import x" may import a sub-package by name
                    for alias in node.names:
                        name = f"{target}.{alias.name}"
                        found.append((node.lineno, name if _package(name) in LAYERS else target))
                else:
                    found.append((node.lineno, target))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("skelfuse")]
    return found


def _sources():
    return sorted(SRC.rglob("*.py"))


def test_every_package_has_a_layer():
    packages = {p.parent.relative_to(SRC).parts[0] for p in _sources() if p.parent != SRC}
    assert packages <= set(LAYERS), f"give these a layer: {packages - set(LAYERS)}"


@pytest.mark.parametrize("path", _sources(), ids=lambda p: str(p.relative_to(SRC)))
def test_imports_only_go_down(path):
    own = _package("skelfuse." + ".".join(path.relative_to(SRC).with_suffix("").parts))
    wrong = []
    for line, target in _imports(path):
        other = _package(target)
        if other != own and LAYERS[other] >= LAYERS[own]:
            wrong.append(f"line {line}: {own or 'skelfuse'} (layer {LAYERS[own]}) imports "
                         f"{target} (layer {LAYERS[other]})")
    assert not wrong, "\n".join(wrong)


def test_the_check_catches_an_upward_import(tmp_path, monkeypatch):
    """The rule itself can fail: an io module that imports the fusion package is caught."""
    fake = tmp_path / "skelfuse"
    (fake / "io").mkdir(parents=True)
    bad = fake / "io" / "bad.py"
    bad.write_text("from ..fusion.config import FusionConfig\n", encoding="utf-8")
    monkeypatch.setattr(f"{__name__}.SRC", fake)
    with pytest.raises(AssertionError, match="io .layer 2. imports skelfuse.fusion.config"):
        test_imports_only_go_down(bad)
