"""torch_ising._utils.validation: seeds and devices are checked with errors that say what to use."""

from __future__ import annotations

import pytest
import torch

from torch_ising._utils.validation import MAX_SEED, check_device, check_seed


def test_check_device(monkeypatch):
    assert check_device(None) == torch.device("cpu")
    assert check_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match="'gpu-please' is not a torch device; use cpu"):
        check_device("gpu-please")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ValueError, match="--device cuda: CUDA is not available here"):
        check_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    assert check_device("cuda:0") == torch.device("cuda:0")
    with pytest.raises(ValueError, match="has 1 CUDA device"):
        check_device("cuda:3")
    with pytest.raises(ValueError, match="only cpu, cuda and mps"):
        check_device("meta")


def test_check_seed():
    assert check_seed(0) == 0 and check_seed(MAX_SEED) == MAX_SEED
    for bad in (-1, MAX_SEED + 1):
        with pytest.raises(ValueError, match=r"0 \.\. 2\^63 - 1"):
            check_seed(bad)
    for bad in (1.0, True, "3"):
        with pytest.raises(TypeError, match="must be an integer"):
            check_seed(bad)
