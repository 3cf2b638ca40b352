"""Reading agent files (``nhNN-agentK.npz``), ours and the authors': the arrays of a batch of
files, the controller a file stores, and the authors' folder layout.

[`EmbodiedAgents`][torch_ising.agents.embodied.EmbodiedAgents] turns what [`read_agent_files`][]
returns into agents; this module knows files, not bodies.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np
import torch

from torch_ising._utils.validation import check_n_hidden
from torch_ising._utils.io import FileFormatError, load_npz, settings_of
from torch_ising.model.topology import Topology
from torch_ising.envs.registry import get_env

__all__ = ["AgentFiles", "read_agent_files", "stored_topology", "authors_paths", "LOG_KEYS"]

LOG_KEYS = ("fit_error", "mean_height", "max_height")


@dataclass
class AgentFiles:
    """The arrays of B agent files of one size N, stacked in file order.

    ``h`` (B, N), ``J`` (B, N, N) upper-triangular, ``references`` (B, N, N-1), ``m_target``
    (B, N); ``logs`` name -> (T, B) float64 (only logs every file has, of one length);
    ``masks``: (coupling_mask (N, N), field_mask (N,)) bool numpy arrays the files store, or
    None for files without (written before the mask was stored); ``settings`` of the first
    file; ``names`` the file stems.
    """

    h: torch.Tensor
    J: torch.Tensor
    references: torch.Tensor
    m_target: torch.Tensor
    logs: dict[str, torch.Tensor]
    masks: tuple[np.ndarray, np.ndarray] | None
    settings: dict[str, Any]
    names: list[str]

    @property
    def n_units(self) -> int:
        """N."""
        return int(self.h.shape[1])


def read_agent_files(paths: Sequence[Path], dtype: torch.dtype | None = None) -> AgentFiles:
    """Read and stack agent files (one env and N_h, one controller), in ``dtype`` (default:
    the first file's ``dtype`` setting). Raises ValueError for a mixed batch."""
    if not paths:
        raise ValueError("no agent files given")
    hs, Js, refs, targets, logs, names = [], [], [], [], {k: [] for k in LOG_KEYS}, []
    masks: list[tuple[np.ndarray, np.ndarray] | None] = []
    settings: dict[str, Any] = {}
    for p in paths:
        data = load_npz(p, required=("h", "J", "references", "m_target"),
                        real=("h", "J", "references", "m_target") + tuple(LOG_KEYS))
        s = settings_of(data)
        if settings and (s.get("env"), s.get("n_hidden")) != (settings.get("env"),
                                                             settings.get("n_hidden")):
            raise ValueError(f"{p}: agent of env {s.get('env')!r}, N_h {s.get('n_hidden')} "
                             f"does not match the first file's {settings.get('env')!r}, "
                             f"N_h {settings.get('n_hidden')}")
        settings = settings or s
        want = dtype or getattr(torch, str(s.get("dtype", "float64")), torch.float64)
        hs.append(torch.as_tensor(data["h"], dtype=want))
        Js.append(torch.as_tensor(data["J"], dtype=want))
        refs.append(torch.as_tensor(data["references"], dtype=want))
        targets.append(torch.as_tensor(data["m_target"], dtype=want))
        for k in LOG_KEYS:
            if k in data:
                logs[k].append(torch.as_tensor(data[k], dtype=torch.float64))
        masks.append((data["coupling_mask"], data["field_mask"])
                     if "coupling_mask" in data and "field_mask" in data else None)
        names.append(p.stem)
    n = hs[0].shape[0]
    if any(h.shape[0] != n for h in hs):
        raise ValueError(f"agent files have different sizes N: {[h.shape[0] for h in hs]}")
    first = masks[0]
    if any((m is None) != (first is None) or (m is not None and not (
            np.array_equal(m[0], first[0]) and np.array_equal(m[1], first[1])))
           for m in masks):
        raise ValueError(f"{paths[0]}..: the agent files store different controllers "
                         f"(coupling masks); load each kind separately")
    log_tensors = {k: torch.stack(v, dim=1) for k, v in logs.items()
                   if v and len(v) == len(paths) and len({x.shape for x in v}) == 1}
    return AgentFiles(torch.stack(hs), torch.stack(Js), torch.stack(refs), torch.stack(targets),
                      log_tensors, first, settings, names)


def stored_topology(path: Path, masks: tuple[np.ndarray, np.ndarray],
                    settings: dict[str, Any]) -> Topology:
    """The controller an agent file stores: its masks and the settings' ``groups`` and
    ``input_units``."""
    mask, fmask = masks
    groups = settings.get("groups")
    if mask.dtype != np.bool_ or fmask.dtype != np.bool_ or not isinstance(groups, dict):
        raise FileFormatError(f"{path}: coupling_mask / field_mask must be bool arrays and the "
                              f"settings must hold the unit groups")
    try:
        return Topology.from_mask(torch.from_numpy(mask.copy()), groups,
                                  torch.from_numpy(fmask.copy()),
                                  settings.get("input_units", groups.get("sensors", ())))
    except (TypeError, ValueError) as exc:
        raise FileFormatError(f"{path}: the stored controller is not a valid topology "
                              f"({exc})") from exc


AGENT_FILE = re.compile(r"^nh(\d+)-agent(\d+)\.npz$")


def body_of_folder(path: str | os.PathLike) -> str | None:
    """The registered body an agent file's folder is named after (its own folder, e.g.
    ``mountain-car/``, or the one above, e.g. the authors' ``Mountain-Car/files/``), any
    spelling; None when neither names one. The authors' files say their body only so."""

    p = Path(path).absolute()
    for folder in (p.parent, p.parent.parent):
        try:
            return get_env(folder.name.lower()).name
        except (ValueError, KeyError):
            continue
    return None


def authors_paths(source: Any, env: str, n_hidden: int | None) -> list[Path]:
    """The agent files of ``source``: a list of paths, one file, or a folder (or its ``env``
    subfolder) of ``nhNN-agentK.npz`` files of size ``n_hidden`` (needed if it holds several)."""
    if not isinstance(source, (str, os.PathLike)):
        paths = [Path(p) for p in source]
        if not paths:
            raise ValueError("no agent files given")
        return paths
    folder = Path(source)
    if folder.is_file():
        return [folder]
    if (folder / env).is_dir():
        folder = folder / env
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder of agent files")
    found: dict[int, list[tuple[int, Path]]] = {}
    for p in folder.iterdir():
        m = AGENT_FILE.match(p.name)
        if m:
            found.setdefault(int(m.group(1)), []).append((int(m.group(2)), p))
    if not found:
        raise FileNotFoundError(f"{folder}: no nhNN-agentK.npz files")
    if n_hidden is None:
        if len(found) > 1:
            raise ValueError(f"{folder} holds agents of several sizes N_h = {sorted(found)}; "
                             f"pass n_hidden")
        n_hidden = next(iter(found))
    n_hidden = check_n_hidden(n_hidden)
    if n_hidden not in found:
        raise FileNotFoundError(f"{folder}: no agents with N_h = {n_hidden}; sizes present: "
                                f"{sorted(found)}")
    return [p for _, p in sorted(found[n_hidden])]
