"""The output folder's lock (torch_ising.runs.folder_lock); a second process's refusal is tested
through OutputFolder in test_output_folder.py."""

from __future__ import annotations

import json
import os

import pytest

from torch_ising.runs.folder_lock import LOCK_NAME, acquire_folder_lock, release_folder_lock
from torch_ising.runs.errors import OutputGuardError


def test_lock_file_names_its_holder_and_goes_with_the_last_release(tmp_path):
    key = acquire_folder_lock(tmp_path, "torch-ising train --seed 7")
    info = json.loads((tmp_path / LOCK_NAME).read_text())
    assert info["pid"] == os.getpid() and info["command"] == "torch-ising train --seed 7"
    assert info["folder"] == str(tmp_path) and info["started"]
    # A nested guard of the same folder in this process shares the lock.
    assert acquire_folder_lock(tmp_path / ".", "nested") == key
    release_folder_lock(key)
    assert (tmp_path / LOCK_NAME).is_file()
    release_folder_lock(key)
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_missing_folder_is_a_guard_error(tmp_path):
    with pytest.raises(OutputGuardError, match="cannot create the lock file"):
        acquire_folder_lock(tmp_path / "absent", "cmd")
