"""A torch-native Boltzmann machine: fields and masked couplings as ``nn.Parameter``s.

[`BoltzmannMachine`][] holds B models over one [`Topology`][torch_ising.model.topology.Topology] as
a ``torch.nn.Module``: ``field_weight`` (B, N) and ``coupling_weight`` (B, N, N) are parameters,
the topology's masks are buffers, so ``state_dict``, optimisers, ``.to(device)`` and
``requires_grad_`` work as for any module. The model's couplings are the symmetric, masked
projection of the weight, ``J = mask * (W + W^T) / 2`` (zero diagonal), and its fields
``h = field_mask * field_weight``, so every gradient step stays a valid model.

Energy and exact likelihood are differentiable: [`energy`][BoltzmannMachine.energy],
[`log_partition`][BoltzmannMachine.log_partition] and [`log_prob`][BoltzmannMachine.log_prob] (exact
enumeration, N <= 20). Sampling goes through the one sampler core
([`torch_ising.sampler.core.run`][]) under ``no_grad`` on any backend;
[`params`][BoltzmannMachine.params] gives the [`IsingParams`][torch_ising.model.params.IsingParams]
view the rest of the library takes.
"""

from __future__ import annotations

import torch
from torch import nn

from torch_ising.model.exact import MAX_EXACT_UNITS, all_states
from torch_ising.model.params import IsingParams
from torch_ising.sampler.recorders import Recording
from torch_ising.sampler.core import Chains, run
from torch_ising.model.topology import Topology

__all__ = ["BoltzmannMachine"]


class BoltzmannMachine(nn.Module):
    """B Boltzmann machines (Ising models) over one topology.

    Args:
        topology: unit groups and masks (e.g. ``fully_connected(N)``, ``bipartite(...)``).
        batch_size: B independent models.
        dtype: of the parameters.
        device: of the parameters.
        params: optional starting values (an [`IsingParams`][] over ``topology``); zeros
            otherwise (the paper's starting point).
    """

    # buffers, registered in __init__ (declared so type checkers see tensors)
    coupling_mask: torch.Tensor
    field_mask: torch.Tensor

    def __init__(self, topology: Topology, batch_size: int = 1, *,
                 dtype: torch.dtype = torch.float64, device: torch.device | str | None = None,
                 params: IsingParams | None = None) -> None:
        super().__init__()
        if not isinstance(topology, Topology):
            raise TypeError(f"topology must be a Topology, got {type(topology).__name__}")
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an int >= 1, got {batch_size!r}")
        self.topology = topology
        n = topology.n_units
        self.register_buffer("coupling_mask", topology.coupling_mask.to(device))
        self.register_buffer("field_mask", topology.field_mask.to(device))
        if params is None:
            h = torch.zeros(batch_size, n, dtype=dtype, device=device)
            J = torch.zeros(batch_size, n, n, dtype=dtype, device=device)
        else:
            if not isinstance(params, IsingParams):
                raise TypeError(f"params must be IsingParams, got {type(params).__name__}")
            if not torch.equal(params.topology.coupling_mask.cpu(),
                               topology.coupling_mask.cpu()):
                raise ValueError("params were made for another topology (coupling masks "
                                 "differ)")
            h = params.h.detach().to(device=device, dtype=dtype).clone()
            J = params.J.detach().to(device=device, dtype=dtype).clone()
        self.field_weight = nn.Parameter(h)
        self.coupling_weight = nn.Parameter(J)

    @classmethod
    def from_params(cls, params: IsingParams) -> BoltzmannMachine:
        """A module holding a copy of ``params`` (same topology, dtype and device)."""
        return cls(params.topology, params.batch_size, dtype=params.dtype,
                   device=params.device, params=params)

    # ----- the model ------------------------------------------------------------------------
    @property
    def n_units(self) -> int:
        """N."""
        return self.topology.n_units

    @property
    def batch_size(self) -> int:
        """B."""
        return self.field_weight.shape[0]

    def fields(self) -> torch.Tensor:
        """h (B, N): zero where the topology fixes the field."""
        return self.field_weight * self.field_mask

    def couplings(self) -> torch.Tensor:
        """J (B, N, N): symmetric, zero diagonal, zero outside the coupling mask."""
        w = self.coupling_weight
        return 0.5 * (w + w.transpose(1, 2)) * self.coupling_mask

    def params(self) -> IsingParams:
        """The current model as (detached) [`IsingParams`][], for samplers and files."""
        with torch.no_grad():
            return IsingParams(self.fields().detach().clone(),
                               self.couplings().detach().clone(), self.topology)

    def _check_states(self, states: torch.Tensor) -> torch.Tensor:
        if not isinstance(states, torch.Tensor) or states.ndim != 3 \
                or states.shape[0] != self.batch_size or states.shape[2] != self.n_units:
            raise ValueError(f"states must have shape ({self.batch_size}, S, {self.n_units}) "
                             f"(S states per model), got "
                             f"{tuple(getattr(states, 'shape', ()))}")
        if not bool(((states == 1) | (states == -1)).all()):
            raise ValueError("states must be -1 or +1")
        return states.to(self.field_weight.dtype)

    def energy(self, states: torch.Tensor) -> torch.Tensor:
        """E (B, S) of states (B, S, N): -sum_i h_i s_i - sum_{i<j} J_ij s_i s_j."""
        s = self._check_states(states)
        pair = torch.einsum("bsi,bij,bsj->bs", s, self.couplings(), s)
        return -(s * self.fields().unsqueeze(1)).sum(-1) - 0.5 * pair

    def log_partition(self, beta: float = 1.0) -> torch.Tensor:
        """log Z (B,) at ``beta`` by exact enumeration (N <= 20), differentiable."""
        if self.n_units > MAX_EXACT_UNITS:
            raise ValueError(f"exact log Z enumerates 2^N states; N = {self.n_units} exceeds "
                             f"{MAX_EXACT_UNITS}")
        beta = _check_beta(beta)
        states = all_states(self.n_units, self.field_weight.dtype, self.field_weight.device)
        e = self.energy(states.expand(self.batch_size, *states.shape))
        return torch.logsumexp(-beta * e, dim=1)

    def log_prob(self, states: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
        """log P(s) (B, S) of states (B, S, N) at ``beta``, exact (N <= 20), differentiable."""
        beta = _check_beta(beta)
        return -beta * self.energy(states) - self.log_partition(beta).unsqueeze(1)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """The energy of ``states`` (B, S, N) -> (B, S) (what a contrastive loss needs)."""
        return self.energy(states)

    # ----- sampling ---------------------------------------------------------------------------
    def sample(self, n_sweeps: int, *, chains: Chains | None = None,
               generator: torch.Generator | None = None, beta: float | torch.Tensor = 1.0,
               warmup: int = 0, replicas: int = 1, recording: Recording | None = None,
               backend: str = "auto") -> Chains:
        """Advance chains of the current model ``n_sweeps`` sweeps (after ``warmup``) under
        ``no_grad``; returns the new [`Chains`][torch_ising.sampler.core.Chains] (spins (B R, N):
        rows b R .. b R + R - 1 are model b's ``replicas`` R chains).

        ``chains``: persistent chains to continue (persistent contrastive divergence), else
        random ones drawn from ``generator`` (default seed 0 on the model's device).
        """
        if isinstance(replicas, bool) or not isinstance(replicas, int) or replicas < 1:
            raise ValueError(f"replicas must be an int >= 1, got {replicas!r}")
        params = self.params()
        if replicas > 1:
            params = params.repeat(replicas)
        if chains is None:
            if generator is None:
                generator = torch.Generator(device=params.device).manual_seed(0)
            chains = Chains.start(params, generator)
        return run(chains, params, beta, n_sweeps, warmup=warmup, recording=recording,
                   backend=backend)


def _check_beta(beta: object) -> float:
    if isinstance(beta, bool) or not isinstance(beta, (int, float)) or not beta > 0 \
            or beta == float("inf"):
        raise ValueError(f"beta must be a positive finite number, got {beta!r}")
    return float(beta)
