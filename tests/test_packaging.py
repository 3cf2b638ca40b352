"""The package as a user installs it: a wheel built from this checkout, installed into a fresh
virtual environment outside the checkout, runs the command line and imports every
subpackage under the one ``torch_ising`` namespace (no top-level ``envs`` or ``analysis``)."""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import torch_ising

REPO = Path(__file__).resolve().parents[1]


def _run(argv: list[str], cwd: Path, env: dict | None = None, timeout: float = 300):
    proc = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env)
    assert proc.returncode == 0, (argv, proc.stdout[-2000:], proc.stderr[-2000:])
    return proc


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # Built from a copy: an in-place build leaves build/ in the checkout, and a later build
    # would package stale modules from it.
    src = out / "src"
    anywhere = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info",
                                      "__pycache__", "site", ".cache")

    def ignore(folder, names):
        # runs/ and results/ are output folders only at the top: torch_ising/runs is code
        top = {"runs", "results"} & set(names) if Path(folder) == REPO else set()
        return anywhere(folder, names) | top

    shutil.copytree(REPO, src, ignore=ignore)
    # --no-build-isolation: build with this environment's setuptools (no download)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
          "--quiet", "-w", str(out), str(src)], cwd=out)
    (whl,) = out.glob("torch_ising-*.whl")
    return whl


def test_wheel_holds_one_namespace_and_its_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert tops == {"torch_ising"}, tops
    for needed in ("torch_ising/envs/coding.py", "torch_ising/analysis/beta_sweep.py",
                   "torch_ising/data/lattice_L20_critical.npz", "torch_ising/sampler/backends/sessions.py",
                   "torch_ising/py.typed"):
        assert needed in names


def test_installed_wheel_runs_outside_the_checkout(wheel, tmp_path):
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], cwd=tmp_path)
    py = venv / "bin" / "python"
    purelib = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                                        "['purelib'])"], cwd=tmp_path).stdout.strip())
    # The dependencies (torch, numba, ...) come from this environment's site-packages as a
    # plain path: its .pth files (the editable install's finder among them) are not run.
    deps = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]]
            if Path(p).is_dir()]
    (purelib / "deps-from-test.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    _run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--quiet", str(wheel)],
         cwd=tmp_path)
    user = tmp_path / "project"
    (user / "envs").mkdir(parents=True)          # a user's own envs/ folder must not matter
    (user / "envs" / "__init__.py").write_text("raise ImportError('the user envs package')\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = _run([str(venv / "bin" / "torch-ising"), "--help"], cwd=user, env=env).stdout
    assert "reproduce" in out and "authors-data" in out
    version = _run([str(venv / "bin" / "torch-ising"), "--version"], cwd=user, env=env).stdout
    assert version.strip() == f"torch-ising {torch_ising.__version__}", version
    meta = [n for n in zipfile.ZipFile(wheel).namelist() if n.endswith(".dist-info/METADATA")]
    text = zipfile.ZipFile(wheel).read(meta[0]).decode()
    assert f"Version: {torch_ising.__version__}" in text and "License-Expression: MIT" in text
    smoke = ("import torch_ising, torch_ising.envs as e, torch_ising.analysis.entropy as a, "
             "gymnasium, torch\n"
             "assert 'site-packages' in torch_ising.__file__, torch_ising.__file__\n"
             "g = torch.Generator().manual_seed(0)\n"
             "net = torch_ising.IsingParams.random(2, torch_ising.fully_connected(5), g)\n"
             "print(float(torch_ising.exact_statistics(net).heat_capacity[0]) > 0,\n"
             "      e.MountainCarParams.paper().speed_coding,\n"
             "      gymnasium.make('torch_ising/AcrobotPaper-v0').spec.id)\n")
    out = _run([str(py), "-c", smoke], cwd=user, env=env).stdout.split()
    assert out == ["True", "mountain_car_published", "torch_ising/AcrobotPaper-v0"], out
