"""The one sampler core: a chain state, [`run`][], and [`Sampler`][] for stepwise access.

Every stage samples through here: isolated learning and heat capacity
([`torch_ising.learning.learner`][], [`torch_ising.experiments.heat_capacity`][]), embodied
training, beta sweeps, Zipf counts, rollouts and task difficulty. A request is

    chains (spins, environment state, input field, generator)
    + params (B models) + beta (B,) + optionally an embodiment and clamped units
    + recorders ([`torch_ising.sampler.recorders`][]: what to measure, as data)
    + a rule name (the Markov chain: ``"glauber"``, ``"embodied"``, ``"block-gibbs"``)
    + a backend name (who implements it; both registered in [`torch_ising.sampler.registry`][]).

[`run`][] checks the request once, picks the backend (``"auto"``: the registered default of
the chains' device for the rule; an explicit name that cannot run the request is an error,
never a silent change), runs ``warmup`` unrecorded and ``n_sweeps`` recorded sweeps and returns the
new
[`Chains`][]; the recording says which backend ran. Moments, energy and behaviour go
through the backend's sweep (a compiled backend sums them in its kernel). State counts need
the state after every sweep: on a backend with a kernel session the kernel counts them
itself ([`torch_ising.sampler.backends.sessions.KernelHistograms`][]), otherwise the sampler
steps one sweep at a time and counts in torch, chunk by chunk.

[`Sampler`][] keeps chains between calls (on a compiled backend, inside a kernel session,
which keeps the kernel's arrays and random streams between calls): what a beta sweep or a
task-difficulty run needs when it reads the body after every sweep. Random streams: the eager
backend draws from the chains' generator (see [`torch_ising.sampler.rules`][]); a compiled
backend seeds per-chain streams from one draw of it per call, a session once when it opens.
Same seed, same backend, same device: same result.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
from tqdm.auto import tqdm

import torch_ising.sampler.backends  # noqa: F401  (fills the backend table)
import torch_ising.sampler.rules  # noqa: F401  (fills the rule table)
from torch_ising._utils.validation import check_beta, check_clamped, check_generator, check_spins
from torch_ising.model.energy import check_field, energy
from torch_ising.model.params import IsingParams
from torch_ising.sampler.backends.sessions import KernelHistograms
from torch_ising.sampler.recorders import Recording
from torch_ising.sampler.registry import Backend, default_rule, get_rule, select_backend
from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.sampler.rules.glauber import random_state

__all__ = ["Chains", "run", "Sampler", "check_request", "check_rule"]


@dataclass
class Chains:
    """Where B chains stand.

    Attributes:
        spins: (B, N) in {-1, +1}.
        generator: the chains' torch.Generator (on their device); every draw comes from it.
        env_state: (B, D) the environment of each chain (embodied chains), else None.
        field: (B, N) external input I added to the local fields (for embodied chains the
            sensor input, recomputed at every environment step), or None.
    """

    spins: torch.Tensor
    generator: torch.Generator
    env_state: torch.Tensor | None = None
    field: torch.Tensor | None = None

    @classmethod
    def start(cls, params: IsingParams, generator: torch.Generator,
              embodiment: Embodiment | None = None) -> Chains:
        """Random spins, then (embodied) the environment's random start and its sensor input,
        drawn from ``generator`` in that order."""
        spins = random_state(params.batch_size, params.n_units, generator, params.dtype)
        if embodiment is None:
            return cls(spins, generator)
        env = embodiment.reset(params.batch_size, generator, params.dtype)
        return cls(spins, generator, env, embodiment.input_field(env, params.n_units))

    @property
    def batch_size(self) -> int:
        """B."""
        return self.spins.shape[0]

    @property
    def n_units(self) -> int:
        """N."""
        return self.spins.shape[1]


def _check_sweeps(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be an int >= 0, got {value!r}")
    return value


def check_rule(rule: str | None, embodiment: Embodiment | None) -> str:
    """The rule a request runs (``None``:
    [`default_rule`][torch_ising.sampler.registry.default_rule]),
    checked against whether it has an embodiment."""
    name = default_rule(embodiment is not None) if rule is None else rule
    chosen = get_rule(name)
    if chosen.embodied and embodiment is None:
        raise ValueError(f"rule {name!r} steps an environment: pass embodiment=")
    if not chosen.embodied and embodiment is not None:
        raise ValueError(f"rule {name!r} runs isolated networks; embodied chains run rule "
                         f"'embodied'")
    return name


def check_request(chains: Chains, params: IsingParams, beta: torch.Tensor | float,
                  embodiment: Embodiment | None, clamped: torch.Tensor | None
                  ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Validate a request once for every backend; returns (beta (B,), clamped (N,) or None).

    Errors name the argument: spins of the wrong shape, dtype or values, a generator on
    another device, out-of-range betas, an input field or environment state of the wrong
    shape, clamping of embodied chains.
    """
    if not isinstance(chains, Chains):
        raise TypeError(f"chains must be Chains, got {type(chains).__name__}")
    if not isinstance(params, IsingParams):
        raise TypeError(f"params must be IsingParams, got {type(params).__name__}")
    b, n = params.batch_size, params.n_units
    check_spins("state", chains.spins, b, n, params.h)
    beta = check_beta(beta, b, params.h)
    check_generator(chains.generator, chains.spins.device)
    if embodiment is None:
        check_field(chains.field, params)
        return beta, check_clamped(clamped, n, chains.spins.device)
    if not isinstance(embodiment, Embodiment):
        raise TypeError(f"embodiment must be an Embodiment, got {type(embodiment).__name__}")
    if clamped is not None:
        raise ValueError("clamped units are for isolated networks; an embodied run updates "
                         "every unit")
    env = chains.env_state
    if env is None or env.ndim != 2 or env.shape[0] != b:
        raise ValueError(f"env_state must have shape ({b}, D), got "
                         f"{None if env is None else tuple(env.shape)}")
    if chains.field is None or chains.field.shape != chains.spins.shape:
        raise ValueError(f"field must have shape {tuple(chains.spins.shape)}, got "
                         f"{None if chains.field is None else tuple(chains.field.shape)}")
    return beta, None


def _forms(backend: Backend, rule: str, chains: Chains, params: IsingParams,
           beta: torch.Tensor, embodiment: Embodiment | None, clamped: torch.Tensor | None,
           requested: str, n_sweeps: int, recording: Recording | None,
           progress: bool) -> Chains:
    """One call of ``backend``'s implementation of ``rule``."""
    stats = None if recording is None else recording.statistics
    if embodiment is None:
        spins = backend.rules[rule](chains.spins, params, beta, chains.generator, n_sweeps,
                                    chains.field, clamped, stats, progress=progress)
        if recording is not None:
            recording.backend = backend.name
        return Chains(spins, chains.generator, chains.env_state, chains.field)
    behaviour = None if recording is None else recording.behaviour
    out = backend.rules[rule](chains.spins, chains.env_state, chains.field, params, beta,
                              chains.generator, n_sweeps, embodiment, stats, behaviour,
                              progress=progress)
    if out is NotImplemented:  # this backend has no kernel form of the embodiment's body
        if requested != "auto":
            raise ValueError(f"backend {backend.name!r} cannot run embodiment "
                             f"{embodiment.name!r} (no kernel form of its environment); use "
                             f"backend='auto' or 'torch'")
        backend = select_backend("torch", rule, chains.spins.device)
        out = backend.rules[rule](chains.spins, chains.env_state, chains.field, params, beta,
                                  chains.generator, n_sweeps, embodiment, stats, behaviour,
                                  progress=progress)
    if recording is not None:
        recording.backend = backend.name
    return Chains(out[0], chains.generator, out[1], out[2])


@torch.no_grad()
def run(chains: Chains, params: IsingParams, beta: torch.Tensor | float, n_sweeps: int, *,
        embodiment: Embodiment | None = None, clamped: torch.Tensor | None = None,
        recording: Recording | None = None, warmup: int = 0, rule: str | None = None,
        backend: str = "auto", fuse: bool = True, chunk: int = 256,
        progress: bool = False) -> Chains:
    """``warmup`` unrecorded then ``n_sweeps`` recorded sweeps of B chains; the new chains.

    Args:
        chains: [`Chains`][] (spins (B, N); embodied: env_state (B, D) and field (B, N)).
        params: B models (h (B, N), J (B, N, N)). beta: scalar or (B,), > 0.
        embodiment: the body of embodied chains (each sweep has N + 1 slots, one of them the
            environment step), or None for isolated networks.
        clamped: (N,) bool, units that keep their value (isolated networks only).
        recording: a [`Recording`][torch_ising.sampler.recorders.Recording] to add the recorded
            sweeps to.
        rule: the Markov rule, a name of [`torch_ising.sampler.registry.RULES`][] (None:
            ``"embodied"`` with an embodiment, ``"glauber"`` without).
        backend: ``"auto"``, ``"torch"`` or another registered backend that implements the
            rule.
        fuse: let a backend count states in its kernel (False: count in torch; same counts).
        chunk: sweeps per kernel call / per torch counting chunk when counting states.
    The input chains are not modified. Sampling records no autograd graph (parameters that
    require grad are read as values).
    """
    rule = check_rule(rule, embodiment)
    beta, clamped = check_request(chains, params, beta, embodiment, clamped)
    _check_sweeps("n_sweeps", n_sweeps)
    _check_sweeps("warmup", warmup)
    if recording is not None:
        recording.check_fits(params.batch_size, params.n_units, embodiment is not None)
    if recording is not None and recording.histograms is not None:
        # state counts need every sweep's state: the stepwise core (a kernel session counts
        # them itself)
        sampler = Sampler(params, beta, embodiment=embodiment, clamped=clamped, rule=rule,
                          backend=backend)
        sampler.start(chains)
        sampler.sweep(n_sweeps, recording, warmup=warmup, fuse=fuse, chunk=chunk,
                      progress=progress)
        return sampler.chains
    chosen = select_backend(backend, rule, chains.spins.device)
    if warmup:
        chains = _forms(chosen, rule, chains, params, beta, embodiment, clamped, backend,
                        warmup, None, progress)
    return _forms(chosen, rule, chains, params, beta, embodiment, clamped, backend, n_sweeps,
                  recording, progress)


class Sampler:
    """B chains kept between calls, readable after every sweep.

    Args:
        params: (B, N) fields and (B, N, N) couplings. beta: scalar or (B,).
        embodiment: the body (embodied chains) or None.
        clamped: (N,) bool clamped units (isolated chains only).
        rule: the Markov rule (None: ``"embodied"`` with an embodiment, else ``"glauber"``).
        backend: ``"auto"`` (the device's default backend for the rule: embodied chains run
            in its kernel session when it has one that can run them, else one sweep at a
            time through its implementation), a backend with a session (``"numba"``,
            ``"numba-lanes"``, ``"numba-cuda"``: an error when its session cannot run the
            chains) or another backend name (stepwise through its implementation).

    After [`start`][]: [`spins`][], [`env_state`][] are the current tensors (on the
    kernel path they share memory with the kernel's arrays: copy before keeping them);
    [`path`][] is "kernel" or "loop".
    """

    def __init__(self, params: IsingParams, beta: torch.Tensor | float, *,
                 embodiment: Embodiment | None = None, clamped: torch.Tensor | None = None,
                 rule: str | None = None, backend: str = "auto") -> None:
        if not isinstance(params, IsingParams):
            raise TypeError(f"params must be IsingParams, got {type(params).__name__}")
        self.params, self.embodiment, self.clamped = params, embodiment, clamped
        self.beta = check_beta(beta, params.batch_size, params.h)
        self.rule = check_rule(rule, embodiment)
        self.backend = backend
        self._backend = select_backend(backend, self.rule, params.device)
        self.backend_name = self._backend.name
        self.path = "loop"
        self._session = None
        self._chains: Chains | None = None
        self.ran = self.backend_name

    def start(self, chains: Chains) -> Sampler:
        """Take ``chains`` (not modified) as the starting point; opens a kernel session when
        the backend has one for these chains. Returns self."""
        self.beta, self.clamped = check_request(chains, self.params, self.beta,
                                                self.embodiment, self.clamped)
        self._session = None
        factory = self._backend.session
        if self.embodiment is not None and factory is not None:
            self._session = factory(self.params, self.beta, self.embodiment, chains.spins,
                                    chains.env_state, chains.field, chains.generator)
            if self._session is None and self.backend != "auto":
                raise ValueError(f"backend {self.backend!r} cannot run embodiment "
                                 f"{self.embodiment.name!r} on {chains.spins.device} (no "
                                 f"kernel form of its environment there); use "
                                 f"backend='auto' or 'torch'")
        self.path = "kernel" if self._session is not None else "loop"
        self._chains = chains
        return self

    @property
    def spins(self) -> torch.Tensor:
        """(B, N) current spins."""
        chains = self._started()
        return self._session.state if self._session is not None else chains.spins

    @property
    def env_state(self) -> torch.Tensor | None:
        """(B, D) current environment states (embodied chains)."""
        chains = self._started()
        return self._session.env_state if self._session is not None else chains.env_state

    @property
    def chains(self) -> Chains:
        """The current chains (copies on the kernel path)."""
        c = self._started()
        if self._session is None:
            return c
        s = self._session
        assert c.env_state is not None and c.field is not None  # a session runs embodied chains
        return Chains(s.state.to(c.spins.dtype, copy=True), c.generator,
                      s.env_state.to(c.env_state.dtype, copy=True),
                      s.field.to(c.field.dtype, copy=True))

    def _started(self) -> Chains:
        if self._chains is None:
            raise ValueError("call start(chains) first")
        return self._chains

    def _step(self, n_sweeps: int) -> None:
        if self._session is not None:
            self.ran = self.backend_name
            if n_sweeps == 1:
                self._session.step()
            else:
                self._session.call(n_sweeps)
            return
        probe = Recording((), self.params.batch_size, self.params.n_units)
        with torch.no_grad():  # here, not around every call: a session step costs ~10 us
            self._chains = _forms(self._backend, self.rule, self._started(), self.params,
                                  self.beta, self.embodiment, self.clamped, self.backend,
                                  n_sweeps, probe, False)
        # what ran (the eager one when "auto" met a user body)
        self.ran = probe.backend or self.backend_name

    def sweep(self, n_sweeps: int = 1, recording: Recording | None = None, *, warmup: int = 0,
              fuse: bool = True, chunk: int = 256, progress: bool = False, bar: Any = None) -> None:
        """Advance ``warmup`` unrecorded then ``n_sweeps`` sweeps, adding them to
        ``recording`` (see [`run`][] for ``fuse`` and ``chunk``); ``bar``: a tqdm bar to
        advance instead of opening one."""
        self._started()
        _check_sweeps("n_sweeps", n_sweeps)
        _check_sweeps("warmup", warmup)
        if recording is None:
            if warmup:
                self._step(warmup)
            if n_sweeps:
                self._step(n_sweeps)
            return
        recording.check_fits(self.params.batch_size, self.params.n_units,
                             self.embodiment is not None)
        own = bar is None
        if own:
            bar = tqdm(total=n_sweeps, disable=not progress, desc="sweeps", unit="sweep",
                       leave=False)
        try:
            if self._fused(recording, fuse, chunk):
                recording.fused.record(self._session, warmup, n_sweeps, recording, bar)
                recording.backend = self.backend_name
                if recording.histograms is None:
                    recording.collect()  # heights only: nothing reads counts() to fold them
                return
            if warmup:
                self._step(warmup)
            self._record_stepwise(n_sweeps, recording, chunk, bar)
        finally:
            if own:
                bar.close()

    def _fused(self, recording: Recording, fuse: bool, chunk: int) -> bool:
        """Whether the session's kernel records this recording itself."""
        s = self._session
        # heights alone go through the kernel too: stepping sweep by sweep would pay a
        # kernel call per sweep (~125 us each, 200x the sweep of a small agent)
        if not fuse or s is None \
                or (recording.histograms is None and recording.behaviour is None) \
                or recording.statistics is not None \
                or "histograms" not in self._backend.recorders \
                or (recording.behaviour is not None and not s.height_ok):
            return False
        if recording.fused is None:
            recording.fused = KernelHistograms.plan(recording.groups,
                                                    self.params.batch_size, chunk)
        return recording.fused is not None

    @torch.no_grad()
    def _record_stepwise(self, n_sweeps: int, recording: Recording, chunk: int,
                         bar: Any) -> None:
        """One sweep at a time; states counted in torch every ``chunk`` sweeps."""
        b, n = self.params.batch_size, self.params.n_units
        dev, dt = self.params.device, self.params.dtype
        need_states = recording.histograms is not None or recording.behaviour is not None
        buf_s = torch.empty(chunk, b, n, dtype=dt, device=dev) if need_states else None
        buf_e = None
        left = n_sweeps
        while left > 0:
            t = min(chunk, left)
            for i in range(t):
                self._step(1)
                if recording.statistics is not None:
                    field = self._session.field if self._session is not None else \
                        self._started().field
                    recording.statistics.update(self.spins,
                                                energy(self.spins, self.params, field))
                if buf_s is not None:
                    buf_s[i].copy_(self.spins)
                    env = self.env_state
                    if env is not None:
                        if buf_e is None:
                            buf_e = torch.empty(chunk, b, env.shape[1], dtype=env.dtype,
                                                device=dev)
                        buf_e[i].copy_(env)
            heights = None
            if recording.behaviour is not None:
                assert buf_e is not None and self.embodiment is not None  # behaviour: embodied
                flat = buf_e[:t].reshape(-1, buf_e.shape[2])          # (t * B, D)
                heights = self.embodiment.height(flat).reshape(t, b)
            if buf_s is not None:
                recording.add_states(buf_s[:t].transpose(0, 1), heights)
            left -= t
            bar.update(t)
        recording.backend = self.ran
