"""Shared fixtures: the authors' data folder (tests skip cleanly when it is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from torch_ising.authors.networks import reference_data_dir


# The sub-folders of the authors' data (see torch_ising.authors.networks); a folder without them (for
# instance an empty TORCH_ISING_REFERENCE_DATA, as CI's second run sets) holds no data.
AUTHORS_FOLDERS = ("isolated-networks", "mountain-car", "acrobot", "lattice-correlations")


@pytest.fixture(scope="session")
def reference_data() -> Path:
    folder = reference_data_dir()
    if folder is None:
        pytest.skip("the authors' reference data (../shared/reference-data) is not present")
    missing = [name for name in AUTHORS_FOLDERS if not any((folder / name).glob("*.np[yz]"))]
    if missing:
        pytest.skip(f"the authors' reference data folder {folder} lacks {missing}")
    return folder


def pytest_configure(config):
    # Test tensors are small: one intra-op thread is faster and keeps timings stable when
    # several processes share the machine.
    import torch
    torch.set_num_threads(1)


@pytest.fixture
def unwritable_dir(tmp_path):
    """A folder path this process cannot write into, for "fails before computing" tests.

    A read-only folder (mode 0555), except as root, whom permission bits do not stop (as in
    CI containers): then a folder under a regular file, which nobody can create.
    """
    import os

    if hasattr(os, "geteuid") and os.geteuid() != 0:
        folder = tmp_path / "read-only"
        folder.mkdir()
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
    else:
        blocker = tmp_path / "a-regular-file"
        blocker.write_text("not a folder")
        yield blocker / "out"


@pytest.fixture
def start_command():
    """``start_command(argv, folder)``: run ``python -m torch_ising *argv`` in a subprocess
    and return it once it holds the lock of ``folder`` (its pid is in the lock file), so a
    test can run a second command on the same folder at the same time. Leftover processes
    are interrupted at teardown."""
    import json
    import os
    import signal
    import subprocess
    import sys
    import tempfile
    import time

    from torch_ising.runs.folder_lock import LOCK_NAME

    started = []

    def start(argv, folder, timeout=120.0):
        # Output goes to a file, not a pipe: nobody reads a pipe while the command runs, and a
        # full one would block the command (also on its way out after a signal).
        log = tempfile.TemporaryFile(mode="w+")
        # Ctrl-C as in a terminal: a process started in the background by a non-interactive
        # shell (as a CI job may be) inherits SIGINT ignored, and Python then never raises
        # KeyboardInterrupt; so the command runs with Python's own SIGINT handler installed.
        launcher = ("import runpy, signal, sys; "
                    "signal.signal(signal.SIGINT, signal.default_int_handler); "
                    "sys.argv = ['torch_ising'] + sys.argv[1:]; "
                    "runpy.run_module('torch_ising', run_name='__main__', alter_sys=True)")
        proc = subprocess.Popen([sys.executable, "-c", launcher, *map(str, argv)],
                                stdout=log, stderr=subprocess.STDOUT, text=True,
                                env=dict(os.environ))
        proc.log = log
        started.append(proc)
        lock = Path(folder) / LOCK_NAME
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                log.seek(0)
                raise AssertionError(f"{argv} ended (rc {proc.returncode}) before holding "
                                     f"{lock}: {log.read()[-3000:]}")
            try:
                if json.loads(lock.read_text()).get("pid") == proc.pid:
                    return proc
            except (OSError, ValueError):
                pass
            time.sleep(0.05)
        raise AssertionError(f"{argv} did not take {lock} within {timeout} s")

    def interrupt(proc, ready: Path, pattern: str, timeout: float = 120.0) -> int:
        """Ctrl-C ``proc`` once a file matching ``pattern`` exists in ``ready`` (the run is
        in its main loop, past imports and compilation, which defer signals on a loaded
        machine); returns its exit status, or fails with its output."""
        deadline = time.monotonic() + timeout
        while not any(Path(ready).glob(pattern)) and proc.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.log.seek(0)
            try:  # which signals it ignores, blocks or catches (hex masks), for the reader
                status = [line for line in Path(f"/proc/{proc.pid}/status").read_text()
                          .splitlines() if line.startswith(("State", "Sig"))]
            except OSError:
                status = []
            raise AssertionError(f"no exit {timeout} s after Ctrl-C ({status}): "
                                 f"{proc.log.read()[-3000:]}")

    start.interrupt = interrupt
    yield start
    for proc in started:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        proc.log.close()
