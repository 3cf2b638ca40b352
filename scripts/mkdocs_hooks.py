"""Build-time hooks for the documentation site (mkdocs.yml names this file under ``hooks``).

- The notebooks live in ``notebooks/`` at the repository root; they are added to the site as
  ``notebooks/*.ipynb`` (mkdocs-jupyter renders and executes them) and run at their smoke size
  (``TORCH_ISING_NOTEBOOK_SMOKE=1``, as tests/test_notebooks.py runs them), so the build stays
  fast. Set ``TORCH_ISING_NOTEBOOK_SMOKE=0`` to render them at their default size.
- The API reference is one page per public subpackage, generated from the package tree: every
  public module (no leading underscore in its dotted path) gets a ``::: module`` block, so a new
  module is documented without editing anything here, and a removed one cannot linger.
- Every public module, and every public class, function and method it exports, must have a
  docstring: each one missing is a warning, so ``mkdocs build --strict`` fails on it
  ([`missing_docstrings`][] lists them; tests/test_docs.py checks the same).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torch_ising"
NOTEBOOKS = ROOT / "notebooks"

log = logging.getLogger("mkdocs.hooks.torch_ising")

PACKAGE_OPTIONS = "    options:\n      members: false\n      show_root_heading: true\n"


def _is_public(parts: tuple[str, ...]) -> bool:
    return not any(p.startswith("_") for p in parts)


def _packages() -> list[tuple[str, ...]]:
    """Dotted paths (as tuples) of the public packages, the top level first, in tree order."""
    inits = sorted(PACKAGE.rglob("__init__.py"))
    found = [(), *(p.relative_to(PACKAGE).parent.parts for p in inits)]
    return [("torch_ising", *parts) for parts in dict.fromkeys(found) if _is_public(parts)]


def _modules(package: tuple[str, ...]) -> list[str]:
    """The public modules directly inside ``package`` (subpackages get their own page)."""
    folder = PACKAGE.joinpath(*package[1:])
    names = sorted(p.stem for p in folder.glob("*.py") if _is_public((p.stem,)))
    return [".".join((*package, n)) for n in names if n != "__main__"]


def page_name(package: tuple[str, ...]) -> str:
    return "api/" + ".".join(package) + ".md"


def page_text(package: tuple[str, ...]) -> str:
    dotted = ".".join(package)
    lines = [f"# `{dotted}`\n", f"::: {dotted}\n{PACKAGE_OPTIONS}"]
    subpackages = [p for p in _packages() if len(p) == len(package) + 1 and p[:-1] == package]
    if subpackages:
        lines.append("Subpackages: " + ", ".join(
            f"[`{'.'.join(p)}`]({'.'.join(p)}.md)" for p in subpackages) + ".\n")
    lines += [f"::: {m}\n" for m in _modules(package)]
    return "\n".join(lines)


def missing_docstrings() -> list[str]:
    """Dotted paths of the public modules, classes, functions and methods without a docstring.

    Public: no leading underscore anywhere in the path; a module's members count when its
    ``__all__`` lists them (all its public names when it has none); imported names are checked
    where they are defined; attributes are documented by their module or class.
    """
    import griffe

    package = griffe.load("torch_ising", search_paths=[str(ROOT)], resolve_aliases=False)
    missing: list[str] = []

    def check_module(module) -> None:
        if not _is_public(tuple(module.path.split(".")[1:])):
            return
        if not module.docstring:
            missing.append(module.path)
        for name, member in module.members.items():
            if member.is_alias or name.startswith("_"):
                continue
            if member.is_module:
                check_module(member)
                continue
            if module.exports is not None and name not in module.exports:
                continue
            if member.is_attribute:
                continue
            if not member.docstring:
                missing.append(member.path)
            if member.is_class:
                missing.extend(m.path for n, m in member.members.items()
                               if not (m.is_alias or n.startswith("_") or m.is_attribute)
                               and not m.docstring)

    check_module(package)
    return missing


def on_startup(command: str, dirty: bool) -> None:
    os.environ.setdefault("TORCH_ISING_NOTEBOOK_SMOKE", "1")


def on_pre_build(config) -> None:
    for path in missing_docstrings():
        log.warning("no docstring: %s (every public name is documented)", path)


def on_config(config):
    config.nav.append({"API reference": [
        {".".join(p): page_name(p)} for p in _packages()]})
    return config


@event_priority(100)  # before mkdocs-jupyter's on_files, which turns .ipynb files into pages
def on_files(files: Files, config) -> Files:
    for nb in sorted(NOTEBOOKS.glob("*.ipynb")):
        files.append(File(f"notebooks/{nb.name}", src_dir=str(ROOT), dest_dir=config.site_dir,
                          use_directory_urls=config.use_directory_urls))
    for package in _packages():
        files.append(File.generated(config, page_name(package), content=page_text(package)))
    return files
