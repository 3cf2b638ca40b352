"""The command line's conventions: --version, the bare command, exit statuses, plain-text help
and logging levels."""

from __future__ import annotations

import logging
import re
import subprocess
import sys
from pathlib import Path

import pytest

import torch_ising
from torch_ising import cli

LATTICE = ["lattice-correlations", "--size", "4", "--sweeps", "10", "--warmup", "0"]


def test_version_is_the_package_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out.strip() == f"torch-ising {torch_ising.__version__}"
    assert re.fullmatch(r"\d+\.\d+\.\d+(\.dev\d+)?", torch_ising.__version__)


def test_one_version_source():
    # pyproject.toml reads the version from torch_ising/_utils/version.py and states none itself;
    # the package shows the same one.
    from torch_ising._utils import version

    text = (Path(__file__).resolve().parents[2] / "pyproject.toml").read_text()
    assert 'dynamic = ["version"]' in text
    assert 'version = { attr = "torch_ising._utils.version.__version__" }' in text
    assert torch_ising.__version__ == version.__version__
    assert not re.search(r'^version\s*=\s*"', text, re.M)


def test_bare_command_prints_usage_and_exits_2():
    res = subprocess.run([sys.executable, "-m", "torch_ising"], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2
    assert "usage: torch-ising" in res.stderr and "reproduce" in res.stderr
    assert res.stdout == ""


def test_help_is_plain_text(capsys):
    parser = cli.build_parser()
    sub = parser._subparsers._group_actions[0]
    texts = [parser.format_help()] + [p.format_help() for p in sub.choices.values()]
    for text in texts:
        for markup in ("``", ":func:", ":class:", ":mod:", "][", "[`"):
            assert markup not in text, (markup, text[:400])


def test_plain_text_drops_docstring_markup():
    assert cli.plain_text("see [`run`][torch_ising.sampler.core.run] and ``x``, `y`; "
                          "[protocol: embodied agents][embodied-agents]") == \
        "see run and x, y; protocol: embodied agents"


def test_bad_input_exits_2_with_one_line(tmp_path, capsys):
    # --size 1 is outside the flag's declared bounds: refused when the arguments are parsed
    # (exit 2), one line naming the flag, no traceback.
    with pytest.raises(SystemExit) as exit_:
        cli.main(["lattice-correlations", "--size", "1", "--sweeps", "10", "--quiet",
                  "--out", str(tmp_path / "x.npz")])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "--size" in err
    assert "error:" in err and "Traceback" not in err and "bug" not in err


def test_library_error_types_are_bad_input():
    from torch_ising._utils.io import FileFormatError
    from torch_ising.runs.errors import FolderLockedError
    assert cli.is_bad_input(FolderLockedError("held"))
    assert cli.is_bad_input(FileFormatError("bad file"))


def test_value_errors_from_outside_the_library_are_bugs(tmp_path, capsys, monkeypatch):
    from torch_ising.lattice import correlations as lc

    def numpy_fails(*args, **kwargs):
        import numpy as np
        np.zeros(3).reshape(2, 2)          # ValueError raised inside numpy: a bug

    monkeypatch.setattr(lc, "simulate", numpy_fails)
    assert cli.main(LATTICE + ["--quiet", "--out", str(tmp_path / "x.npz")]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "this is a bug, please report it" in err

    def wrong_call(*args, **kwargs):
        return len(1, 2)                    # TypeError from a wrong call: a bug

    monkeypatch.setattr(lc, "simulate", wrong_call)
    assert cli.main(LATTICE + ["--quiet", "--out", str(tmp_path / "x.npz")]) == 1
    assert "this is a bug" in capsys.readouterr().err


def test_unexpected_exceptions_exit_1(tmp_path, capsys, monkeypatch):
    from torch_ising.lattice import correlations as lc

    def key_error(*args, **kwargs):
        raise KeyError("a missing key")

    monkeypatch.setattr(lc, "simulate", key_error)
    assert cli.main(LATTICE + ["--quiet", "--out", str(tmp_path / "x.npz")]) == 1
    err = capsys.readouterr().err
    assert "KeyError" in err and "Traceback" in err and "this is a bug" in err


@pytest.mark.parametrize("flags,level", [(["--quiet"], logging.WARNING), ([], logging.INFO),
                                         (["-v"], logging.DEBUG)])
def test_logging_levels(tmp_path, monkeypatch, flags, level):
    from torch_ising.lattice import correlations as lc

    seen = {}

    def record_level(*args, **kwargs):
        seen["level"] = logging.getLogger("torch_ising").getEffectiveLevel()
        raise KeyboardInterrupt            # stop before any work

    monkeypatch.setattr(lc, "simulate", record_level)
    assert cli.main(LATTICE + flags + ["--out", str(tmp_path / "x.npz")]) == 130
    assert seen["level"] == level
    # the run's handler is gone afterwards: the library leaves logging to its caller
    assert not logging.getLogger("torch_ising").handlers


def test_progress_messages_are_logged_to_stderr(tmp_path, capsys):
    from torch_ising._utils.io import TEMP_TAG
    stale = tmp_path / f".x.npz{TEMP_TAG}999999999-abcd.tmp"
    stale.write_bytes(b"half")
    out = str(tmp_path / "x.npz")
    assert cli.main(LATTICE + ["--out", out]) == 0
    captured = capsys.readouterr()
    assert "removed 1 temporary file" in captured.err
    assert "removed" not in captured.out
    stale.write_bytes(b"half")
    assert cli.main(LATTICE + ["--quiet", "--out", str(tmp_path / "y.npz")]) == 0
    assert "removed" not in capsys.readouterr().err
