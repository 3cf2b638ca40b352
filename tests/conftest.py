"""Shared fixtures: the authors' data folder (tests skip cleanly when it is absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from torch_ising.authors import reference_data_dir


# The sub-folders of the authors' data (see torch_ising.authors); a folder without them (for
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
