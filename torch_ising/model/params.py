"""Batched Ising parameters: fields h (B, N) and symmetric couplings J (B, N, N).

Energy convention (paper and [protocol: Glauber dynamics][glauber-dynamics]): E(s) = -sum_i h_i s_i
- sum_{i<j} J_ij s_i s_j, with J stored symmetric (J_ij = J_ji, J_ii = 0). The authors store J
upper-triangular; see [`IsingParams.from_upper_triangular`][] and
[`IsingParams.to_upper_triangular`][].
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torch_ising.model.topology import Topology, fully_connected
from torch_ising._utils.validation import check_float_tensor, check_shape

__all__ = ["IsingParams"]


def _tolerance(dtype: torch.dtype) -> float:
    return 1e-12 if dtype == torch.float64 else 1e-5


@dataclass(frozen=True)
class IsingParams:
    """Fields and couplings of B Ising models over one topology of N units.

    Attributes:
        h: (B, N) fields.
        J: (B, N, N) couplings: symmetric, zero diagonal, zero outside ``topology.coupling_mask``.
        topology: the shared [`Topology`][torch_ising.model.topology.Topology].

    Construction checks every invariant (shape, dtype, finiteness, symmetry, diagonal, mask,
    fields of non-learnable units) and raises an error naming the violated one. Round-off
    asymmetry below 1e-12 (float64) / 1e-5 (float32) relative is repaired by symmetrising
    (except for a J that requires grad, which stays the caller's tensor).
    """

    h: torch.Tensor
    J: torch.Tensor
    topology: Topology

    def __post_init__(self) -> None:
        # The checks read values only: under no_grad, parameters that require grad (an
        # nn.Parameter of torch_ising.machines.boltzmann_machine.BoltzmannMachine) are neither
        # warned about nor tracked.
        with torch.no_grad():
            self._check()

    def _check(self) -> None:
        h = check_float_tensor("h", self.h.detach(), ndim=2)
        J = check_float_tensor("J", self.J.detach(), ndim=3)
        b, n = h.shape
        if n != self.topology.n_units:
            raise ValueError(f"h has {n} units but the topology has {self.topology.n_units}")
        check_shape("J", J, (b, n, n))
        if J.dtype != h.dtype:
            raise TypeError(f"h is {h.dtype} but J is {J.dtype}; use one dtype")
        if J.device != h.device:
            raise ValueError(f"h is on {h.device} but J is on {J.device}")
        scale = max(1.0, float(J.abs().max())) if J.numel() else 1.0
        tol = _tolerance(J.dtype) * scale
        asym = float((J - J.transpose(1, 2)).abs().max()) if J.numel() else 0.0
        if asym > tol:
            raise ValueError(f"J must be symmetric (max |J - J^T| = {asym:.3g})")
        if J.numel() and float(J.diagonal(dim1=1, dim2=2).abs().max()) > 0:
            raise ValueError("J must be zero on the diagonal (no self-couplings)")
        mask = self.topology.coupling_mask.to(J.device)
        if J.numel() and float(J.masked_fill(mask, 0).abs().max()) > 0:
            raise ValueError("J is nonzero outside the topology's coupling mask")
        fmask = self.topology.field_mask.to(h.device)
        if h.numel() and float(h.masked_fill(fmask, 0).abs().max()) > 0:
            raise ValueError("h is nonzero on units whose field is fixed at 0 (field_mask False)")
        if asym > 0 and not self.J.requires_grad:
            object.__setattr__(self, "J", 0.5 * (J + J.transpose(1, 2)))
        # A J that requires grad is kept as given (the caller's leaf): its round-off
        # asymmetry, below the tolerance, changes no sampled or exact quantity measurably.

    # ----- shape and conversion -------------------------------------------------------
    @property
    def batch_size(self) -> int:
        return int(self.h.shape[0])

    @property
    def n_units(self) -> int:
        return int(self.h.shape[1])

    @property
    def dtype(self) -> torch.dtype:
        return self.h.dtype

    @property
    def device(self) -> torch.device:
        return self.h.device

    def to(self, device: torch.device | str | None = None,
           dtype: torch.dtype | None = None) -> IsingParams:
        """A copy on another device and/or dtype."""
        return IsingParams(self.h.to(device=device, dtype=dtype),
                           self.J.to(device=device, dtype=dtype), self.topology)

    def repeat(self, times: int) -> IsingParams:
        """Each model repeated ``times`` times, consecutively: (B,...) -> (B*times, ...).

        Used to run one model at many betas or replicas: model b sits at rows
        b*times .. b*times+times-1.
        """
        return IsingParams(self.h.repeat_interleave(times, 0),
                           self.J.repeat_interleave(times, 0), self.topology)

    def select(self, index: torch.Tensor | slice | list[int]) -> IsingParams:
        """The models at ``index`` along the batch axis."""
        h, J = self.h[index], self.J[index]
        if h.ndim == 1:
            h, J = h[None], J[None]
        return IsingParams(h, J, self.topology)

    @staticmethod
    def concatenate(parts: list[IsingParams]) -> IsingParams:
        """Stack several batches over the same topology."""
        if not parts:
            raise ValueError("concatenate needs at least one IsingParams")
        topo = parts[0].topology
        if any(p.topology is not topo and not torch.equal(p.topology.coupling_mask,
                                                          topo.coupling_mask) for p in parts):
            raise ValueError("all parts must share one topology")
        return IsingParams(torch.cat([p.h for p in parts]), torch.cat([p.J for p in parts]), topo)

    # ----- constructors ---------------------------------------------------------------
    @classmethod
    def zeros(cls, batch_size: int, topology: Topology, dtype: torch.dtype = torch.float64,
              device: torch.device | str | None = None) -> IsingParams:
        """h = J = 0 for ``batch_size`` models (the paper's starting point)."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        n = topology.n_units
        return cls(torch.zeros(batch_size, n, dtype=dtype, device=device),
                   torch.zeros(batch_size, n, n, dtype=dtype, device=device), topology)

    @classmethod
    def random(cls, batch_size: int, topology: Topology, generator: torch.Generator,
               field_scale: float = 1.0, coupling_scale: float = 1.0,
               dtype: torch.dtype = torch.float64) -> IsingParams:
        """h and J uniform in [-scale, scale] on the allowed entries (device of ``generator``)."""
        n = topology.n_units
        dev = generator.device
        h = (2 * torch.rand(batch_size, n, generator=generator, dtype=dtype, device=dev) - 1)
        h = h * field_scale * topology.field_mask.to(dev)
        u = 2 * torch.rand(batch_size, n, n, generator=generator, dtype=dtype, device=dev) - 1
        upper = torch.triu(u, 1) * coupling_scale * topology.coupling_mask.to(dev)
        return cls(h, upper + upper.transpose(1, 2), topology)

    @classmethod
    def from_upper_triangular(cls, h: torch.Tensor, J_upper: torch.Tensor,
                              topology: Topology | None = None) -> IsingParams:
        """From the authors' storage: J[i, j] for i < j (entries on/below the diagonal must be 0).

        Accepts unbatched (N,), (N, N) or batched (B, N), (B, N, N) tensors. Without a
        topology, a fully connected one is assumed.
        """
        h = check_float_tensor("h", torch.as_tensor(h))
        J_upper = check_float_tensor("J_upper", torch.as_tensor(J_upper, dtype=h.dtype))
        if h.ndim == 1:
            h, J_upper = h[None], J_upper[None] if J_upper.ndim == 2 else J_upper
        if J_upper.ndim != 3 or J_upper.shape[-1] != J_upper.shape[-2]:
            raise ValueError(f"J_upper must have shape (N, N) or (B, N, N), got "
                             f"{tuple(J_upper.shape)}")
        lower = torch.tril(J_upper)
        if lower.numel() and float(lower.abs().max()) > 0:
            raise ValueError("J_upper must be strictly upper-triangular (zero on and below "
                             "the diagonal)")
        topology = topology or fully_connected(int(h.shape[-1]))
        return cls(h, J_upper + J_upper.transpose(1, 2), topology)

    def to_upper_triangular(self) -> torch.Tensor:
        """(B, N, N) with J[i, j] for i < j and zeros elsewhere (the authors' storage)."""
        return torch.triu(self.J, 1)
