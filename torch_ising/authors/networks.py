"""Reading the authors' published networks and agents ([protocol: the authors' data][authors-data]),
stored as plain ``.npz``.

Isolated networks hold ``h`` (N,) and ``J`` (N, N) upper-triangular; agents also hold
``m_target`` (N,) and ``c_reference`` (N, N-1). Agents' units are ordered 4 sensors, N_h hidden,
2 motors. This module only reads such files; it never ships them.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from torch_ising._utils.io import FileFormatError, load_npz, require_real
from torch_ising._utils.validation import InputError
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import Topology, embodied, fully_connected
import hashlib
from torch_ising.runs.output_folder import file_sha256

__all__ = ["AuthorsModel", "load_authors_npz", "reference_data_dir", "reference_data_digest",
           "authors_lattice_runs"]


@dataclass(frozen=True)
class AuthorsModel:
    """One published model: its parameters (B = 1) and, for agents, the learning targets."""

    params: IsingParams
    name: str
    m_target: torch.Tensor | None = None       # (N,)
    c_reference: torch.Tensor | None = None    # (N, N-1), rows sorted decreasing


def reference_data_dir() -> Path | None:
    """The authors' data folder: $TORCH_ISING_REFERENCE_DATA when set, else
    ../shared/reference-data beside the repository; None when absent.

    A variable naming no folder is an ``InputError``,
    as ``--reference-data`` naming none is: an explicit choice is never silently dropped."""
    env = os.environ.get("TORCH_ISING_REFERENCE_DATA")
    if env:
        if not Path(env).is_dir():
            raise InputError(f"TORCH_ISING_REFERENCE_DATA={env}: no such folder; point it at "
                             f"the folder authors-data wrote, or unset it to run without the "
                             f"authors' data")
        return Path(env)
    here = Path(__file__).resolve()
    candidates = [here.parents[2] / "shared" / "reference-data",
                  Path.cwd().parent / "shared" / "reference-data"]
    for c in candidates:
        if c.is_dir():
            return c
    return None


def reference_data_digest(folder: str | os.PathLike | None) -> str | None:
    """sha256 over the names and contents of every ``.npy``/``.npz`` file under ``folder``
    (None when there is no folder): what a cached result made from the authors' data depends
    on, so another or an edited data folder is noticed."""


    if folder is None:
        return None
    root = Path(folder)
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*.np[yz]") if p.is_file()):
        digest.update(f"{path.relative_to(root).as_posix()}\0{file_sha256(path)}\0".encode())
    return digest.hexdigest()


def authors_lattice_runs(folder: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """The authors' two estimates of P(c), ``{"run-a": (79800,), "run-b": (79800,)}`` as far
    as present in ``folder/lattice-correlations`` (default [`reference_data_dir`][]);
    empty when the data are absent."""
    root = Path(folder) if folder is not None else reference_data_dir()
    runs: dict[str, np.ndarray] = {}
    if root is None:
        return runs
    for tag in ("run-a", "run-b"):
        f = root / "lattice-correlations" / f"{tag}.npy"
        if f.is_file():
            runs[tag] = require_real("correlations", np.load(f, allow_pickle=False), f)
    return runs


def load_authors_npz(path: str | os.PathLike, embodied_agent: bool | None = None,
                     dtype: torch.dtype = torch.float64, n_sensors: int = 4,
                     n_motors: int = 2) -> AuthorsModel:
    """Load an authors' ``.npz`` (isolated network or embodied agent) as [`AuthorsModel`][].

    ``embodied_agent`` None means: an agent when the file has ``c_reference``, else an
    isolated, fully connected network. An agent has ``n_sensors`` sensor units first and
    ``n_motors`` motor units last (the authors' agents: 4 and 2, the registered bodies'
    counts), so N_h = N - n_sensors - n_motors.
    """
    path = Path(path)
    data = load_npz(path, required=("h", "J"), real=("h", "J", "m_target", "c_reference"))
    h, J = data["h"], data["J"]
    if h.ndim != 1 or J.shape != (h.shape[0], h.shape[0]):
        raise FileFormatError(f"{path}: h must be (N,) and J (N, N); got {h.shape}, {J.shape}")
    if not (np.isfinite(h).all() and np.isfinite(J).all()):
        raise FileFormatError(f"{path}: h or J contains NaN or inf")
    n = h.shape[0]
    is_agent = ("c_reference" in data) if embodied_agent is None else embodied_agent
    n_io = n_sensors + n_motors
    if is_agent and n < n_io + 1:  # checked first: embodied() refuses N_h < 1 less clearly
        raise FileFormatError(f"{path}: an agent needs N >= {n_io + 1} units, got {n}")
    topo: Topology = (embodied(n - n_io, n_sensors, n_motors) if is_agent
                      else fully_connected(n))
    try:
        params = IsingParams.from_upper_triangular(torch.as_tensor(h, dtype=dtype),
                                                   torch.as_tensor(J, dtype=dtype), topo)
    except ValueError as exc:
        raise FileFormatError(f"{path}: {exc}") from exc
    m_t = torch.as_tensor(data["m_target"], dtype=dtype) if "m_target" in data else None
    c_ref = torch.as_tensor(data["c_reference"], dtype=dtype) if "c_reference" in data else None
    if c_ref is not None and c_ref.shape != (n, n - 1):
        raise FileFormatError(f"{path}: c_reference must be ({n}, {n - 1}), got "
                              f"{tuple(c_ref.shape)}")
    return AuthorsModel(params, _name_of(path), m_t, c_ref)


def _name_of(path: Path) -> str:
    parent = path.parent.name
    stem = path.stem
    return f"{parent}/{stem}" if re.match(r"^(n|nh)\d+", stem) else stem
