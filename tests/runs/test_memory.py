"""The preflight memory check (torch_ising.runs.memory)."""

from __future__ import annotations

import pytest

from torch_ising.runs import memory
from torch_ising.runs.errors import OutputGuardError
from torch_ising.runs.memory import ResourceError, check_memory


def test_check_memory(monkeypatch):
    total = memory.machine_memory_bytes()
    assert total is not None and total > 2 ** 26
    check_memory(2 ** 20, "a small array")
    with pytest.raises(ResourceError, match="huge arrays: needs about .* of memory") as info:
        check_memory(1000 * total, "huge arrays", fix="use fewer")
    assert str(info.value).endswith("of this machine; use fewer")
    check_memory(0.4 * total, "fits", fraction=0.5)
    with pytest.raises(ResourceError):
        check_memory(0.6 * total, "does not fit in half", fraction=0.5)
    monkeypatch.setattr(memory, "machine_memory_bytes", lambda device=None: None)
    check_memory(10 ** 30, "unknown machine: no check")


def test_sizes_are_written_in_binary_units():
    assert memory._gib(3 * 2 ** 30) == "3.0 GiB"
    assert memory._gib(5 * 2 ** 40) == "5.0 TiB"


def test_a_cgroup_limit_below_the_machine_caps_it(monkeypatch):
    monkeypatch.setattr(memory, "_cgroup_limit", lambda: 2 ** 27)
    assert memory.machine_memory_bytes() == 2 ** 27


def test_the_error_hierarchy():
    assert issubclass(ResourceError, OutputGuardError) and issubclass(ResourceError, ValueError)
