"""Shared fixtures: the authors' data folder (tests skip cleanly when it is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from torch_ising.authors import reference_data_dir


@pytest.fixture(scope="session")
def reference_data() -> Path:
    folder = reference_data_dir()
    if folder is None:
        pytest.skip("the authors' reference data (../shared/reference-data) is not present")
    return folder


def pytest_configure(config):
    # Test tensors are small: one intra-op thread is faster and keeps timings stable when
    # several processes share the machine.
    import torch
    torch.set_num_threads(1)
