"""The documentation site's sources: every public module has an API page, every public name a
docstring, the protocol page the sections the docstrings point at, and no docstring cites a
document users do not have. The strict build itself runs in CI (``.ci/run``: ``mkdocs build
--strict``); these checks need only griffe (installed with the ``docs`` extra)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _hooks():
    pytest.importorskip("mkdocs", reason="the docs extra is not installed")
    pytest.importorskip("griffe", reason="the docs extra is not installed")
    spec = importlib.util.spec_from_file_location("mkdocs_hooks",
                                                  REPO / "scripts" / "mkdocs_hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _public_modules() -> set[str]:
    found = set()
    for path in (REPO / "torch_ising").rglob("*.py"):
        parts = list(path.relative_to(REPO).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts[-1] == "__main__" or any(p.startswith("_") for p in parts[1:]):
            continue
        found.add(".".join(parts))
    return found


def test_every_public_module_has_an_api_page():
    hooks = _hooks()
    rendered = set()
    for package in hooks._packages():
        text = hooks.page_text(package)
        rendered.update(re.findall(r"^::: (\S+)$", text, re.M))
    assert rendered == _public_modules()


def test_every_public_name_has_a_docstring():
    assert _hooks().missing_docstrings() == []


def test_the_protocol_page_has_every_section_the_docstrings_point_at():
    text = (REPO / "docs" / "protocol.md").read_text()
    anchors = set(re.findall(r"\{#([a-z-]+)\}", text))
    cited = set()
    for path in (REPO / "torch_ising").rglob("*.py"):
        cited.update(re.findall(r"\]\[((?:glauber|reference|critical|embodied|measurements|"
                                r"authors)[a-z-]*)\]", path.read_text()))
    assert cited and cited <= anchors, cited - anchors


def test_no_docstring_cites_internal_documents():
    pattern = re.compile(r"\bSPEC (section )?\d|\b[Ii]ssue #?\d")
    hits = [f"{p.relative_to(REPO)}:{i}" for p in (REPO / "torch_ising").rglob("*.py")
            for i, line in enumerate(p.read_text().splitlines(), 1) if pattern.search(line)]
    assert not hits, hits


def test_site_config_is_strict_and_opens_from_disk():
    text = (REPO / "mkdocs.yml").read_text()
    assert re.search(r"^strict: true", text, re.M)
    assert re.search(r"^use_directory_urls: false", text, re.M)
    assert "allow_errors: false" in text
    assert "execute: !ENV [TORCH_ISING_DOCS_EXECUTE, true]" in text
