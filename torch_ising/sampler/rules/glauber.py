"""Sequential Glauber dynamics over batched chains ([protocol: Glauber dynamics][glauber-dynamics]).

One sweep updates every unit of every chain once, in a fresh uniformly random order that each
chain draws for itself. Unit i is set to +1 with probability sigma(2 beta H_i) and to -1
otherwise (heat-bath form). This is the same Markov kernel as the paper's "flip with
probability 1 / (1 + exp(2 beta s_i H_i))": both give P(s_i' = +1) = sigma(2 beta H_i).
beta multiplies the external input too, since H_i includes I_i.

The functional core is [`glauber_sweep`][] ``(state, params, beta, generator) -> state``,
the readable reference of the ``"glauber"`` rule. Many sweeps, with recording, go through the
one sampler core ([`torch_ising.sampler.core.run`][] and
[`Sampler`][torch_ising.sampler.core.Sampler]), which picks a backend that implements this rule
(the eager ``"torch"`` one loops over [`sweep_with_randomness`][]; the compiled ones in
[`torch_ising.sampler.backends`][] reproduce it).

Random draws, per sweep and in this order, from the chain's generator:
``order = argsort(rand(B, N, float64))`` (B independent random permutations) and
``uniforms = rand(B, N, dtype)``; ``uniforms[b, k]`` decides the k-th update of chain b.
[`sweep_with_randomness`][] takes those draws explicitly, so other backends can be checked
against this one trajectory for trajectory.
"""

from __future__ import annotations

import torch
from torch_ising._utils.validation import check_beta, check_clamped, check_generator, check_spins
from torch_ising.model.energy import check_field
from torch_ising.model.params import IsingParams

__all__ = ["glauber_sweep", "sweep_with_randomness", "draw_sweep_randomness", "random_state"]


def random_state(batch_size: int, n_units: int, generator: torch.Generator,
                 dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """Uniformly random spins (B, N) in {-1, +1}, on the generator's device."""
    u = torch.rand(batch_size, n_units, generator=generator, device=generator.device)
    return torch.where(u < 0.5, -1.0, 1.0).to(dtype)


def draw_sweep_randomness(batch_size: int, n_slots: int, generator: torch.Generator,
                          dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """One sweep's draws: order (B, n_slots) int64 permutations and uniforms (B, n_slots)."""
    dev = generator.device
    keys = torch.rand(batch_size, n_slots, generator=generator, dtype=torch.float64, device=dev)
    order = keys.argsort(dim=1)
    uniforms = torch.rand(batch_size, n_slots, generator=generator, dtype=dtype, device=dev)
    return order, uniforms


def sweep_with_randomness(state: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                          order: torch.Tensor, uniforms: torch.Tensor,
                          field: torch.Tensor | None = None,
                          clamped: torch.Tensor | None = None) -> torch.Tensor:
    """One sweep with given draws (no validation; see [`glauber_sweep`][]).

    Shapes: state (B, N), beta (B,), order (B, K) int64 unit indices (K = N for a sweep; a
    shorter order runs a partial sweep), uniforms (B, K), field (B, N) or None, clamped (N,)
    bool or None. Returns the new state (B, N); the input is not modified.
    """
    s = state.clone()
    batch = torch.arange(s.shape[0], device=s.device)
    base = params.h if field is None else params.h + field
    two_beta = 2.0 * beta
    for k in range(order.shape[1]):
        i = order[:, k]
        H = base[batch, i] + (params.J[batch, i, :] * s).sum(-1)
        up = uniforms[:, k] < torch.sigmoid(two_beta * H)
        new = torch.where(up, 1.0, -1.0).to(s.dtype)
        if clamped is not None:
            new = torch.where(clamped[i], s[batch, i], new)
        s[batch, i] = new
    return s


def glauber_sweep(state: torch.Tensor, params: IsingParams, beta: torch.Tensor | float,
                  generator: torch.Generator, *, field: torch.Tensor | None = None,
                  clamped: torch.Tensor | None = None) -> torch.Tensor:
    """One sequential Glauber sweep of B chains.

    Args:
        state: (B, N) spins in {-1, +1}, dtype and device of ``params``.
        params: B models.
        beta: scalar or (B,) inverse temperatures, > 0.
        generator: a torch.Generator on the state's device.
        field: optional external input I (B, N) added to the local fields (scaled by beta).
        clamped: optional (N,) bool; clamped units keep their value.
    Returns:
        The new state (B, N).
    """
    check_spins("state", state, params.batch_size, params.n_units, params.h)
    beta = check_beta(beta, params.batch_size, params.h)
    check_generator(generator, state.device)
    check_field(field, params)
    clamped = check_clamped(clamped, params.n_units, state.device)
    order, uniforms = draw_sweep_randomness(params.batch_size, params.n_units, generator,
                                            params.dtype)
    return sweep_with_randomness(state, params, beta, order, uniforms, field, clamped)
