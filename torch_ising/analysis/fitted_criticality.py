"""Criticality of Boltzmann machines fitted to data: heat capacity C(beta), entropy, Zipf.

A model fitted at beta = 1 is examined at other temperatures, P_beta(x) proportional to
exp(-beta E(x)), as maximum-entropy models of neural data were (Tkacik et al., PNAS 2015;
Mastromatteo & Marsili, J. Stat. Mech. 2011): C(beta) = beta^2 Var_beta(E). A peak near
beta = 1 says the fitted model sits near a critical point. The energy constant between the
{0,1} and +-1 forms cancels from C, so RBM and Ising numbers compare directly.

- RBM, exact ([`rbm_heat_capacity_exact`][], smaller layer <= 20 units): enumerate that
  layer x; the other layer y is independent given x, y_j ~ Bernoulli(p_j), p_j =
  sigmoid(beta c_j), c = bias_y + x W, so E[E | x] = -bias_x . x - sum_j p_j c_j and
  Var[E | x] = sum_j c_j^2 p_j (1 - p_j); total variance over P_beta(x) proportional to
  exp(beta bias_x . x + sum_j softplus(beta c_j)).
- RBM, sampled ([`rbm_heat_capacity_sampled`][]): block-Gibbs chains at every beta at once,
  optionally exchanging replicas between neighbouring betas
  ([`replica_exchange`][torch_ising.sampler.rules.tempering.replica_exchange]), energies of the
  joint state.
- Fully visible ([`ising_heat_capacity`][]): exact enumeration (N <= 20), else the sampler
  core ([`run`][torch_ising.sampler.core.run]), sweeps alternating with replica exchange, or
  one run with [`EnergyMoments`][torch_ising.sampler.recorders.EnergyMoments].
- [`visible_state_counts`][]: the histogram of sampled states for
  [`torch_ising.analysis.entropy`][] and [`torch_ising.analysis.zipf`][].
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch.nn import functional as F

from torch_ising.sampler.histograms import CountTable, pack_states, state_counts
from torch_ising.analysis.likelihood import binary_states
from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.machines.rbm import (RBM, bernoulli, check_generator_for,
                                      check_positive_int)
from torch_ising.model.energy import energy as ising_energy
from torch_ising.model.exact import MAX_EXACT_UNITS, exact_statistics
from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.recorders import EnergyMoments, Recording
from torch_ising.sampler.rules.tempering import replica_exchange

__all__ = ["HeatCapacity", "rbm_heat_capacity_exact", "rbm_heat_capacity_sampled",
           "ising_heat_capacity", "visible_state_counts", "peak"]


class HeatCapacity(NamedTuple):
    """betas (K,), heat_capacity (K,) C = beta^2 Var E, stderr (K,) (0 when exact), numpy."""

    betas: np.ndarray
    heat_capacity: np.ndarray
    stderr: np.ndarray

    def peak(self) -> tuple[float, float]:
        """(beta at the largest C, that C) on the grid."""
        return peak(self.betas, self.heat_capacity)


def peak(betas: np.ndarray, heat_capacity: np.ndarray) -> tuple[float, float]:
    """(beta, C) of the largest heat capacity on the grid."""
    i = int(np.argmax(heat_capacity))
    return float(betas[i]), float(heat_capacity[i])


def _betas(betas: object) -> torch.Tensor:
    b = torch.as_tensor(np.asarray(betas, dtype=np.float64))
    if b.ndim != 1 or b.numel() < 1 or not bool(torch.isfinite(b).all()) \
            or bool((b <= 0).any()):
        raise ValueError("betas must be a 1-D array of positive finite numbers")
    return b


@torch.no_grad()
def rbm_heat_capacity_exact(rbm: RBM, betas: object) -> HeatCapacity:
    """Exact C(beta) of the joint (v, h) energy for each of ``betas`` (K,), float64."""
    if not isinstance(rbm, RBM):
        raise TypeError(f"rbm must be an RBM, got {type(rbm).__name__}")
    b_all = _betas(betas)
    w = rbm.weight.detach().double().cpu()
    bx, by = rbm.visible_bias.detach().double().cpu(), rbm.hidden_bias.detach().double().cpu()
    if rbm.n_visible > rbm.n_hidden:
        w, bx, by = w.t(), by, bx
    if w.shape[0] > MAX_EXACT_UNITS:
        raise ValueError(f"exact C enumerates 2^{w.shape[0]} states of the smaller layer; the "
                         f"limit is {MAX_EXACT_UNITS} units (use rbm_heat_capacity_sampled)")
    x = binary_states(w.shape[0], torch.float64, w.device)
    c = x @ w + by                                                          # (S, n_y)
    ex = x @ bx
    out = []
    for beta in b_all.tolist():
        p = torch.sigmoid(beta * c)
        mean_e = -ex - (p * c).sum(1)
        var_e = (c * c * p * (1 - p)).sum(1)
        weight = torch.softmax(beta * ex + F.softplus(beta * c).sum(1), 0)
        e1 = (weight * mean_e).sum()
        e2 = (weight * (var_e + mean_e ** 2)).sum()
        out.append(beta * beta * float(e2 - e1 * e1))
    return HeatCapacity(b_all.numpy(), np.asarray(out), np.zeros(len(out)))


@torch.no_grad()
def rbm_heat_capacity_sampled(rbm: RBM, betas: object, *, n_chains: int = 32,
                              n_sweeps: int = 2000, warmup: int = 500, exchange: bool = True,
                              generator: torch.Generator | None = None) -> HeatCapacity:
    """C(beta) from block-Gibbs chains: ``n_chains`` at each beta, ``warmup`` unrecorded and
    ``n_sweeps`` recorded sweeps (each v | h then h | v, then a replica-exchange round when
    ``exchange``; betas are sorted for it). C is beta^2 times the variance of the joint
    energy pooled over chains and sweeps; stderr = sd over the chains of their own
    beta^2 Var E / sqrt(n_chains) (chains are independent, so this covers autocorrelation)."""
    if not isinstance(rbm, RBM):
        raise TypeError(f"rbm must be an RBM, got {type(rbm).__name__}")
    check_positive_int("n_chains", n_chains, minimum=2)
    check_positive_int("n_sweeps", n_sweeps, minimum=2)
    check_positive_int("warmup", warmup, minimum=0)
    g = check_generator_for(generator, rbm.weight)
    b_sorted, order = torch.sort(_betas(betas), descending=True)
    k = b_sorted.numel()
    dtype, dev = rbm.dtype, rbm.device
    beta = b_sorted.to(dtype=dtype, device=dev)
    beta3 = beta.view(k, 1, 1)
    w, a, b = rbm.weight.detach(), rbm.visible_bias.detach(), rbm.hidden_bias.detach()
    v = bernoulli(torch.full((k, n_chains, rbm.n_visible), 0.5, dtype=dtype,
                                   device=dev), generator=g)
    h = bernoulli(torch.full((k, n_chains, rbm.n_hidden), 0.5, dtype=dtype,
                                   device=dev), generator=g)
    s1 = torch.zeros(k, n_chains, dtype=torch.float64, device=dev)
    s2 = torch.zeros_like(s1)
    shift = None
    for sweep in range(warmup + n_sweeps):
        v = bernoulli(torch.sigmoid(beta3 * (torch.matmul(h, w.t()) + a)), generator=g)
        h = bernoulli(torch.sigmoid(beta3 * (torch.matmul(v, w) + b)), generator=g)
        e = -(v @ a) - (h @ b) - (torch.matmul(v, w) * h).sum(2)
        if exchange and k > 1:
            joint, _ = replica_exchange(torch.cat([v, h], 2), e, beta, g)
            v, h = joint[:, :, :rbm.n_visible], joint[:, :, rbm.n_visible:]
            e = -(v @ a) - (h @ b) - (torch.matmul(v, w) * h).sum(2)
        if sweep >= warmup:
            e = e.double()
            if shift is None:  # shifted sums: no cancellation in the variance
                shift = e.mean(1, keepdim=True)
            d = e - shift
            s1 += d
            s2 += d * d
    m1, m2 = s1 / n_sweeps, s2 / n_sweeps
    pooled = m2.mean(1) - m1.mean(1) ** 2
    b64 = b_sorted.to(torch.float64)
    c = (b64 ** 2 * pooled.cpu())
    per_chain = (b64 ** 2).unsqueeze(1) * (m2 - m1 ** 2).cpu()
    err = per_chain.std(1, correction=1) / math.sqrt(n_chains)
    inverse = torch.argsort(order)
    return HeatCapacity(b_sorted[inverse].numpy(), c[inverse].numpy(), err[inverse].numpy())


def ising_heat_capacity(model: BoltzmannMachine, betas: object, *, n_chains: int = 16,
                        n_sweeps: int = 2000, warmup: int = 500, exchange: bool = True,
                        generator: torch.Generator | None = None,
                        backend: str = "auto", exact: bool | None = None) -> HeatCapacity:
    """C(beta) of a fully visible model (B = 1): exact for N <= 20 (or as ``exact`` says),
    else ``n_chains`` chains per beta through the sampler core, ``warmup`` unrecorded and
    ``n_sweeps`` recorded sweeps.

    ``exchange`` (default): after every sweep a replica-exchange round between neighbouring
    betas (sorted for it), so chains at low temperature, which on their own stay in the
    basin they fell into (their pooled variance would then count the differences between
    basins), are fed states from the hot end; the energy moments are summed here. Without
    it, one [`run`][torch_ising.sampler.core.run] with
    [`EnergyMoments`][torch_ising.sampler.recorders.EnergyMoments] records them. stderr: sd over the
    chains (beta slots) of their own beta^2 Var E / sqrt(n_chains).
    """
    if not isinstance(model, BoltzmannMachine) or model.batch_size != 1:
        raise TypeError("model must be a BoltzmannMachine holding one network")
    b_all = _betas(betas)
    k = b_all.numel()
    params = model.params()
    if exact is None:
        exact = model.n_units <= MAX_EXACT_UNITS
    if exact:
        c = exact_statistics(params.repeat(k), b_all.to(params.dtype)).heat_capacity
        return HeatCapacity(b_all.numpy(), c.cpu().numpy(), np.zeros(k))
    check_positive_int("n_chains", n_chains, minimum=2)
    check_positive_int("n_sweeps", n_sweeps, minimum=2)
    check_positive_int("warmup", warmup, minimum=0)
    if generator is None:  # the sampler core needs an explicit generator: one from torch's
        seed = int(torch.randint(0, 2 ** 62, (1,)))
        generator = torch.Generator(device=params.device).manual_seed(seed)
    b_sorted, order = torch.sort(b_all, descending=True)
    reps = params.repeat(k * n_chains)
    beta = b_sorted.to(params.dtype).repeat_interleave(n_chains).to(params.device)
    if exchange and k > 1:
        mean, var = _exchanged_energy_moments(reps, beta, b_sorted, k, n_chains, n_sweeps,
                                              warmup, generator, backend)
    else:
        recording = Recording.of([EnergyMoments()], reps.batch_size, reps.n_units,
                                 params.device)
        run(Chains.start(reps, generator), reps, beta, n_sweeps, warmup=warmup,
            recording=recording, backend=backend)
        stats = recording.statistics
        mean = stats.energy_mean.reshape(k, n_chains).cpu().to(torch.float64)
        var = stats.energy_var.reshape(k, n_chains).cpu().to(torch.float64)
    pooled = (var + mean ** 2).mean(1) - mean.mean(1) ** 2
    b64 = b_sorted.to(torch.float64)
    c = b64 ** 2 * pooled
    err = ((b64 ** 2).unsqueeze(1) * var).std(1, correction=1) / math.sqrt(n_chains)
    inverse = torch.argsort(order)
    return HeatCapacity(b_all.numpy(), c[inverse].numpy(), err[inverse].numpy())


def _exchanged_energy_moments(reps, beta, b_sorted, k, n_chains, n_sweeps, warmup,
                              generator, backend) -> tuple[torch.Tensor, torch.Tensor]:
    """Per beta slot and chain, (mean E, Var E) (k, n_chains) float64 over the recorded
    sweeps of single-sweep runs alternating with replica exchange."""
    n = reps.n_units
    ladder = b_sorted.to(reps.dtype).to(reps.device)
    chains = Chains.start(reps, generator)
    s1 = torch.zeros(k, n_chains, dtype=torch.float64, device=reps.device)
    s2 = torch.zeros_like(s1)
    shift = None
    for sweep in range(warmup + n_sweeps):
        chains = run(chains, reps, beta, 1, backend=backend)
        e = ising_energy(chains.spins, reps).reshape(k, n_chains)
        states, _ = replica_exchange(chains.spins.reshape(k, n_chains, n), e, ladder,
                                     generator)
        chains = Chains(states.reshape(k * n_chains, n), generator)
        if sweep >= warmup:
            e = ising_energy(chains.spins, reps).reshape(k, n_chains).to(torch.float64)
            if shift is None:  # shifted sums: no cancellation in the variance
                shift = e.mean(1, keepdim=True)
            d = e - shift
            s1 += d
            s2 += d * d
    m1, m2 = s1 / n_sweeps, s2 / n_sweeps
    return (m1 + shift).cpu(), (m2 - m1 ** 2).cpu()


def visible_state_counts(samples: torch.Tensor) -> CountTable:
    """Histogram of {0,1} states (T, N) (e.g. visible samples of a model) as one chain's
    [`CountTable`][torch_ising.sampler.histograms.CountTable]: pass ``.counts[0]`` to
    [`torch_ising.analysis.zipf.zipf_deviation`][] or the entropy estimators."""
    if not isinstance(samples, torch.Tensor) or samples.ndim != 2:
        raise ValueError(f"samples must have shape (T, N), got "
                         f"{tuple(getattr(samples, 'shape', ()))}")
    return state_counts(pack_states(2 * samples.unsqueeze(0) - 1))
