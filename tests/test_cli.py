import subprocess
import sys

from torch_ising.cli import COMMAND_MODULES, build_parser, main


def test_help_lists_every_subcommand(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    for name in build_parser()._subparsers._group_actions[0].choices:
        assert name in out
    assert len(COMMAND_MODULES) == len(build_parser()._subparsers._group_actions[0].choices)


def test_python_dash_m_entry_point():
    res = subprocess.run([sys.executable, "-m", "torch_ising", "--help"], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and "usage: torch-ising" in res.stdout
