"""Sequential Glauber dynamics over batched chains ([protocol: Glauber dynamics][glauber-dynamics]).

One sweep updates every unit of every chain once, in a fresh uniformly random order that each
chain draws for itself. Unit i is set to +1 with probability sigma(2 beta H_i) and to -1
otherwise (heat-bath form). This is the same Markov kernel as the paper's "flip with
probability 1 / (1 + exp(2 beta s_i H_i))": both give P(s_i' = +1) = sigma(2 beta H_i).
beta multiplies the external input too, since H_i includes I_i.

The functional core is [`glauber_sweep`][] ``(state, params, beta, generator) -> state``;
[`GlauberChain`][] is a thin stateful convenience on top. [`run_sweeps`][] runs many
sweeps through the one sampler core ([`torch_ising.sampler.core`][]), which picks a backend
(``"torch"``, the readable reference written here, or a compiled one registered in
[`torch_ising.sampler.backends`][]).

Random draws, per sweep and in this order, from the chain's generator:
``order = argsort(rand(B, N, float64))`` (B independent random permutations) and
``uniforms = rand(B, N, dtype)``; ``uniforms[b, k]`` decides the k-th update of chain b.
[`sweep_with_randomness`][] takes those draws explicitly, so other backends can be checked
against this one trajectory for trajectory.
"""

from __future__ import annotations

import torch
from tqdm.auto import tqdm

from torch_ising.sampler.registry import Backend, register_backend
from torch_ising.model.energy import check_field, energy
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising._utils.validation import check_beta, check_generator, check_spins

__all__ = ["glauber_sweep", "sweep_with_randomness", "draw_sweep_randomness", "run_sweeps",
           "random_state", "GlauberChain", "check_clamped"]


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


def check_clamped(clamped: torch.Tensor | None, n_units: int,
                  device: torch.device) -> torch.Tensor | None:
    """Clamped units: None or a bool (N,) mask of units that keep their current value."""
    if clamped is None:
        return None
    if not isinstance(clamped, torch.Tensor) or clamped.dtype != torch.bool:
        raise TypeError("clamped must be a bool tensor of shape (N,)")
    if clamped.shape != (n_units,):
        raise ValueError(f"clamped must have shape ({n_units},), got {tuple(clamped.shape)}")
    return clamped.to(device)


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


# ----- backends --------------------------------------------------------------------------
def _torch_backend(state: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                   generator: torch.Generator, n_sweeps: int, field: torch.Tensor | None,
                   clamped: torch.Tensor | None, statistics: SweepStatistics | None,
                   progress: bool = False) -> torch.Tensor:
    """The eager reference backend (``backend="torch"``), any device."""
    for _ in tqdm(range(n_sweeps), disable=not progress, desc="sweeps", leave=False):
        order, uniforms = draw_sweep_randomness(state.shape[0], state.shape[1], generator,
                                                state.dtype)
        state = sweep_with_randomness(state, params, beta, order, uniforms, field, clamped)
        if statistics is not None:
            statistics.update(state, energy(state, params, field))
    return state


register_backend(Backend("torch", devices=("any",), isolated=_torch_backend), replace=True)


def run_sweeps(state: torch.Tensor, params: IsingParams, beta: torch.Tensor | float,
               generator: torch.Generator, n_sweeps: int, *,
               field: torch.Tensor | None = None, clamped: torch.Tensor | None = None,
               statistics: SweepStatistics | None = None, backend: str = "auto",
               progress: bool = False) -> torch.Tensor:
    """``n_sweeps`` Glauber sweeps of B chains; statistics (if given) take every sweep's state.

    A tensor-level spelling of [`torch_ising.sampler.core.run`][] for isolated networks. Shapes as
    in [`glauber_sweep`][]. ``backend`` is ``"auto"`` (the default: the registered default
    of the device type, numba on CPU), ``"torch"`` (the readable reference) or a name of
    [`torch_ising.sampler.registry.BACKENDS`][]. The same seed gives the same result for a
    given backend and device; different backends use different streams.
    """
    from torch_ising.sampler.core import Chains, run
    from torch_ising.sampler.recorders import Recording
    recording = None if statistics is None else Recording.wrapping(statistics)
    return run(Chains(state, generator, field=field), params, beta, n_sweeps, clamped=clamped,
               recording=recording, backend=backend, progress=progress).spins


class GlauberChain:
    """B persistent chains: a thin stateful wrapper over [`run_sweeps`][].

    >>> chain = GlauberChain(params, beta=1.0, seed=0)
    >>> stats = chain.sample(n_sweeps=1000, warmup=100)
    >>> stats.means.shape
    torch.Size([B, N])
    """

    def __init__(self, params: IsingParams, beta: torch.Tensor | float = 1.0, *,
                 seed: int | None = None, generator: torch.Generator | None = None,
                 state: torch.Tensor | None = None, field: torch.Tensor | None = None,
                 clamped: torch.Tensor | None = None, backend: str = "auto") -> None:
        if generator is None:
            generator = torch.Generator(device=params.device)
            generator.manual_seed(0 if seed is None else int(seed))
        self.params, self.generator = params, generator
        self.beta = check_beta(beta, params.batch_size, params.h)
        self.field, self.clamped, self.backend = field, clamped, backend
        if state is None:
            state = random_state(params.batch_size, params.n_units, generator, params.dtype)
        check_spins("state", state, params.batch_size, params.n_units, params.h)
        self.state = state

    def sweep(self, n_sweeps: int = 1) -> torch.Tensor:
        """Advance every chain ``n_sweeps`` sweeps; returns the new state (B, N)."""
        self.state = run_sweeps(self.state, self.params, self.beta, self.generator, n_sweeps,
                                field=self.field, clamped=self.clamped, backend=self.backend)
        return self.state

    def sample(self, n_sweeps: int, warmup: int = 0, correlations: bool = True,
               progress: bool = False) -> SweepStatistics:
        """Warm up, then accumulate statistics over ``n_sweeps`` sweeps."""
        if warmup:
            self.sweep(warmup)
        stats = SweepStatistics(self.params.batch_size, self.params.n_units,
                                self.state.device, correlations=correlations)
        self.state = run_sweeps(self.state, self.params, self.beta, self.generator, n_sweeps,
                                field=self.field, clamped=self.clamped, statistics=stats,
                                backend=self.backend, progress=progress)
        return stats
