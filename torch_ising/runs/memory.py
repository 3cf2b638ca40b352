"""Preflight memory check: refuse a run whose arrays cannot fit, before computing.

One job: estimate-against-capacity. [`machine_memory_bytes`][] says how much memory a
device has (a CUDA GPU's own, else the machine's physical memory, capped by the container's
cgroup limit); [`check_memory`][] compares a run's estimated array size with it and raises
[`ResourceError`][], naming the arrays, the flags that size them and what to do, instead
of a MemoryError or an allocator traceback after minutes of swapping. (The device itself is
checked by `torch_ising._utils.validation.check_device`.)

These names are also importable from [`torch_ising.runs.output_folder`][], where they lived
before.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from torch_ising.runs.errors import ResourceError
import torch

__all__ = ["ResourceError", "check_memory", "machine_memory_bytes"]


def _cgroup_limit() -> int | None:
    """The container's memory limit (cgroup v2, then v1), when one is set."""
    for name in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(name).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 1 << 60:     # v1 writes a huge number for "none"
            return int(text)
    return None


def machine_memory_bytes(device: Any = None) -> int | None:
    """Total memory of ``device``: the GPU's for CUDA, else the machine's physical memory
    (``os.sysconf``; the container's cgroup limit when lower). None when unknown."""
    if device is not None and getattr(device, "type", str(device).split(":")[0]) == "cuda":

        index = getattr(device, "index", None)
        return int(torch.cuda.get_device_properties(index or 0).total_memory)
    try:
        total = int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return None
    limit = _cgroup_limit()
    return min(total, limit) if limit else total


def _gib(nbytes: float) -> str:
    for unit in ("GiB", "TiB", "PiB", "EiB"):
        nbytes /= 2 ** (30 if unit == "GiB" else 10)
        if nbytes < 1024:
            break
    return f"{nbytes:,.1f} {unit}"


def check_memory(nbytes: float, what: str, device: Any = None, fraction: float = 1.0,
                 fix: str = "choose smaller sizes or fewer networks, agents, betas or "
                            "replicas") -> None:
    """Refuse a run whose arrays (estimated at ``nbytes``) exceed ``fraction`` of the memory
    of ``device`` (see [`machine_memory_bytes`][]), before anything is allocated.

    Without this a huge size ends in a MemoryError or an allocator traceback, possibly after
    minutes of swapping. ``what`` names the arrays and the flags that size them, ``fix`` says
    what to do instead. Estimates are of the main arrays only, so only runs that cannot fit
    are refused; no check where the memory is unknown.
    """
    total = machine_memory_bytes(device)
    if total is None or nbytes <= fraction * total:
        return
    where = "this GPU" if getattr(device, "type", None) == "cuda" else "this machine"
    raise ResourceError(f"{what}: needs about {_gib(nbytes)} of memory for its arrays, more "
                        f"than the {_gib(total)} of {where}; {fix}")
