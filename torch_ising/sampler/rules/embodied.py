"""The embodied sweep of [protocol: embodied agents][embodied-agents]: a controller and its
environment updated in one random order.

Each chain's sweep is its own random order over N + 1 slots: the N units and one environment
step. At the environment's slot the environment advances one step with the action decoded from
the current motor spins, and the sensor inputs are recomputed from the new environment state.
Sensor inputs enter the local field as an external input I (so beta scales them too).

An [`Embodiment`][] bundles the environment as plain callables over a batched state tensor,
so any environment (the ones in `envs`, or a user's) plugs in. The eager code here is the
readable reference; compiled backends must reproduce it exactly given the same draws.

Random draws per sweep, from the chain's generator, in this order:
``order = argsort(rand(B, N + 1, float64))`` and ``uniforms = rand(B, N + 1, dtype)``;
slot value N in ``order`` is the environment step (its uniform is unused).
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Callable

import torch

from torch_ising._utils.validation import check_beta, check_generator, check_spins
from torch_ising.model.params import IsingParams
from torch_ising.sampler.kernel_body import KernelForm
from torch_ising.sampler.rules.glauber import draw_sweep_randomness

__all__ = ["Embodiment", "embodied_sweep_with_randomness", "embodied_sweep"]


@dataclass(frozen=True)
class Embodiment:
    """An environment as seen by a controller, batched over B chains.

    Attributes:
        reset: ``(batch_size, generator, dtype) -> env_state (B, D)`` random initial conditions.
        step: ``(env_state (B, D), action (B,)) -> env_state (B, D)``.
        sense: ``env_state (B, D) -> inputs (B, n_sensors)``, the sensor inputs I.
        act: ``motor_spins (B, n_motors) -> action (B,)``.
        height: ``env_state (B, D) -> (B,)``, the behavioural quantity logged (paper's y).
        sensor_units: indices of the units that receive ``sense``'s inputs, in order.
        motor_units: indices of the units read by ``act``, in order.
        name: a label for files and logs.
        kernel: the body's compiled form
        ([`KernelForm`][torch_ising.sampler.kernel_body.KernelForm]:
            per-chain functions and their constants) for the compiled backends, or None (the
            environment runs on the eager backend). It must describe the callables above:
            nothing checks it at run time (``torch_ising.envs.check_kernel_body`` does, once).
        goal_reached: ``env_state (B, D) -> (B,) bool``, the body's task success (the
            registered body's ``goal_reached`` under the embodiment's preset), or None when
            the environment defines no goal.
    """

    reset: Callable[[int, torch.Generator, torch.dtype], torch.Tensor]
    step: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    sense: Callable[[torch.Tensor], torch.Tensor]
    act: Callable[[torch.Tensor], torch.Tensor]
    height: Callable[[torch.Tensor], torch.Tensor]
    sensor_units: tuple[int, ...]
    motor_units: tuple[int, ...]
    name: str = "environment"
    kernel: KernelForm | None = None
    goal_reached: Callable[[torch.Tensor], torch.Tensor] | None = None

    def __post_init__(self) -> None:
        if self.kernel is not None and not isinstance(self.kernel, KernelForm):
            raise TypeError(f"Embodiment.kernel must be a KernelForm or None, got "
                            f"{type(self.kernel).__name__}")

    def input_field(self, env_state: torch.Tensor, n_units: int) -> torch.Tensor:
        """External input I (B, N): ``sense(env_state)`` on the sensor units, 0 elsewhere."""
        inputs = self.sense(env_state)
        field = torch.zeros(env_state.shape[0], n_units, dtype=inputs.dtype,
                            device=inputs.device)
        field[:, list(self.sensor_units)] = inputs
        return field


def embodied_sweep_with_randomness(state: torch.Tensor, env_state: torch.Tensor,
                                   field: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                                   order: torch.Tensor, uniforms: torch.Tensor,
                                   embodiment: Embodiment
                                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One embodied sweep with given draws (no validation).

    Shapes: state (B, N), env_state (B, D), field (B, N) current sensor input, beta (B,),
    order (B, N + 1) int64 permutations of 0..N, uniforms (B, N + 1).
    Returns (state, env_state, field) after the sweep; inputs are not modified.
    """
    s, env, I = state.clone(), env_state.clone(), field.clone()
    b, n = s.shape
    batch = torch.arange(b, device=s.device)
    sensors = list(embodiment.sensor_units)
    motors = list(embodiment.motor_units)
    two_beta = 2.0 * beta
    for k in range(n + 1):
        slot = order[:, k]
        env_turn = slot == n
        i = slot.clamp(max=n - 1)
        H = params.h[batch, i] + I[batch, i] + (params.J[batch, i, :] * s).sum(-1)
        up = uniforms[:, k] < torch.sigmoid(two_beta * H)
        new = torch.where(up, 1.0, -1.0).to(s.dtype)
        s[batch, i] = torch.where(env_turn, s[batch, i], new)
        if bool(env_turn.any()):
            stepped = embodiment.step(env, embodiment.act(s[:, motors]))
            env = torch.where(env_turn.unsqueeze(1), stepped, env)
            I[:, sensors] = torch.where(env_turn.unsqueeze(1), embodiment.sense(env),
                                        I[:, sensors])
    return s, env, I


def embodied_sweep(state: torch.Tensor, env_state: torch.Tensor, field: torch.Tensor,
                   params: IsingParams, beta: torch.Tensor | float, generator: torch.Generator,
                   embodiment: Embodiment) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One embodied sweep of B chains: ``(state, env_state, field) -> same``, shapes as above."""
    check_spins("state", state, params.batch_size, params.n_units, params.h)
    beta = check_beta(beta, params.batch_size, params.h)
    check_generator(generator, state.device)
    if env_state.ndim != 2 or env_state.shape[0] != params.batch_size:
        raise ValueError(f"env_state must have shape ({params.batch_size}, D), got "
                         f"{tuple(env_state.shape)}")
    if field.shape != state.shape:
        raise ValueError(f"field must have shape {tuple(state.shape)}, got {tuple(field.shape)}")
    order, uniforms = draw_sweep_randomness(params.batch_size, params.n_units + 1, generator,
                                            params.dtype)
    return embodied_sweep_with_randomness(state, env_state, field, params, beta, order,
                                          uniforms, embodiment)
