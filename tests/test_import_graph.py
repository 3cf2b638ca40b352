"""Layering of the package, checked on the source: nothing outside ``torch_ising/backends``
uses a private name of the backends (its ``_``-modules, or ``_``-names of its modules); the
kernels are reached through the backends' public API (``run_sweeps``, ``run_embodied_sweeps``,
``torch_ising.backends.sessions``)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torch_ising"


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
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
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
            if full.startswith("torch_ising.backends") and any(
                    part.startswith("_") for part in full.split(".")[2:]):
                found.append(f"{path.name}:{node.lineno} imports {full}")
        if target.startswith("torch_ising.backends"):
            found += [f"{path.name}:{node.lineno} imports {target}.{n}"
                      for n in names if n.startswith("_")]
    return found


def test_only_the_backends_use_their_private_names():
    files = _modules(PACKAGE, skip=("backends",)) + _modules(ROOT / "scripts")
    found = [use for f in files for use in _private_backend_uses(f)]
    assert not found, "\n".join(found)


def test_the_check_sees_each_kind_of_private_use(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from torch_ising.backends._sweep_kernels import run_kernel\n"
                     "from ..backends import _rng\n"
                     "from torch_ising.backends.numba_cuda import _Launch\n"
                     "import torch_ising.backends._fastmath\n"
                     "from torch_ising.backends.sessions import open_session\n")
    uses = _private_backend_uses(probe, ["torch_ising", "analysis"])
    assert [u.split(":")[1].split()[0] for u in uses] == ["1", "2", "3", "4"], uses
