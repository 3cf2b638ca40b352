"""Every registered body through the command line: CartPole (registered by default), a body of an
installed package (its ``torch_ising.envs`` entry point, in a subprocess that sees the package
pip-installed into a temporary folder), a ``--env package.module:NAME`` reference, and the
one-line errors for an unknown or unloadable body."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.cli import main
from torch_ising.envs import registry
from torch_ising._utils.io import save_npz_atomic

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "tests" / "_support" / "user_body_pkg"
TINY = ["--hidden", "2", "--agents", "2", "--trials", "3", "--sweeps", "20", "--quiet"]


@pytest.fixture()
def reference_file(tmp_path):
    path = tmp_path / "ref.npz"
    save_npz_atomic(path, {"correlations": np.linspace(0.47, 0.71, 101)})
    return str(path)


@pytest.fixture()
def clean_registry(monkeypatch):
    """Bodies registered by a test (a reference's) vanish after it."""
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    monkeypatch.setattr(registry, "_REFERENCES", dict(registry._REFERENCES))


def _load(out: Path, nh: int) -> EmbodiedAgents:
    return EmbodiedAgents.load(sorted(out.glob(f"nh{nh:02d}-agent*.npz")))


def test_cartpole_is_listed_and_trains_through_the_cli(tmp_path, reference_file):
    # the eager backend: the compiled one would spend ~30 s compiling CartPole's kernel
    out = tmp_path / "cp"
    assert main(["train", "--env", "cartpole", *TINY, "--backend", "torch",
                 "--reference", reference_file, "--out", str(out)]) == 0
    agents = _load(out, 2)
    assert agents.env == "cartpole" and agents.preset == "swing_up" and agents.n_units == 8
    assert agents.logs["fit_error"].shape == (3, 2)
    assert np.isfinite(agents.logs["fit_error"].numpy()).all()
    out2 = tmp_path / "cp-classic"  # any spelling, and the body's own presets
    assert main(["train", "--env", "Cart_Pole", "--preset", "classic", *TINY, "--backend",
                 "torch", "--reference", reference_file, "--out", str(out2)]) == 0
    assert _load(out2, 2).preset == "classic"


def test_an_unknown_body_is_one_line_listing_the_known_ones(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "--env", "pendulum", "--out", str(tmp_path)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("torch-ising train: error: argument --env: unknown environment "
                          "'pendulum'; known environments: ['acrobot', 'cartpole', "
                          "'mountain-car']")
    assert "'torch_ising.envs' entry point" in err and "package.module:NAME" in err


def test_a_wrong_preset_of_the_body_is_refused(tmp_path, capsys):
    assert main(["train", "--env", "cartpole", "--preset", "paper", *TINY,
                 "--out", str(tmp_path / "x")]) == 2
    assert "preset must be one of ['swing_up', 'classic'] for cartpole, got 'paper'" \
        in capsys.readouterr().err


def test_a_module_reference_trains(clean_registry, tmp_path, reference_file):
    out = tmp_path / "slider"
    assert main(["train", "--env", "tests._support.user_body_mod:BODY", "--preset", "strong",
                 *TINY, "--backend", "torch", "--reference", reference_file,
                 "--out", str(out)]) == 0
    agents = _load(out, 2)
    assert agents.env == "slider" and agents.preset == "strong" and agents.n_units == 8
    assert registry.reference_of("slider") == "tests._support.user_body_mod:BODY"
    # the same body again, through the callable form: nothing is registered twice
    assert registry.get_env("tests._support.user_body_mod:make_body") is registry.get_env("slider")


@pytest.mark.parametrize("reference, message", [
    ("tests._support.user_body_mod:NOPE", "'tests._support.user_body_mod' has no attribute "
                                          "'NOPE'"),
    ("tests._support.user_body_mod:NOT_A_SPEC", "gives a int, not an EnvSpec"),
    ("tests._support.no_such_module:BODY", "cannot import 'tests._support.no_such_module'"),
    (":BODY", "give 'package.module:NAME'"),
])
def test_bad_references_are_one_line_errors(clean_registry, tmp_path, capsys, reference,
                                            message):
    with pytest.raises(SystemExit):
        main(["train", "--env", reference, "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("torch-ising train: error: argument --env: the body reference ")
    assert message in err


def test_a_module_reference_with_dask_workers_is_refused_before_computing(clean_registry,
                                                                          tmp_path, capsys):
    out = tmp_path / "slider"
    assert main(["train", "--env", "tests._support.user_body_mod:BODY", *TINY,
                 "--workers", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "known to this process only" in err and "entry point" in err
    assert not out.exists()


@pytest.fixture(scope="module")
def installed_package(tmp_path_factory):
    """ti-user-body pip-installed (no dependencies, no network) into a temporary folder; the
    package is copied first so the build leaves nothing in the source tree."""
    base = tmp_path_factory.mktemp("user-body")
    source, target = base / "src", base / "site"
    shutil.copytree(PACKAGE, source)
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                           "--no-build-isolation", "--no-index", "--target", str(target),
                           str(source)], capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        pytest.fail(f"pip could not install the test package: {done.stderr[-2000:]}")
    assert (target / "ti_user_body-0.1.0.dist-info" / "entry_points.txt").is_file()
    return target


def _run_with(site: Path, code: str, timeout: float = 180) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(site), str(ROOT)]))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=ROOT)


def test_an_installed_entry_point_body_trains_from_the_command_line(installed_package,
                                                                    tmp_path, reference_file):
    out = tmp_path / "pendulum"
    argv = ["train", "--env", "pendulum", *TINY, "--backend", "torch", "--reference",
            reference_file, "--out", str(out)]
    code = ("import sys; from torch_ising.cli import main; "
            "from torch_ising.envs.registry import get_env, registered_envs; "
            "from torch_ising.agents.embodied import EmbodiedAgents; "
            f"rc = main({argv!r}); "
            "print(registered_envs()); print(get_env('pendulum').module.__name__); "
            f"a = EmbodiedAgents.load(sorted(__import__('pathlib').Path({str(out)!r})"
            ".glob('nh02-agent*.npz'))); print(a.env, a.preset, a.n_units, a.n_agents); "
            "sys.exit(rc)")
    done = _run_with(installed_package, code)
    assert done.returncode == 0, done.stderr[-3000:]
    names, module, agents = done.stdout.strip().splitlines()[-3:]
    assert names == "('mountain-car', 'acrobot', 'cartpole', 'pendulum')"
    assert module == "ti_user_body.bodies"
    assert agents == "pendulum paper 8 2"
    assert sorted(p.name for p in out.glob("*.npz")) == ["nh02-agent0.npz", "nh02-agent1.npz"]
    # this process has not the package: the body is unknown here, and says how to make it known
    with pytest.raises(ValueError, match="'torch_ising.envs' entry point"):
        registry.get_env("pendulum")


def test_a_broken_entry_point_is_named_in_a_one_line_error(installed_package, tmp_path):
    broken = tmp_path / "site"
    shutil.copytree(installed_package, broken)
    eps = broken / "ti_user_body-0.1.0.dist-info" / "entry_points.txt"
    eps.write_text("[torch_ising.envs]\npendulum = ti_user_body.missing:PENDULUM\n")
    code = "import sys; from torch_ising.cli import main; sys.exit(main(" + repr(
        ["train", "--env", "acrobot", "--out", str(tmp_path / "x")]) + "))"
    done = _run_with(broken, code)
    assert done.returncode == 2, done.stderr[-3000:]
    err = done.stderr.strip().splitlines()[-1]
    assert ("argument --env: the torch_ising.envs entry point 'pendulum = "
            "ti_user_body.missing:PENDULUM' (distribution ti-user-body 0.1.0) failed to load: "
            "ModuleNotFoundError") in err, err
    assert "fix or uninstall that package" in err


def test_figure_scripts_take_any_body(clean_registry, capsys):
    from torch_ising.commands.figure_args import figure_parser, selected_envs

    parser = figure_parser("a figure")
    assert selected_envs(parser.parse_args([])) == ["mountain-car", "acrobot", "cartpole"]
    args = parser.parse_args(["--env", "Cart_Pole", "tests._support.user_body_mod:BODY",
                              "cartpole"])
    assert selected_envs(args) == ["cartpole", "slider"]
    with pytest.raises(SystemExit):
        parser.parse_args(["--env", "pendulum"])
    assert "argument --env: unknown environment 'pendulum'" in capsys.readouterr().err
