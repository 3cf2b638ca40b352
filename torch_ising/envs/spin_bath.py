"""A spin-bath body: an environment of Ising spins, so that agent + environment is one Ising model.

The paper's bodies (a car, a pendulum) have no Gibbs distribution, so the embodied heat capacity
can only be estimated from the entropy of a group of units. Here the environment is M spins
sigma_k coupled to the agent's interface units (its sensors and motors) by an energy, so the
whole system (agent spins s, environment spins sigma) is one Ising model with

    E_total(s, sigma) = E_agent(s) - g sum_k sigma_k - w sum_<k,l> sigma_k sigma_l
                        - sum_{u, k} C_uk s_{iface(u)} sigma_k

(E_agent = -sum h_i s_i - sum_{i<j} J_ij s_i s_j, the controller's energy; <k,l>: the bonds of a
ring of M spins; interface unit u = 0..5 is sensor u for u < 4 and motor u - 4 after; C_uk =
``sensor_coupling`` (sensors) or ``motor_coupling`` (motors) for k = u mod M, else 0). Its heat
capacity C(beta) = beta^2 Var(E_total) is exact by enumeration at small sizes
([`exact_heat_capacity`][]), and is the observable at any size.

Why the embodied sweep samples exp(-beta E_total) exactly. The sweep is a random order of
single-unit moves plus one environment step; a composition of moves that each leave a
distribution invariant leaves it invariant, so it suffices that every move does:

* an agent unit i is updated with the Glauber (heat-bath) rule at the field h_i + I_i +
  sum_j J_ij s_j, beta multiplying all of it. That is the exact conditional of exp(-beta
  E_total) given every other spin iff I_i = sum_k C_uk sigma_k for an interface unit and 0
  elsewhere, which is what ``sense`` returns (on the 4 sensors and the 2 motors);
* the environment step updates each sigma_k in turn (k = 0..M-1) from its exact conditional,
  P(sigma_k = +1) = 1 / (1 + exp(-2 beta F_k)), F_k = g + w (ring neighbours) + sum_u C_uk
  x_u, where x are the interface spins. ``act`` hands the step all six interface spins
  (as one exact integer code), because a symmetric coupling means the environment must feel
  the sensors as well as the motors.

Every conditional probability is in (0, 1), so the chain is irreducible and aperiodic and
converges to exp(-beta E_total) / Z from any start. Two things this needs that the paper's
bodies do not: (1) the units that receive input and the units the environment reads are the
same six (the interface), so the controller is built with [`spin_bath_topology`][], whose
groups ``sensors`` and ``motors`` are both the interface (``readers`` and ``actors`` are the
4 sensors and the 2 motors); a controller of the default topology would give input to units
the environment never reads, and the joint would not be Gibbs. (2) The environment's beta
must be the sampler's: it is a column of the environment state, set by ``reset`` from
``SpinBathParams.beta`` and changed per chain with [`set_beta`][] (a beta sweep sets it for
each chain's beta).

Random numbers: the environment step is a pure function of (state, action), so its uniforms
come from a counter-based hash (Wellons' ``lowbias32``, exact in int64 arithmetic on CPU and
CUDA) of a per-chain key drawn at reset and a step counter; both are state columns. State
layout (B, M + 3): ``sigma_0 .. sigma_{M-1}, beta, key, counter``.

This body runs on the eager backend (its action is a 6-bit code, not the decoded motor mean
the compiled kernels assume): ~20 us per unit update, a thousand times the compiled kernels.
For large agents, [`joint_network`][] writes agent + environment as one Ising network of
N + M units whose Glauber dynamics on any backend (numba included) has the same stationary
distribution, and whose recorded energy moments are those of E_total. Training uses the
library's trainer unchanged: ``TrainingConfig(env="spin-bath", topology=spin_bath_topology,
...)`` after [`register`][] has named [`SPEC`][] ``"spin-bath"`` (M = 8; importing this
module registers nothing, so the registry of a program that imports it, the command line
included, stays as it was); other sizes: ``spin_bath_spec(SpinBathParams(n_env=...))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from torch_ising.envs.registry import EnvSpec, register_env
from torch_ising.model.energy import energy
from torch_ising.model.exact import all_states
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import Topology, embodied
from torch_ising.sampler.rules.embodied import Embodiment

__all__ = ["SpinBathParams", "SpinBathModule", "N_INTERFACE", "spin_bath_topology",
           "interface_units", "set_beta", "total_energy", "exact_joint_distribution",
           "exact_heat_capacity", "joint_network", "spin_bath_spec", "spin_bath_embodiment",
           "SPEC", "register"]

#: interface units: the 4 sensors then the 2 motors of the controller
N_SENSORS, N_MOTORS = 4, 2
N_INTERFACE = N_SENSORS + N_MOTORS
_MASK32 = 0xFFFFFFFF
_EXACT_MAX_SPINS = 22  # 4M states: a float64 (4M,) enumeration is 32 MiB


@dataclass(frozen=True)
class SpinBathParams:
    """The environment's constants (see the module docstring for the energy).

    Attributes:
        n_env: M, the number of environment spins (>= 1).
        env_coupling: w, the ring coupling between neighbouring environment spins.
        env_field: g, the field on every environment spin.
        sensor_coupling, motor_coupling: the coupling of a sensor / motor to its environment
            spin (interface unit u couples to spin u mod M).
        beta: the inverse temperature the environment starts at (a state column; must equal
            the sampler's beta, see [`set_beta`][]).
    """

    n_env: int = 8
    env_coupling: float = 0.5
    env_field: float = 0.0
    sensor_coupling: float = 1.0
    motor_coupling: float = 1.0
    beta: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.n_env, bool) or not isinstance(self.n_env, int) or self.n_env < 1:
            raise ValueError(f"n_env must be an int >= 1, got {self.n_env!r}")
        for name in ("env_coupling", "env_field", "sensor_coupling", "motor_coupling"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not (math.isfinite(float(self.beta)) and self.beta > 0):
            raise ValueError(f"beta must be finite and > 0, got {self.beta!r}")

    @classmethod
    def default(cls) -> SpinBathParams:
        """M = 8 environment spins, ring coupling 0.5, interface couplings 1, beta 1."""
        return cls()

    def interface_couplings(self) -> np.ndarray:
        """C (6, M) float64: interface unit u (sensors 0-3, motors 4-5) to environment spin k."""
        c = np.zeros((N_INTERFACE, self.n_env))
        for u in range(N_INTERFACE):
            c[u, u % self.n_env] += self.sensor_coupling if u < N_SENSORS else self.motor_coupling
        return c

    def ring(self) -> np.ndarray:
        """W (M, M) float64 symmetric: the environment's own couplings (a ring; one bond for
        M = 2, none for M = 1)."""
        w = np.zeros((self.n_env, self.n_env))
        if self.n_env == 2:
            w[0, 1] = w[1, 0] = self.env_coupling
        elif self.n_env >= 3:
            for k in range(self.n_env):
                w[k, (k + 1) % self.n_env] = w[(k + 1) % self.n_env, k] = self.env_coupling
        return w


def spin_bath_topology(n_hidden: int, n_sensors: int = N_INTERFACE,
                       n_motors: int = N_INTERFACE) -> Topology:
    """The paper's controller (4 sensors, ``n_hidden`` hidden, 2 motors; couplings only with a
    hidden end; sensor fields fixed) with groups ``sensors`` and ``motors`` both the six
    interface units, as the spin bath needs (module docstring). A factory with
    ``topology.embodied``'s signature, for ``TrainingConfig(topology=spin_bath_topology)``;
    ``n_sensors`` and ``n_motors`` must be the body's 6."""
    if n_sensors != N_INTERFACE or n_motors != N_INTERFACE:
        raise ValueError(f"the spin bath's controller has {N_INTERFACE} interface units as "
                         f"both sensors and motors, got n_sensors={n_sensors}, "
                         f"n_motors={n_motors}")
    base = embodied(n_hidden, N_SENSORS, N_MOTORS)
    iface = interface_units(n_hidden)
    groups = dict(base.groups)
    groups.update(sensors=iface, motors=iface, readers=base.group("sensors"),
                  actors=base.group("motors"))
    return Topology(base.coupling_mask, groups, base.field_mask, iface)


def interface_units(n_hidden: int) -> tuple[int, ...]:
    """Indices of the 4 sensors and the 2 motors of a controller with ``n_hidden`` hidden units."""
    n = N_SENSORS + int(n_hidden) + N_MOTORS
    return tuple(range(N_SENSORS)) + (n - 2, n - 1)


# ----- the counter-based uniforms ------------------------------------------------------------
def _mul32(x: torch.Tensor, c: int) -> torch.Tensor:
    # (x * c) mod 2^32 for x in [0, 2^32) without int64 overflow: split c into 16-bit halves
    lo, hi = c & 0xFFFF, c >> 16
    return (x * lo + (((x * hi) & 0xFFFF) << 16)) & _MASK32


def _hash32(x: torch.Tensor) -> torch.Tensor:
    x = x ^ (x >> 16)
    x = _mul32(x, 0x7FEB352D)
    x = x ^ (x >> 15)
    x = _mul32(x, 0x846CA68B)
    return x ^ (x >> 16)


def _uniforms(key: torch.Tensor, counter: torch.Tensor, m: int, dtype: torch.dtype
              ) -> torch.Tensor:
    """(B, m) uniforms in (0, 1) from int64 key (B,) and counter (B,)."""
    base = _hash32(_hash32(key ^ _hash32(counter >> 32)) ^ (counter & _MASK32))
    k = torch.arange(1, m + 1, device=key.device, dtype=torch.int64)
    bits = _hash32(base[:, None] ^ _hash32(_mul32(k, 0x9E3779B9))[None, :])
    return ((bits.to(torch.float64) + 0.5) / 2.0 ** 32).to(dtype)


# ----- the body's functions ------------------------------------------------------------------
class SpinBathModule:
    """The body's functions (the registry's ``EnvModule``) for environments of ``n_env`` spins.

    State (B, M + 3): ``sigma (M), beta, key, counter`` (module docstring)."""

    def __init__(self, n_env: int) -> None:
        self.n_env = int(n_env)
        self.STATE_DIM = self.n_env + 3
        self.NAME = "spin-bath"

    def _check(self, params: SpinBathParams) -> None:
        if not isinstance(params, SpinBathParams) or params.n_env != self.n_env:
            raise ValueError(f"params must be SpinBathParams with n_env={self.n_env}, got "
                             f"{params!r}")

    def reset(self, params: SpinBathParams, batch_size: int,
              generator: torch.Generator | None = None, dtype: torch.dtype = torch.float64,
              device: Any = None) -> torch.Tensor:
        """(B, M + 3): random environment spins, beta = ``params.beta``, a random key, counter 0."""
        self._check(params)
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an int >= 1, got {batch_size!r}")
        if dtype != torch.float64:
            # the key (< 2^31) and the counter must be exact integers in the state
            raise ValueError(f"the spin bath runs float64 chains (its state holds integer "
                             f"keys and counters), got dtype={dtype}")
        if generator is not None and device is None:
            device = generator.device
        m = self.n_env
        u = torch.rand(batch_size, m, generator=generator, dtype=torch.float64, device=device)
        key = torch.randint(0, 2 ** 31, (batch_size,), generator=generator, device=device)
        state = torch.zeros(batch_size, m + 3, dtype=torch.float64, device=device)
        state[:, :m] = torch.where(u < 0.5, 1.0, -1.0)
        state[:, m] = float(params.beta)
        state[:, m + 1] = key.to(torch.float64)
        return state

    def step(self, state: torch.Tensor, action: torch.Tensor, params: SpinBathParams, *,
             check: bool = True) -> torch.Tensor:
        """One heat-bath pass over the environment spins (k = 0..M-1 in turn) given the
        interface spins coded in ``action`` (B,) (``act``); the counter advances by 1."""
        self._check(params)
        m = self.n_env
        if check:
            if state.ndim != 2 or state.shape[1] != self.STATE_DIM:
                raise ValueError(f"state must have shape (B, {self.STATE_DIM}), got "
                                 f"{tuple(state.shape)}")
            if action.shape != state.shape[:1]:
                raise ValueError(f"action must have shape ({state.shape[0]},), got "
                                 f"{tuple(action.shape)}")
            if bool(((action < 0) | (action >= 2 ** N_INTERFACE)
                     | (action != torch.round(action))).any()):
                raise ValueError("action must be the interface code of act(), an integer in "
                                 "0..63")
        x = _decode(action)                                            # (B, 6) in {-1, +1}
        c = torch.as_tensor(params.interface_couplings(), dtype=state.dtype, device=state.device)
        w = torch.as_tensor(params.ring(), dtype=state.dtype, device=state.device)
        sigma = state[:, :m].clone()
        beta = state[:, m]
        key = state[:, m + 1].to(torch.int64)
        counter = state[:, m + 2].to(torch.int64)
        u = _uniforms(key, counter, m, state.dtype)
        outside = params.env_field + x.to(state.dtype) @ c              # (B, M)
        for k in range(m):  # sequential: each spin sees the ones updated before it
            f = outside[:, k] + sigma @ w[:, k]
            sigma[:, k] = torch.where(u[:, k] < torch.sigmoid(2.0 * beta * f), 1.0, -1.0)
        out = state.clone()
        out[:, :m] = sigma
        out[:, m + 2] = state[:, m + 2] + 1
        return out

    def sense(self, state: torch.Tensor, params: SpinBathParams) -> torch.Tensor:
        """(B, 6) the inputs I_u = sum_k C_uk sigma_k of the interface units."""
        self._check(params)
        c = torch.as_tensor(params.interface_couplings(), dtype=state.dtype, device=state.device)
        return state[:, :self.n_env] @ c.T

    @staticmethod
    def act(interface_spins: torch.Tensor) -> torch.Tensor:
        """(B, 6) interface spins -> (B,) their exact code sum_u 2^(5-u) (x_u + 1) / 2."""
        if interface_spins.ndim != 2 or interface_spins.shape[1] != N_INTERFACE:
            raise ValueError(f"the spin bath reads the {N_INTERFACE} interface spins (B, 6), "
                             f"got shape {tuple(interface_spins.shape)}; build the controller "
                             f"with spin_bath_topology")
        weights = 2.0 ** torch.arange(N_INTERFACE - 1, -1, -1, device=interface_spins.device,
                                      dtype=interface_spins.dtype)
        return ((interface_spins > 0).to(interface_spins.dtype) * weights).sum(1)

    def observation(self, state: torch.Tensor, params: SpinBathParams) -> torch.Tensor:
        """(B, M) the environment spins."""
        return state[:, :self.n_env].clone()

    def height(self, state: torch.Tensor, params: SpinBathParams) -> torch.Tensor:
        """(B,) the environment's magnetisation, mean_k sigma_k (the behaviour logged)."""
        return state[:, :self.n_env].mean(1)

    def sensor_speed(self, state: torch.Tensor, params: SpinBathParams) -> torch.Tensor:
        """(B,) the magnetisation (required of a body; ``sense`` is what the agent feels)."""
        return self.height(state, params)

    def sensor_range(self, params: SpinBathParams) -> float:
        """1.0: the range of the magnetisation."""
        return 1.0

    def goal_reached(self, state: torch.Tensor, params: SpinBathParams) -> torch.Tensor:
        """(B,) False: the spin bath has no task."""
        return torch.zeros(state.shape[0], dtype=torch.bool, device=state.device)

    def state_bounds(self, params: SpinBathParams) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) (M + 3,): spins in [-1, 1], beta, key and counter non-negative."""
        low = np.concatenate([np.full(self.n_env, -1.0), np.zeros(3)])
        high = np.concatenate([np.full(self.n_env, 1.0), np.full(3, np.inf)])
        return low, high


def _decode(action: torch.Tensor) -> torch.Tensor:
    code = action.to(torch.int64)
    shifts = torch.arange(N_INTERFACE - 1, -1, -1, device=action.device)
    return 2 * ((code[:, None] >> shifts) & 1) - 1


def set_beta(env_state: torch.Tensor, beta: torch.Tensor | float) -> torch.Tensor:
    """A copy of ``env_state`` (B, M + 3) whose environment runs at ``beta`` (scalar or (B,)),
    which must be the sampler's beta of each chain for the joint to be Gibbs."""
    out = env_state.clone()
    b = torch.as_tensor(beta, dtype=out.dtype, device=out.device)
    if bool((b <= 0).any()) or not bool(torch.isfinite(b).all()):
        raise ValueError("beta must be finite and > 0")
    out[:, out.shape[1] - 3] = b
    return out


# ----- the exact Gibbs distribution -----------------------------------------------------------
def total_energy(spins: torch.Tensor, env_spins: torch.Tensor, params: IsingParams,
                 bath: SpinBathParams) -> torch.Tensor:
    """E_total (B,) of agent spins (B, N) (params: B controllers with 4 sensors first and 2
    motors last) and environment spins (B, M)."""
    if env_spins.ndim != 2 or env_spins.shape != (spins.shape[0], bath.n_env):
        raise ValueError(f"env_spins must have shape ({spins.shape[0]}, {bath.n_env}), got "
                         f"{tuple(env_spins.shape)}")
    n_hidden = params.n_units - N_INTERFACE
    if n_hidden < 1:
        raise ValueError(f"params must be a controller of >= 1 hidden unit plus 6 interface "
                         f"units, got {params.n_units} units")
    dev, dt = spins.device, spins.dtype
    c = torch.as_tensor(bath.interface_couplings(), dtype=dt, device=dev)
    w = torch.as_tensor(bath.ring(), dtype=dt, device=dev)
    x = spins[:, list(interface_units(n_hidden))]
    env = (-bath.env_field * env_spins.sum(1)
           - 0.5 * ((env_spins @ w) * env_spins).sum(1)
           - ((x @ c) * env_spins).sum(1))
    return energy(spins, params) + env


def joint_network(params: IsingParams, bath: SpinBathParams) -> IsingParams:
    """Agent + environment as ONE Ising network of N + M units (agent units first): h, J
    such that its energy is E_total ([`total_energy`][]), so that any backend of the
    ``"glauber"`` rule (numba included) samples the same Gibbs distribution, and its
    ``EnergyMoments`` give C(beta) = beta^2 Var(E_total) directly. The environment spins are
    then updated one at a time in the random order instead of all at the environment's slot:
    other dynamics, the same stationary distribution. Groups: the agent's, plus
    ``environment`` (units N .. N + M - 1)."""
    n, m = params.n_units, bath.n_env
    n_hidden = n - N_INTERFACE
    if n_hidden < 1:
        raise ValueError(f"params must be a controller of >= 1 hidden unit plus 6 interface "
                         f"units, got {params.n_units} units")
    b, dev, dt = params.batch_size, params.h.device, params.h.dtype
    iface = list(interface_units(n_hidden))
    c = torch.as_tensor(bath.interface_couplings(), dtype=dt, device=dev)
    w = torch.as_tensor(bath.ring(), dtype=dt, device=dev)
    h = torch.cat([params.h, torch.full((b, m), float(bath.env_field), dtype=dt, device=dev)], 1)
    J = torch.zeros(b, n + m, n + m, dtype=dt, device=dev)
    J[:, :n, :n] = params.J
    J[:, n:, n:] = w
    J[:, iface, n:] = c
    J[:, n:, iface] = c.T
    mask = torch.zeros(n + m, n + m, dtype=torch.bool)
    mask[:n, :n] = params.topology.coupling_mask
    mask[n:, n:] = torch.as_tensor(bath.ring() != 0)
    mask[iface, n:] = torch.as_tensor(bath.interface_couplings() != 0)
    mask[n:, iface] = mask[iface, n:].T
    groups = dict(params.topology.groups)
    groups["environment"] = tuple(range(n, n + m))
    groups["all"] = tuple(range(n + m))
    fmask = torch.cat([params.topology.field_mask, torch.zeros(m, dtype=torch.bool)])
    if bath.env_field != 0:
        fmask[n:] = True  # a nonzero field must sit where the topology allows one
    topo = Topology(mask, groups, fmask, ())
    return IsingParams(h, J, topo)


def _enumerate(params: IsingParams, bath: SpinBathParams) -> tuple[torch.Tensor, torch.Tensor]:
    n, m = params.n_units, bath.n_env
    if n + m > _EXACT_MAX_SPINS:
        raise ValueError(f"exact enumeration is limited to {_EXACT_MAX_SPINS} spins in all, "
                         f"got {n} agent + {m} environment spins")
    states = all_states(n + m, dtype=params.h.dtype, device=params.h.device)  # (S, N + M)
    energies = torch.stack([
        total_energy(states[:, :n], states[:, n:], params.select([b]).repeat(states.shape[0]),
                     bath) for b in range(params.batch_size)])              # (B, S)
    return states, energies


def exact_joint_distribution(params: IsingParams, bath: SpinBathParams,
                             beta: float = 1.0) -> torch.Tensor:
    """(B, 2^(N+M)) exp(-beta E_total) / Z over the joint states, in the order of
    ``model.exact.all_states(N + M)`` with the N agent spins first (their codes, as
    ``sampler.histograms.pack_states`` of ``cat([spins, env_spins], 1)``)."""
    _, energies = _enumerate(params, bath)
    return torch.softmax(-float(beta) * energies, dim=1)


def exact_heat_capacity(params: IsingParams, bath: SpinBathParams,
                        betas: torch.Tensor) -> torch.Tensor:
    """(B, G) C(beta) = beta^2 Var(E_total) of the whole system at each of ``betas`` (G,),
    by enumeration (N + M <= 22 spins)."""
    betas = torch.as_tensor(betas, dtype=params.h.dtype, device=params.h.device).reshape(-1)
    if bool((betas <= 0).any()):
        raise ValueError("betas must be > 0")
    _, energies = _enumerate(params, bath)
    p = torch.softmax(-betas[None, :, None] * energies[:, None, :], dim=2)   # (B, G, S)
    mean = (p * energies[:, None, :]).sum(2)
    var = (p * (energies[:, None, :] - mean[..., None]) ** 2).sum(2)
    return betas[None, :] ** 2 * var


# ----- the body's spec -------------------------------------------------------------------------
def spin_bath_spec(params: SpinBathParams | None = None, name: str = "spin-bath") -> EnvSpec:
    """An (unregistered) [`EnvSpec`][] of the spin bath with ``params`` as its only preset
    ("default"); 6 sensors and 6 motors, both the interface (train it with
    ``topology=spin_bath_topology``)."""
    params = SpinBathParams() if params is None else params
    if not isinstance(params, SpinBathParams):
        raise TypeError(f"params must be SpinBathParams, got {type(params).__name__}")
    return EnvSpec(name=name, module=SpinBathModule(params.n_env), params_type=SpinBathParams,
                   presets={"default": lambda: params}, default_preset="default",
                   n_sensors=N_INTERFACE, n_motors=N_INTERFACE, title="Spin bath",
                   goal="none (a Gibbs environment)")


def spin_bath_embodiment(n_hidden: int, params: SpinBathParams | None = None) -> Embodiment:
    """The spin bath as an [`Embodiment`][] of a controller with ``n_hidden`` hidden units:
    inputs on, and the environment reading, the six interface units
    ([`interface_units`][]), as ``spin_bath_topology(n_hidden)`` wires them."""
    params = SpinBathParams() if params is None else params
    module = SpinBathModule(params.n_env)
    iface = interface_units(n_hidden)
    return Embodiment(
        reset=lambda batch_size, generator, dtype: module.reset(params, batch_size, generator,
                                                                dtype=dtype),
        step=lambda state, action: module.step(state, action, params, check=False),
        sense=lambda state: module.sense(state, params),
        act=module.act,
        height=lambda state: module.height(state, params),
        sensor_units=iface, motor_units=iface, name=f"spin-bath-m{params.n_env}",
        goal_reached=lambda state: module.goal_reached(state, params))


#: the spin bath of M = 8 environment spins (not registered: see [`register`][])
SPEC = spin_bath_spec()


def register(replace: bool = True) -> EnvSpec:
    """Register [`SPEC`][] as ``"spin-bath"``, so that configurations and the command line
    can name it; returns it. ``replace``: allow registering it again."""
    return register_env(SPEC, replace=replace)
