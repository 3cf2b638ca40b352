"""Exact enumeration of small Ising models: the oracle every sampler is checked against.

All 2^n states of the free units are enumerated (n <= ``max_units``, default 20), batched
over models and betas. State index convention: in [`all_states`][], unit 0 is the most
significant bit and bit value 1 means spin +1.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torch_ising.model.energy import check_field
from torch_ising.model.params import IsingParams
from torch_ising._utils.validation import check_beta, check_clamped, check_spins

__all__ = ["all_states", "exact_statistics", "ExactStatistics", "MAX_EXACT_UNITS"]

MAX_EXACT_UNITS = 20


def all_states(n_units: int, dtype: torch.dtype = torch.float64,
               device: torch.device | str | None = None) -> torch.Tensor:
    """Every state of ``n_units`` spins, (2^n, n), in binary order (unit 0 = most significant)."""
    codes = torch.arange(2 ** n_units, device=device)
    shifts = torch.arange(n_units - 1, -1, -1, device=device)
    bits = (codes.unsqueeze(1) >> shifts) & 1
    return (2 * bits - 1).to(dtype)


@dataclass(frozen=True)
class ExactStatistics:
    """Exact equilibrium quantities of B models (float64).

    Attributes:
        log_partition: (B,) log Z(beta).
        means: (B, N) <s_i>.
        correlations: (B, N, N) raw <s_i s_j>.
        energy_mean: (B,) <E> (the energy includes the external input, if any).
        energy_var: (B,) Var E.
        entropy: (B,) Shannon entropy of the free units, nats.
        heat_capacity: (B,) beta^2 Var E.
        probabilities: (B, 2^n_free) or None; order of [`all_states`][] over the free units.
    """

    log_partition: torch.Tensor
    means: torch.Tensor
    correlations: torch.Tensor
    energy_mean: torch.Tensor
    energy_var: torch.Tensor
    entropy: torch.Tensor
    heat_capacity: torch.Tensor
    probabilities: torch.Tensor | None = None

    @property
    def connected_correlations(self) -> torch.Tensor:
        """(B, N, N) <s_i s_j> - <s_i><s_j>."""
        m = self.means
        return self.correlations - m.unsqueeze(2) * m.unsqueeze(1)


def exact_statistics(params: IsingParams, beta: torch.Tensor | float = 1.0, *,
                     field: torch.Tensor | None = None, clamped: torch.Tensor | None = None,
                     clamped_state: torch.Tensor | None = None,
                     return_probabilities: bool = False,
                     max_units: int = MAX_EXACT_UNITS) -> ExactStatistics:
    """Exact statistics of P(s) proportional to exp(-beta E(s)) for each of B models.

    Args:
        params: B models of N units.
        beta: scalar or (B,) inverse temperatures > 0 (repeat the params to sweep betas).
        field: optional external input I (B, N), part of the energy.
        clamped: optional (N,) bool; clamped units are fixed at ``clamped_state`` and only the
            others are enumerated (the conditional distribution the sampler's clamping targets).
        clamped_state: (B, N) spins giving the clamped units' values (other entries ignored).
        return_probabilities: include the (B, 2^n_free) probability table.
        max_units: refuse to enumerate more free units than this.
    """
    b, n = params.batch_size, params.n_units
    beta = check_beta(beta, b, params.h).to(torch.float64)
    check_field(field, params)
    clamped = check_clamped(clamped, n, params.device)
    free = torch.ones(n, dtype=torch.bool, device=params.device) if clamped is None else ~clamped
    n_free = int(free.sum())
    if n_free > max_units:
        raise ValueError(f"exact enumeration of {n_free} free units needs 2^{n_free} states; "
                         f"the limit is max_units={max_units}")
    if clamped is not None and bool(clamped.any()):
        if clamped_state is None:
            raise ValueError("clamped units need clamped_state (B, N) giving their values")
        check_spins("clamped_state", clamped_state, b, n, params.h)
    h = params.h.to(torch.float64)
    if field is not None:
        h = h + field.to(torch.float64)
    J = params.J.to(torch.float64)
    free_states = all_states(n_free, device=params.device)            # (S, n_free)
    free_idx = free.nonzero().squeeze(1)
    out: dict[str, list[torch.Tensor]] = {k: [] for k in
                                          ("logz", "m", "c", "e", "v", "H", "p")}
    for k in range(b):
        states = torch.empty(free_states.shape[0], n, dtype=torch.float64, device=params.device)
        if clamped is not None and clamped_state is not None:
            states[:] = clamped_state[k].to(torch.float64)
        states[:, free_idx] = free_states
        E = -(states @ h[k]) - 0.5 * ((states @ J[k]) * states).sum(1)  # (S,)
        logw = -beta[k] * E
        logz = torch.logsumexp(logw, 0)
        p = torch.exp(logw - logz)
        e_mean = (p * E).sum()
        out["logz"].append(logz)
        out["m"].append(p @ states)
        out["c"].append((states * p.unsqueeze(1)).T @ states)
        out["e"].append(e_mean)
        out["v"].append((p * (E - e_mean) ** 2).sum())
        out["H"].append(-(p * torch.log(p.clamp_min(1e-300))).sum())
        if return_probabilities:
            out["p"].append(p)
    var = torch.stack(out["v"])
    return ExactStatistics(
        log_partition=torch.stack(out["logz"]), means=torch.stack(out["m"]),
        correlations=torch.stack(out["c"]), energy_mean=torch.stack(out["e"]),
        energy_var=var, entropy=torch.stack(out["H"]), heat_capacity=beta ** 2 * var,
        probabilities=torch.stack(out["p"]) if return_probabilities else None)
