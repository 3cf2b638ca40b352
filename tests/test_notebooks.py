"""The notebooks in notebooks/: committed without outputs, and each runs end to end.

Every notebook is executed with nbclient (kernel "python3", cwd = notebooks/) at its smoke size
(``TORCH_ISING_NOTEBOOK_SMOKE=1`` in the kernel's environment, under 40 s each); any failing
cell fails the test. ``04_authors_agents`` is also run with an empty data folder, where it must
say it skips and still run every cell. Only the executions skip, and only when nbclient is
not installed; the checks on the committed files need nothing beyond the standard library.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
EXPECTED = ("01_quickstart", "02_isolated_networks", "03_extending", "04_authors_agents",
            "05_boltzmann_machines_on_data")
CELL_TIMEOUT_S = 300  # per cell; smoke cells take seconds, this only stops a hung kernel


def _cells(path: Path) -> list[dict]:
    """The notebook's cells as plain JSON (no Jupyter package needed to check them)."""
    return json.loads(path.read_text(encoding="utf-8"))["cells"]


def _source(cell: dict) -> str:
    src = cell.get("source", "")
    return "".join(src) if isinstance(src, list) else src


def _execute(path: Path, env: dict[str, str]):
    """Run ``path`` in a fresh python3 kernel with ``env``; returns the executed notebook."""
    pytest.importorskip("nbclient", reason="nbclient is not installed (pip install nbclient "
                                           "nbformat ipykernel): notebooks not executed")
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(str(path), as_version=4)
    client = NotebookClient(nb, kernel_name="python3", timeout=CELL_TIMEOUT_S,
                            resources={"metadata": {"path": str(NOTEBOOK_DIR)}})
    # A CellExecutionError (any cell raising) propagates and fails the test.
    client.execute(env=env, cwd=str(NOTEBOOK_DIR))
    return nb


def _smoke_env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["TORCH_ISING_NOTEBOOK_SMOKE"] = "1"
    env.update(extra)
    return env


def _stream_text(nb) -> str:
    return "".join(out.get("text", "") for cell in nb.cells if cell.cell_type == "code"
                   for out in cell.get("outputs", []) if out.get("output_type") == "stream")


def test_all_notebooks_are_present():
    assert tuple(p.stem for p in NOTEBOOKS) == EXPECTED


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_without_outputs(path):
    cells = _cells(path)
    assert any(c["cell_type"] == "code" for c in cells), f"{path.name} has no code cells"
    dirty = [i for i, c in enumerate(cells)
             if c["cell_type"] == "code" and (c.get("outputs") or c.get("execution_count")
                                               is not None)]
    assert not dirty, f"{path.name}: cells {dirty} have outputs or execution counts; clear them"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_notebook_has_one_size_knob(path):
    source = "\n".join(_source(c) for c in _cells(path) if c["cell_type"] == "code")
    assert "SCALE = 1.0" in source and "TORCH_ISING_NOTEBOOK_SMOKE" in source


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_at_smoke_size(path):
    nb = _execute(path, _smoke_env())
    text = _stream_text(nb)
    assert "SCALE=0.1" in text, "TORCH_ISING_NOTEBOOK_SMOKE=1 did not reach the kernel"
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.get("output_type") == "error"]
    assert not errors


@pytest.mark.slow
def test_authors_notebook_skips_without_data(tmp_path):
    path = NOTEBOOK_DIR / "04_authors_agents.ipynb"
    # An existing but empty folder: reference_data_dir() returns it, and it has no agents.
    nb = _execute(path, _smoke_env(TORCH_ISING_REFERENCE_DATA=str(tmp_path)))
    text = _stream_text(nb)
    assert "SKIPPING" in text and "skipped: no authors' data" in text
