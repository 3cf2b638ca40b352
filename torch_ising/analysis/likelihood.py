"""Scores of Boltzmann machines fitted to data: log Z by annealed importance sampling (AIS),
test log-likelihood, pseudo-log-likelihood, reconstruction error.

**AIS** (Neal 2001; for RBMs Salakhutdinov & Murray 2008). Intermediate distributions
between a base model A (independent visible units with biases a_A, hidden units uniform:
Z_A = 2^n_h prod_i (1 + e^{a_A,i})) and the RBM, over betas 0 = beta_0 < ... < beta_K = 1:

    log f_k(v) = (1 - beta_k) a_A . v + beta_k a . v + sum_j softplus(beta_k (b + v W)_j).

Each of R runs draws v ~ A, then for k = 1..K adds log f_k(v) - log f_{k-1}(v) to its log
weight and (k < K) moves v by one Gibbs step that leaves f_k invariant (h ~ sigmoid(beta_k
(b + v W)), v ~ sigmoid((1 - beta_k) a_A + beta_k (a + W h))). Then E[w] = Z / Z_A and

    log Z_hat = log Z_A + log mean_r exp(log w_r)      (log-mean-exp),
    stderr    = sd_r(w_r) / (sqrt(R) mean_r(w_r))      (delta method: sd of log Z_hat),

computed with the weights scaled by their maximum. Z_hat is unbiased, so log Z_hat
underestimates log Z on average (Jensen): a stochastic lower bound whose gap shrinks with more
betas. The stderr measures the spread of the runs only; a badly annealed run can
underestimate both (tests check the estimate against exact enumeration on small RBMs).
The base biases default to the data's log-odds (the "base-rate" model), which is much closer
to a trained RBM than the uniform distribution.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch.nn import functional as F

from torch_ising.learning.data import check_data
from torch_ising.learning.fully_visible import ising_pseudo_log_likelihood, spins_of
from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.machines.rbm import (RBM, bernoulli, check_generator_for,
                                      check_positive_int)
from torch_ising.model.exact import MAX_EXACT_UNITS

__all__ = ["AISEstimate", "ais_log_partition", "exact_log_partition", "base_rate_biases",
           "LogLikelihood", "log_likelihood", "pseudo_log_likelihood",
           "reconstruction_error", "binary_states"]


class AISEstimate(NamedTuple):
    """log_z: log Z_hat; stderr: its standard error (formula in the module docstring);
    log_weights: (R,) the runs' log importance weights (log Z_A included)."""

    log_z: float
    stderr: float
    log_weights: torch.Tensor


def binary_states(n: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """All 2^n states of n {0,1} units (2^n, n), unit 0 the most significant bit."""
    codes = torch.arange(2 ** n, device=device)
    shifts = torch.arange(n - 1, -1, -1, device=device)
    return ((codes.unsqueeze(1) >> shifts) & 1).to(dtype)


@torch.no_grad()
def exact_log_partition(rbm: RBM, beta: float = 1.0) -> float:
    """log Z(beta) of an RBM by enumerating its smaller layer (<= 20 units) and summing the
    other out analytically (float64)."""
    if not isinstance(rbm, RBM):
        raise TypeError(f"rbm must be an RBM, got {type(rbm).__name__}")
    w = rbm.weight.detach().double()
    a, b = rbm.visible_bias.detach().double(), rbm.hidden_bias.detach().double()
    if rbm.n_visible > rbm.n_hidden:  # enumerate the hidden layer instead
        w, a, b = w.t(), b, a
    n = w.shape[0]
    if n > MAX_EXACT_UNITS:
        raise ValueError(f"exact log Z enumerates 2^{n} states of the smaller layer; the limit "
                         f"is {MAX_EXACT_UNITS} units")
    x = binary_states(n, torch.float64, w.device)
    log_f = beta * (x @ a) + F.softplus(beta * (x @ w + b)).sum(1)
    return float(torch.logsumexp(log_f, 0))


def base_rate_biases(data: torch.Tensor, smoothing: float = 1.0) -> torch.Tensor:
    """(n_visible,) log-odds of each unit being on in ``data`` (S, n_visible), with
    ``smoothing`` pseudo-counts on each side (so no unit gets an infinite bias)."""
    p = (data.sum(0) + smoothing) / (data.shape[0] + 2 * smoothing)
    return torch.log(p) - torch.log1p(-p)


@torch.no_grad()
def ais_log_partition(rbm: RBM, *, n_runs: int = 100, n_betas: int = 1000,
                      base_biases: torch.Tensor | None = None,
                      data: torch.Tensor | None = None,
                      generator: torch.Generator | None = None) -> AISEstimate:
    """log Z of ``rbm`` by AIS with ``n_runs`` runs over ``n_betas`` betas (linear in beta).

    Args:
        base_biases: (n_visible,) visible biases a_A of the base model; default: the base
            rates of ``data`` (S, n_visible) when given, else 0 (uniform base).
        generator: draws every sample (None: torch's global generator).
    Computed in float64 whatever the model's dtype.
    """
    if not isinstance(rbm, RBM):
        raise TypeError(f"rbm must be an RBM, got {type(rbm).__name__}")
    check_positive_int("n_runs", n_runs, minimum=2)
    check_positive_int("n_betas", n_betas, minimum=2)
    w = rbm.weight.detach().double()
    a, b = rbm.visible_bias.detach().double(), rbm.hidden_bias.detach().double()
    g = check_generator_for(generator, w)
    if base_biases is None:
        base = torch.zeros_like(a) if data is None else \
            base_rate_biases(check_data(data, rbm.n_visible, w))
    else:
        base = torch.as_tensor(base_biases, dtype=torch.float64, device=w.device)
        if tuple(base.shape) != (rbm.n_visible,):
            raise ValueError(f"base_biases must have shape ({rbm.n_visible},), got "
                             f"{tuple(base.shape)}")
    log_z_base = rbm.n_hidden * math.log(2.0) + float(F.softplus(base).sum())
    betas = torch.linspace(0.0, 1.0, n_betas, dtype=torch.float64).tolist()

    def log_f(v: torch.Tensor, beta: float) -> torch.Tensor:
        return (1 - beta) * (v @ base) + beta * (v @ a) \
            + F.softplus(beta * torch.addmm(b, v, w)).sum(1)

    v = bernoulli(torch.sigmoid(base).expand(n_runs, -1).contiguous(), generator=g)
    log_w = torch.zeros(n_runs, dtype=torch.float64, device=w.device)
    for k in range(1, n_betas):
        beta, prev = betas[k], betas[k - 1]
        log_w += log_f(v, beta) - log_f(v, prev)
        if k < n_betas - 1:
            h = bernoulli(torch.sigmoid(beta * torch.addmm(b, v, w)), generator=g)
            v = bernoulli(torch.sigmoid((1 - beta) * base
                                              + beta * torch.addmm(a, h, w.t())), generator=g)
    log_w = log_w + log_z_base
    top = log_w.max()
    scaled = torch.exp(log_w - top)
    log_z = float(top + torch.log(scaled.mean()))
    stderr = float(scaled.std(correction=1) / (math.sqrt(n_runs) * scaled.mean()))
    return AISEstimate(log_z, stderr, log_w)


class LogLikelihood(NamedTuple):
    """mean: mean log P(v) over the data (nats per sample); stderr_log_z: the error of log Z
    (AIS; 0 when exact), which shifts every sample alike; stderr_data: sd over the samples /
    sqrt(S) (how much another test set of the same size would move the mean)."""

    mean: float
    stderr_log_z: float
    stderr_data: float


@torch.no_grad()
def log_likelihood(rbm: RBM, data: torch.Tensor, log_z: float | AISEstimate | None = None,
                        **ais: object) -> LogLikelihood:
    """Mean log P(v) = -F(v) - log Z over ``data`` (S, n_visible) {0,1}.

    ``log_z``: a number (taken as exact), an [`AISEstimate`][], or None: exact when the
    smaller layer has <= 20 units, else AIS with keyword arguments ``ais`` (passed on to
    [`ais_log_partition`][]; ``data`` defaults to this data for the base rates).
    """
    x = check_data(data, rbm.n_visible, rbm.weight)
    if log_z is None:
        if min(rbm.n_visible, rbm.n_hidden) <= MAX_EXACT_UNITS:
            log_z = exact_log_partition(rbm)
        else:
            ais.setdefault("data", x)
            log_z = ais_log_partition(rbm, **ais)
    err = log_z.stderr if isinstance(log_z, AISEstimate) else 0.0
    value = log_z.log_z if isinstance(log_z, AISEstimate) else float(log_z)
    logp = (-rbm.free_energy(x)).double() - value
    sd = float(logp.std(correction=1)) / math.sqrt(x.shape[0]) if x.shape[0] > 1 else 0.0
    return LogLikelihood(float(logp.mean()), err, sd)


@torch.no_grad()
def pseudo_log_likelihood(model: RBM | BoltzmannMachine, data: torch.Tensor) -> float:
    """Mean over ``data`` (S, N) {0,1} of sum_i log P(x_i | x_-i), exact (every unit, no
    random unit as scikit-learn's ``score_samples``, whose expectation is this number).

    RBM: log P(v_i | v_-i) = log sigmoid(F(v with unit i flipped) - F(v)). Boltzmann machine
    (B = 1, +-1 form): log sigmoid(2 s_i H_i) for s = 2 x - 1; the value is the same in either
    convention.
    """
    if isinstance(model, BoltzmannMachine):
        if model.batch_size != 1:
            raise ValueError(f"model must hold one network (batch_size 1), got "
                             f"{model.batch_size}")
        s = spins_of(data, model.field_weight.dtype).to(model.field_weight.device)
        return float(ising_pseudo_log_likelihood(model.fields()[0], model.couplings()[0],
                                                 s).mean())
    if not isinstance(model, RBM):
        raise TypeError(f"model must be an RBM or a BoltzmannMachine, got "
                        f"{type(model).__name__}")
    x = check_data(data, model.n_visible, model.weight)
    s, n = x.shape
    f0 = model.free_energy(x)                                                # (S,)
    flipped = x.unsqueeze(1).repeat(1, n, 1)                                 # (S, n, n)
    idx = torch.arange(n, device=x.device)
    flipped[:, idx, idx] = 1 - flipped[:, idx, idx]
    f1 = model.free_energy(flipped.reshape(s * n, n)).reshape(s, n)
    return float(F.logsigmoid(f1 - f0.unsqueeze(1)).sum(1).double().mean())


@torch.no_grad()
def reconstruction_error(rbm: RBM, data: torch.Tensor) -> float:
    """Mean over ``data`` (S, n_visible) of sum_i (v_i - r_i)^2, where r = p(v | p(h | v))
    is the deterministic (mean-field) reconstruction. A training monitor, not a likelihood."""
    x = check_data(data, rbm.n_visible, rbm.weight)
    r = rbm.visible_probs(rbm.hidden_probs(x))
    return float(((x - r) ** 2).sum(1).double().mean())
