"""The library never imports the command line: no module under torch_ising/ other than
torch_ising/commands/, torch_ising/cli.py and torch_ising/__main__.py imports
``torch_ising.commands`` or ``torch_ising.cli`` (absolute, relative or by ``import_module``)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "torch_ising"
FORBIDDEN = ("torch_ising.commands", "torch_ising.cli")
# the command line itself, and ``python -m torch_ising`` (which runs it)
EXEMPT = ("commands", "cli.py", "__main__.py")


def _module_name(path: Path) -> str:
    parts = ("torch_ising",) + path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_forbidden(name: str) -> bool:
    return any(name == f or name.startswith(f + ".") for f in FORBIDDEN)


def forbidden_imports(source: str, module: str, is_package: bool = False) -> list[str]:
    """``line: what`` for each import of the command line in ``source``, the text of module
    ``module`` (dotted; ``is_package``: it is a package's ``__init__``)."""
    package = module if is_package else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [target] + [f"{target}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Call):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if called in ("import_module", "__import__") and node.args \
                    and isinstance(node.args[0], ast.Constant) \
                    and isinstance(node.args[0].value, str):
                names = [node.args[0].value]
        bad = sorted({n for n in names if _is_forbidden(n)})
        if bad:
            found.append(f"{node.lineno}: {bad[0]}")
    return found


def _library_modules() -> list[Path]:
    files = sorted(ROOT.rglob("*.py"))
    return [f for f in files if f.relative_to(ROOT).parts[0] not in EXEMPT]


def test_the_library_never_imports_the_command_line():
    modules = _library_modules()
    assert len(modules) > 30 and ROOT / "reference.py" in modules
    bad = {}
    for path in modules:
        hits = forbidden_imports(path.read_text(), _module_name(path),
                                 is_package=path.name == "__init__.py")
        if hits:
            bad[str(path.relative_to(ROOT.parent))] = hits
    assert not bad, f"library modules importing torch_ising.commands / torch_ising.cli: {bad}"


@pytest.mark.parametrize("source, module", [
    ("import torch_ising.commands.reproduce", "torch_ising.reference"),
    ("from torch_ising.commands import lattice_correlations", "torch_ising.reference"),
    ("from torch_ising import commands", "torch_ising.reference"),
    ("from torch_ising.cli import main", "torch_ising.reproduction.pipeline"),
    ("from .commands.train import run", "torch_ising.reference"),
    ("from . import commands", "torch_ising.reference"),
    ("from ..commands import train", "torch_ising.analysis.report"),
    ("from .. import cli", "torch_ising.reproduction.pipeline"),
    ("def f():\n    from torch_ising.commands.heat_capacity import run", "torch_ising.x"),
    ("import importlib\nimportlib.import_module('torch_ising.commands.train')", "torch_ising.x"),
])
def test_the_check_sees_every_spelling(source, module):
    assert forbidden_imports(source, module), source


@pytest.mark.parametrize("source, module", [
    ("from torch_ising.lattice_correlations import simulate", "torch_ising.reference"),
    ("from . import commands_of_mine", "torch_ising.reference"),
    ("from .commands import x", "torch_ising.analysis.report"),   # torch_ising.analysis.commands
    ("import torch_ising.client", "torch_ising.x"),
])
def test_the_check_passes_other_imports(source, module):
    assert not forbidden_imports(source, module), source
