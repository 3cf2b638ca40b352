"""The reference distribution P(c) of critical-lattice correlations
([protocol: reference correlations][reference-correlations], paper Fig. 1).

``ReferenceCorrelations`` holds the M correlations of a lattice (the shipped default: the
connected correlations C_ij of all 79,800 pairs of the 20 x 20 critical lattice) and draws each
unit's sorted reference values for critical learning
([protocol: critical learning][critical-learning], step 1).

Connected or raw. The critical rule matches a network's *raw* correlations <s_i s_j> to the
references with target means m* = 0 ([protocol: critical learning][critical-learning]). Connected
correlations C_ij = <s_i s_j> - <s_i><s_j> of a source whose sites are not magnetised (the critical
and disordered lattice, <s_i> ~ 0) are its raw ones, so either kind works there. A magnetised source
(the lattice at beta > 1 stuck in one phase, |<s_i>| ~ 1) has connected correlations near 0 while
its raw ones are near m^2: a network given the connected values learns J -> 0. ``kind`` says which a
distribution holds; [`ReferenceCorrelations.from_lattice`][] warns when it is asked for
connected correlations of a magnetised lattice and ``correlations="raw"`` gives the raw ones.
"""

from __future__ import annotations

import os
from importlib import resources
from typing import Any

import numpy as np
import torch

from torch_ising._utils.io import (
    FileFormatError,
    check_input_file,
    load_npz,
    require_real,
    settings_of,
)
import warnings
from torch_ising.lattice.correlations import simulate

__all__ = ["ReferenceCorrelations", "DEFAULT_DATA_FILE"]

DEFAULT_DATA_FILE = "lattice_L20_critical.npz"
"""Package data file (in ``torch_ising/data``) behind [`ReferenceCorrelations.default`][]."""


def _validated(values: Any) -> np.ndarray:
    if isinstance(values, torch.Tensor):
        values = values.detach().cpu().numpy()
    arr = np.asarray(values)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating)
                                   or np.issubdtype(arr.dtype, np.integer)):
        raise TypeError(f"values must be a numeric array, got dtype {arr.dtype}")
    if arr.ndim != 1:
        raise ValueError(f"values must be one-dimensional (M,), got shape {arr.shape}")
    if arr.size < 2:
        raise ValueError(f"values must hold at least 2 correlations, got {arr.size}")
    arr = arr.astype(np.float64)
    if not np.isfinite(arr).all():
        raise ValueError(f"values contain {int((~np.isfinite(arr)).sum())} NaN/inf entries")
    if arr.min() < -1.0 or arr.max() > 1.0:
        raise ValueError(f"correlations must lie in [-1, 1], got range "
                         f"[{arr.min():.6g}, {arr.max():.6g}]")
    return arr


#: magnetisation above which connected correlations are no longer the raw ones the rule matches
MAGNETISED = 0.2


class ReferenceCorrelations:
    """The reference distribution P(c): ``values`` (M,) float64 in [-1, 1].

    ``settings`` records how the values were made (empty when unknown); ``kind`` is
    ``"connected"`` (C_ij, the lattice files' and the shipped default's) or ``"raw"``
    (<s_i s_j>); see the module docstring for which one the critical rule can match.
    """

    KINDS = ("connected", "raw")

    def __init__(self, values: Any, settings: dict[str, Any] | None = None,
                 kind: str = "connected") -> None:
        if kind not in self.KINDS:
            raise ValueError(f"kind must be one of {self.KINDS}, got {kind!r}")
        self.values: np.ndarray = _validated(values)
        self.values.setflags(write=False)
        self.settings: dict[str, Any] = dict(settings or {})
        self.kind = kind

    def __len__(self) -> int:
        return int(self.values.size)

    def __repr__(self) -> str:
        return (f"ReferenceCorrelations(M={len(self)}, {self.kind}, "
                f"median={np.median(self.values):.4f}, "
                f"range=[{self.values.min():.4f}, {self.values.max():.4f}])")

    # --- constructors ---------------------------------------------------------------------
    @classmethod
    def from_array(cls, values: Any, kind: str = "connected") -> ReferenceCorrelations:
        """From any 1-D numeric array or tensor (M,), M >= 2, values in [-1, 1]; ``kind``:
        "connected" or "raw" correlations."""
        return cls(values, kind=kind)

    @classmethod
    def from_file(cls, path: str | os.PathLike, flag: str | None = None
                  ) -> ReferenceCorrelations:
        """From our ``.npz`` (key ``correlations``, settings kept) or a plain ``.npy`` array.

        Errors are ``FileFormatError`` naming the file, and ``flag`` (the option that
        gave it, e.g. ``"--reference"``) when given."""
        try:
            return cls._from_file(path)
        except FileFormatError as exc:
            if flag is None:
                raise
            raise FileFormatError(f"{flag}: {exc}") from None

    @classmethod
    def _from_file(cls, path: str | os.PathLike) -> ReferenceCorrelations:
        path = check_input_file(path, ".npz or .npy file of correlations")
        if path.suffix == ".npy":
            try:
                arr = np.load(path, allow_pickle=False)
            except (ValueError, OSError, EOFError) as exc:
                raise FileFormatError(f"{path}: not a plain .npy array ({exc})") from exc
            if not isinstance(arr, np.ndarray):      # an .npz archive named .npy
                arr.close()
                raise FileFormatError(f"{path}: a .npz archive, not a plain .npy array; "
                                      f"name it .npz")
            values, settings = require_real("the array", arr, path), {"source": str(path)}
        else:
            data = load_npz(path, required=("correlations",), real=("correlations",))
            values, settings = data["correlations"], settings_of(data)
        try:
            return cls(values, settings=settings)
        except (ValueError, TypeError) as exc:   # NaN, out of [-1, 1], ...: name the file
            raise FileFormatError(f"{path}: {exc}") from None

    @classmethod
    def default(cls) -> ReferenceCorrelations:
        """The shipped distribution: 20 x 20 periodic lattice at beta_c, 10^6 sweeps
        ([protocol: reference correlations][reference-correlations])."""
        ref = resources.files("torch_ising").joinpath("data").joinpath(DEFAULT_DATA_FILE)
        with resources.as_file(ref) as path:
            return cls.from_file(path)

    @classmethod
    def from_lattice(cls, size: int = 20, sweeps: int = 10 ** 6, warmup: int = 10 ** 5,
                     replicas: int = 1, seed: int = 0, beta: float = 1.0,
                     coupling: float | None = None, sampler: str = "auto",
                     device: torch.device | str | None = None,
                     progress: bool = False,
                     correlations: str = "connected") -> ReferenceCorrelations:
        """Simulate the L x L lattice at ``beta`` and keep its L^2 (L^2 - 1) / 2 correlations.

        Same protocol as ``torch-ising lattice-correlations`` (see that command); beta = 1 is
        the critical point for the default coupling, beta > 1 the ordered phase.
        ``correlations``: "connected" (C_ij, what the command writes) or "raw" (<s_i s_j>).
        Connected correlations of a magnetised lattice (mean |<s_i>| > 0.2, e.g. beta = 1.5)
        warn: the critical rule matches raw correlations with target means 0, so a network
        learning them goes to J = 0 (see the module docstring); use ``correlations="raw"``.
        """


        if correlations not in cls.KINDS:
            raise ValueError(f"correlations must be one of {cls.KINDS}, got {correlations!r}")
        arrays, settings = simulate(size=size, sweeps=sweeps, warmup=warmup, replicas=replicas,
                                    seed=seed, beta=beta, coupling=coupling, sampler=sampler,
                                    device=device, quiet=not progress, raw=True)
        magnetisation = float(np.abs(arrays["site_magnetization"]).mean())
        settings["mean_abs_site_magnetization"] = round(magnetisation, 6)
        if correlations == "connected" and magnetisation > MAGNETISED:
            warnings.warn(
                f"the lattice at beta = {beta:g} is magnetised (mean |<s_i>| = "
                f"{magnetisation:.3f}): its connected correlations (median "
                f"{np.median(arrays['correlations']):.3f}) are below its raw <s_i s_j> "
                f"(median {np.median(arrays['raw_correlations']):.3f}), which is what the "
                f"critical rule matches with target means 0; a network learning connected "
                f"values near 0 goes to J = 0. Use correlations='raw' for the raw ones",
                UserWarning, stacklevel=2)
        key = "correlations" if correlations == "connected" else "raw_correlations"
        return cls(arrays[key], settings=settings, kind=correlations)

    # --- sampling -------------------------------------------------------------------------
    def sample_sorted(self, n_networks: int, n_units: int, generator: torch.Generator,
                      dtype: torch.dtype = torch.float64,
                      device: torch.device | str | None = None) -> torch.Tensor:
        """Each unit's reference values: shape (n_networks, n_units, n_units - 1).

        Every unit of every network gets n_units - 1 values drawn with replacement from P(c),
        sorted in decreasing order along the last axis
        ([protocol: critical learning][critical-learning], step 1). ``device`` defaults to the
        generator's device.
        """
        for name, value, low in (("n_networks", n_networks, 1), ("n_units", n_units, 2)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f"{name} must be an int, got {type(value).__name__}")
            if value < low:
                raise ValueError(f"{name} must be >= {low}, got {value}")
        if not isinstance(generator, torch.Generator):
            raise TypeError(f"generator must be a torch.Generator, got {type(generator).__name__}")
        if dtype not in (torch.float32, torch.float64):
            raise TypeError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        device = generator.device if device is None else torch.device(device)
        pool = torch.from_numpy(self.values.copy()).to(device=device, dtype=dtype)
        idx = torch.randint(0, pool.numel(), (n_networks, n_units, n_units - 1),
                            generator=generator, device=generator.device).to(device)
        return torch.sort(pool[idx], dim=-1, descending=True).values

    def median(self) -> float:
        """Median of P(c)."""
        return float(np.median(self.values))

