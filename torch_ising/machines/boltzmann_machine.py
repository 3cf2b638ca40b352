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

import os
from typing import Any

import torch
from torch import nn

from torch_ising._utils.io import FileFormatError, load_npz, save_npz_atomic, settings_of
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
        # Copies, never views: ``Tensor.to`` returns the topology's own tensor when nothing
        # changes, and ``load_state_dict`` copies into buffers in place, which would rewrite
        # a Topology that other models share.
        self.register_buffer("coupling_mask", topology.coupling_mask.to(device).clone())
        self.register_buffer("field_mask", topology.field_mask.to(device).clone())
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

    def extra_repr(self) -> str:
        """What ``print(model)`` shows: N, B, the couplings, the groups, dtype and device."""
        groups = ", ".join(f"{k}: {len(v)}" for k, v in self.topology.groups.items())
        return (f"n_units={self.n_units}, batch_size={self.batch_size}, "
                f"n_couplings={self.topology.n_couplings()}, groups={{{groups}}}, "
                f"dtype={self.field_weight.dtype}, device={self.field_weight.device}")

    def _load_from_state_dict(self, state_dict: Any, prefix: str, local_metadata: Any,
                              strict: bool, missing_keys: list[str],
                              unexpected_keys: list[str], error_msgs: list[str]) -> None:
        # A state_dict made for another topology is refused (its masks would silently change
        # which couplings exist); the masks themselves are never overwritten.
        for name in ("coupling_mask", "field_mask"):
            key = prefix + name
            if key in state_dict:
                theirs, ours = state_dict[key], getattr(self, name)
                if tuple(theirs.shape) != tuple(ours.shape) or not torch.equal(
                        theirs.to(ours.device, torch.bool), ours):
                    raise ValueError(f"load_state_dict: {name} of the state_dict differs "
                                     f"from this model's topology ({self.n_units} units, "
                                     f"{self.topology.n_couplings()} couplings); build the "
                                     f"model on the topology the state_dict was saved with")
        local = dict(state_dict)
        for name in ("coupling_mask", "field_mask"):
            local.pop(prefix + name, None)
        super()._load_from_state_dict(local, prefix, local_metadata, strict, missing_keys,
                                      unexpected_keys, error_msgs)
        for name in ("coupling_mask", "field_mask"):  # checked equal above: not missing
            if prefix + name in missing_keys and prefix + name in state_dict:
                missing_keys.remove(prefix + name)

    # ----- files ------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> None:
        """Write the model with its topology (masks, groups, input units) to ``.npz``,
        atomically, no pickle; [`load`][] reads it back."""
        topo = self.topology
        settings: dict[str, Any] = {
            "kind": "boltzmann-machine", "batch_size": self.batch_size,
            "n_units": self.n_units, "dtype": str(self.field_weight.dtype).removeprefix("torch."),
            "groups": {k: list(v) for k, v in topo.groups.items()},
            "input_units": list(topo.input_units)}
        save_npz_atomic(path, {"field_weight": self.field_weight,
                               "coupling_weight": self.coupling_weight,
                               "coupling_mask": topo.coupling_mask,
                               "field_mask": topo.field_mask}, settings)

    @classmethod
    def load(cls, path: str | os.PathLike, device: torch.device | str | None = None
             ) -> BoltzmannMachine:
        """A model written by [`save`][], on a new [`Topology`][] rebuilt from the file."""
        data = load_npz(path, required=("field_weight", "coupling_weight", "coupling_mask",
                                        "field_mask"),
                        real=("field_weight", "coupling_weight"))
        settings = settings_of(data)
        if settings.get("kind") != "boltzmann-machine":
            raise FileFormatError(f"{path}: not a BoltzmannMachine file "
                                  f"(kind {settings.get('kind')!r})")
        dtype = {"float32": torch.float32, "float64": torch.float64}.get(
            settings.get("dtype", ""))
        if dtype is None:
            raise FileFormatError(f"{path}: unknown dtype {settings.get('dtype')!r}")
        try:
            topology = Topology(torch.as_tensor(data["coupling_mask"]).to(torch.bool),
                                settings.get("groups", {}),
                                torch.as_tensor(data["field_mask"]).to(torch.bool),
                                tuple(settings.get("input_units", ())))
        except (TypeError, ValueError) as exc:
            raise FileFormatError(f"{path}: invalid topology ({exc})") from exc
        b, n = int(settings["batch_size"]), topology.n_units
        fw = torch.as_tensor(data["field_weight"], dtype=dtype)
        cw = torch.as_tensor(data["coupling_weight"], dtype=dtype)
        if tuple(fw.shape) != (b, n) or tuple(cw.shape) != (b, n, n):
            raise FileFormatError(f"{path}: weights of shapes {tuple(fw.shape)}, "
                                  f"{tuple(cw.shape)} do not fit {b} models of {n} units")
        model = cls(topology, b, dtype=dtype, device=device)
        with torch.no_grad():
            model.field_weight.copy_(fw)
            model.coupling_weight.copy_(cw)
        return model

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

    def _check_states(self, states: torch.Tensor, mean_field: bool = False) -> torch.Tensor:
        if not isinstance(states, torch.Tensor) or states.ndim != 3 \
                or states.shape[0] != self.batch_size or states.shape[2] != self.n_units:
            raise ValueError(f"states must have shape ({self.batch_size}, S, {self.n_units}) "
                             f"(S states per model), got "
                             f"{tuple(getattr(states, 'shape', ()))}")
        if mean_field:
            if not bool(((states >= -1) & (states <= 1)).all()):
                raise ValueError("mean-field states (magnetisations) must lie in [-1, 1]")
        elif not bool(((states == 1) | (states == -1)).all()):
            raise ValueError("states must be -1 or +1 (pass mean_field=True for "
                             "magnetisations in [-1, 1])")
        return states.to(self.field_weight.dtype)

    def energy(self, states: torch.Tensor, *, mean_field: bool = False) -> torch.Tensor:
        """E (B, S) of states (B, S, N): -sum_i h_i s_i - sum_{i<j} J_ij s_i s_j.

        ``mean_field``: accept magnetisations m in [-1, 1] (e.g. a mean-field solution); the
        same formula is then the mean energy of independent units with those means (J has a
        zero diagonal, so E[s_i s_j] = m_i m_j for every coupled pair)."""
        s = self._check_states(states, mean_field)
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
        random ones drawn from ``generator``; without one, a generator seeded from torch's
        global generator (so ``torch.manual_seed`` decides, and repeated calls differ).
        """
        if isinstance(replicas, bool) or not isinstance(replicas, int) or replicas < 1:
            raise ValueError(f"replicas must be an int >= 1, got {replicas!r}")
        params = self.params()
        if replicas > 1:
            params = params.repeat(replicas)
        if chains is None:
            if generator is None:
                seed = int(torch.randint(0, 2 ** 62, (1,)))
                generator = torch.Generator(device=params.device).manual_seed(seed)
            chains = Chains.start(params, generator)
        elif isinstance(chains, Chains) and tuple(chains.spins.shape) != (params.batch_size,
                                                                           self.n_units):
            raise ValueError(f"chains.spins has shape {tuple(chains.spins.shape)}, but "
                             f"{self.batch_size} model(s) x replicas={replicas} need "
                             f"({params.batch_size}, {self.n_units}); pass the replicas= the "
                             f"chains were made with")
        return run(chains, params, beta, n_sweeps, warmup=warmup, recording=recording,
                   backend=backend)


def _check_beta(beta: object) -> float:
    if isinstance(beta, bool) or not isinstance(beta, (int, float)) or not beta > 0 \
            or beta == float("inf"):
        raise ValueError(f"beta must be a positive finite number, got {beta!r}")
    return float(beta)
