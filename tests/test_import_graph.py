"""The package tree is the architecture, checked on the source.

Every import counts (at module level, inside functions, relative, absolute, and
``importlib.import_module("...")`` with a literal name):

- the subpackages form layers and imports only point down (or within a subpackage);
- no import cycle between modules;
- inside functions, only optional dependencies are imported (numba and its CUDA part,
  dask, matplotlib) or modules of the library that need one;
- the library never imports the command line;
- only the backends use their private names.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "torch_ising"
REPO = ROOT.parent

#: bottom to top: a module may import modules of its own subpackage and of those below it
LAYERS = ("_utils", "runs", "model", "sampler", "machines", "envs", "learning", "lattice",
          "authors", "agents", "analysis", "experiments", "reproduction", "commands", "cli",
          "__main__", "__init__")

#: third-party packages that may be imported inside functions: optional at run time, or slow to
#: import for what most runs never use
OPTIONAL = ("numba", "dask", "distributed", "matplotlib", "mpl_toolkits", "numba_cuda")


def module_name(path: Path) -> str:
    parts = ("torch_ising",) + path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def layer(module: str) -> str:
    parts = module.split(".")
    return "__init__" if len(parts) == 1 else parts[1]


def imports(source: str, module: str, is_package: bool = False, *,
            guarded: bool = False) -> list[tuple[int, str, bool]]:
    """(line, imported dotted name, inside a function) for every import in ``source``, the
    text of module ``module`` (dotted; ``is_package``: it is a package's ``__init__``).
    ``guarded``: count imports inside a ``try`` block as made inside a function (an import
    that may fail, as an optional dependency's)."""
    package = module if is_package else module.rpartition(".")[0]
    found: list[tuple[int, str, bool]] = []

    def visit(node: ast.AST, lazy: bool) -> None:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                               ast.Lambda)) \
                or (guarded and isinstance(child, ast.Try))
            names: list[str] = []
            if isinstance(child, ast.Import):
                names = [a.name for a in child.names]
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")
                    base = base[:len(base) - (child.level - 1)] if child.level > 1 else base
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                names = [f"{target}.{a.name}" if f"{target}.{a.name}" in MODULES else target
                         for a in child.names]
            elif isinstance(child, ast.Call):
                func = child.func
                called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
                if called in ("import_module", "__import__") and child.args \
                        and isinstance(child.args[0], ast.Constant) \
                        and isinstance(child.args[0].value, str):
                    names = [child.args[0].value]
            found.extend((child.lineno, n, lazy) for n in dict.fromkeys(names))
            visit(child, inner)

    visit(ast.parse(source), False)
    return found


def _owner(name: str) -> str | None:
    """The library module a dotted name imports (its longest prefix that is one)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def graph() -> dict[str, dict[str, list[tuple[int, bool]]]]:
    """module -> imported library module -> [(line, lazy)]."""
    out: dict[str, dict[str, list[tuple[int, bool]]]] = {}
    for name, path in MODULES.items():
        edges: dict[str, list[tuple[int, bool]]] = {}
        for line, target, lazy in imports(path.read_text(), name, path.name == "__init__.py"):
            owner = _owner(target) if target.startswith("torch_ising") else None
            if owner and owner != name:
                edges.setdefault(owner, []).append((line, lazy))
        out[name] = edges
    return out


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))

    def strong(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in edges:
        if v not in index:
            strong(v)
    return found


def test_the_package_holds_only_subpackages_and_its_entry_points():
    loose = sorted(p.name for p in ROOT.glob("*.py"))
    assert loose == ["__init__.py", "__main__.py", "cli.py"], loose
    folders = sorted(p.name for p in ROOT.iterdir() if p.is_dir() and p.name != "__pycache__"
                     and (p / "__init__.py").exists())
    assert set(folders) <= set(LAYERS), set(folders) - set(LAYERS)


def test_imports_point_down_the_layers():
    rank = {name: i for i, name in enumerate(LAYERS)}
    upward = [f"{m} -> {t} (line {lines[0][0]})"
              for m, targets in graph().items() for t, lines in targets.items()
              if rank[layer(t)] > rank[layer(m)]]
    assert not upward, "imports pointing up the layers:\n" + "\n".join(upward)


def test_there_is_no_import_cycle():
    found = cycles({m: set(t) for m, t in graph().items()})
    assert not found, f"import cycles: {found}"


def test_the_cycle_check_can_fail():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def _needs_an_optional_dependency(module: str, seen: frozenset = frozenset()) -> bool:
    """Whether importing ``module`` imports an optional dependency at module level (outside
    ``try`` blocks, which guard an import that may fail)."""
    path = MODULES[module]
    for _, target, lazy in imports(path.read_text(), module, path.name == "__init__.py",
                                   guarded=True):
        if lazy:
            continue
        if target.split(".")[0] in OPTIONAL:
            return True
        owner = _owner(target) if target.startswith("torch_ising") else None
        if owner and owner != module and owner not in seen \
                and _needs_an_optional_dependency(owner, seen | {module}):
            return True
    return False


def test_only_optional_dependencies_are_imported_inside_functions():
    bad = []
    for name, path in MODULES.items():
        for line, target, lazy in imports(path.read_text(), name, path.name == "__init__.py"):
            if not lazy:
                continue
            if target.split(".")[0] in OPTIONAL:
                continue
            owner = _owner(target) if target.startswith("torch_ising") else None
            if owner and _needs_an_optional_dependency(owner):
                continue
            bad.append(f"{path.relative_to(REPO)}:{line} imports {target}")
    assert not bad, "imports inside functions of what is not optional:\n" + "\n".join(bad)


@pytest.mark.parametrize("source, module, lazy", [
    ("import torch_ising.commands.reproduce", "torch_ising.lattice.reference", False),
    ("from torch_ising.commands import train", "torch_ising.lattice.reference", False),
    ("from .commands.train import run", "torch_ising.x", False),
    ("from .. import cli", "torch_ising.reproduction.pipeline", False),
    ("def f():\n    from torch_ising.commands.heat_capacity import run", "torch_ising.x", True),
    ("import importlib\nimportlib.import_module('torch_ising.commands.train')", "torch_ising.x",
     False),
])
def test_the_import_scan_sees_every_spelling(source, module, lazy):
    found = [(name, inner) for _, name, inner in imports(source, module)
             if name.startswith("torch_ising.c")]
    assert found and all(inner == lazy for _, inner in found), (source, found)


def test_the_library_never_imports_the_command_line():
    exempt = ("torch_ising.commands", "torch_ising.cli", "torch_ising.__main__")
    bad = [f"{m} -> {t}" for m, targets in graph().items()
           if not m.startswith(exempt) and m != "torch_ising"
           for t in targets if t.startswith(("torch_ising.commands", "torch_ising.cli"))]
    assert not bad, bad


# ----- the backends' private names stay inside torch_ising/sampler/backends -------------------
# Nothing outside it uses a private name of the backends (its ``_``-modules, or ``_``-names of
# its modules): the kernels are reached through the sampler core and
# ``torch_ising.sampler.backends.sessions``.
BACKENDS = "torch_ising.sampler.backends"


def _private_backend_uses(path: Path, module: str) -> list[str]:
    found = []
    tree = ast.parse(path.read_text(), filename=str(path))
    package = module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            target, names = "", [a.name for a in node.names]
        else:
            continue
        for full in ([target] if target else []) + [n for n in names if "." in n]:
            if full.startswith(BACKENDS) and any(part.startswith("_")
                                                 for part in full.split(".")[3:]):
                found.append(f"{path.name}:{node.lineno} imports {full}")
        if target.startswith(BACKENDS):
            found += [f"{path.name}:{node.lineno} imports {target}.{n}"
                      for n in names if n.startswith("_")]
    return found


def test_only_the_backends_use_their_private_names():
    files = [(p, module_name(p)) for p in sorted(ROOT.rglob("*.py"))
             if not p.is_relative_to(ROOT / "sampler" / "backends")]
    files += [(p, "scripts." + p.stem) for p in sorted((REPO / "scripts").glob("*.py"))]
    found = [use for f, m in files for use in _private_backend_uses(f, m)]
    assert not found, "\n".join(found)


def test_the_check_sees_each_kind_of_private_use(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from torch_ising.sampler.backends._sweep_kernels import run_kernel\n"
                     "from ..sampler.backends import _rng\n"
                     "from torch_ising.sampler.backends.numba_cuda import _Launch\n"
                     "import torch_ising.sampler.backends._fastmath\n"
                     "from torch_ising.sampler.backends.sessions import numba_session\n")
    uses = _private_backend_uses(probe, "torch_ising.analysis.probe")
    assert [u.split(":")[1].split()[0] for u in uses] == ["1", "2", "3", "4"], uses
