"""Layering, checked on the source. The library never imports the command line: no module under torch_ising/ other than
torch_ising/commands/, torch_ising/cli.py and torch_ising/__main__.py imports
``torch_ising.commands`` or ``torch_ising.cli`` (absolute, relative or by ``import_module``);
and only the backends use their private names."""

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
    ("import torch_ising.commands.reproduce", "torch_ising.lattice.reference"),
    ("from torch_ising.commands import lattice_correlations", "torch_ising.lattice.reference"),
    ("from torch_ising import commands", "torch_ising.lattice.reference"),
    ("from torch_ising.cli import main", "torch_ising.reproduction.pipeline"),
    ("from .commands.train import run", "torch_ising.lattice.reference"),
    ("from . import commands", "torch_ising.lattice.reference"),
    ("from ..commands import train", "torch_ising.analysis.report"),
    ("from .. import cli", "torch_ising.reproduction.pipeline"),
    ("def f():\n    from torch_ising.commands.heat_capacity import run", "torch_ising.x"),
    ("import importlib\nimportlib.import_module('torch_ising.commands.train')", "torch_ising.x"),
])
def test_the_check_sees_every_spelling(source, module):
    assert forbidden_imports(source, module), source


@pytest.mark.parametrize("source, module", [
    ("from torch_ising.experiments.lattice_correlations import simulate", "torch_ising.lattice.reference"),
    ("from . import commands_of_mine", "torch_ising.lattice.reference"),
    ("from .commands import x", "torch_ising.analysis.report"),   # torch_ising.analysis.commands
    ("import torch_ising.client", "torch_ising.x"),
])
def test_the_check_passes_other_imports(source, module):
    assert not forbidden_imports(source, module), source


# ----- the backends' private names stay inside torch_ising/backends ---------------------------
# Nothing outside it uses a private name of the backends (its ``_``-modules, or ``_``-names of
# its modules): the kernels are reached through ``run_sweeps``, ``run_embodied_sweeps`` and
# ``torch_ising.sampler.backends.sessions``.
REPO = ROOT.parent
PACKAGE = ROOT


def _modules(folder: Path, skip: tuple[str, ...] = ()) -> list[Path]:
    return sorted(p for p in folder.rglob("*.py")
                  if not any(p.is_relative_to(folder / s) for s in skip))


def _absolute(module: str | None, level: int, package: list[str]) -> str:
    """The absolute dotted name an ``import``/``from`` in ``package`` refers to."""
    if level == 0:
        return module or ""
    base = package[:len(package) - level + 1]
    return ".".join(base + ([module] if module else []))


def _private_backend_uses(path: Path, package: list[str] | None = None) -> list[str]:
    """``package``: the dotted package the file is in (default: from its place in ROOT)."""
    if package is None:
        parts = list(path.relative_to(REPO).with_suffix("").parts)
        package = parts if path.name == "__init__.py" else parts[:-1]
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = _absolute(node.module, node.level, package)
            names = [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            target, names = "", [a.name for a in node.names]
        else:
            continue
        for full in ([target] if target else []) + [n for n in names if "." in n]:
            if full.startswith("torch_ising.sampler.backends") and any(
                    part.startswith("_") for part in full.split(".")[2:]):
                found.append(f"{path.name}:{node.lineno} imports {full}")
        if target.startswith("torch_ising.sampler.backends"):
            found += [f"{path.name}:{node.lineno} imports {target}.{n}"
                      for n in names if n.startswith("_")]
    return found


def test_only_the_backends_use_their_private_names():
    files = _modules(PACKAGE, skip=("backends",)) + _modules(REPO / "scripts")
    found = [use for f in files for use in _private_backend_uses(f)]
    assert not found, "\n".join(found)


def test_the_check_sees_each_kind_of_private_use(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from torch_ising.sampler.backends._sweep_kernels import run_kernel\n"
                     "from ..backends import _rng\n"
                     "from torch_ising.sampler.backends.numba_cuda import _Launch\n"
                     "import torch_ising.sampler.backends._fastmath\n"
                     "from torch_ising.sampler.backends.sessions import open_session\n")
    uses = _private_backend_uses(probe, ["torch_ising", "analysis"])
    assert [u.split(":")[1].split()[0] for u in uses] == ["1", "2", "3", "4"], uses
