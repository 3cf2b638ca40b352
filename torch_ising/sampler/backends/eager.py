"""The eager ``"torch"`` backend: every rule as a loop over its readable sweep, on any device.

It is the reference the compiled backends are checked against and the fallback for what they
cannot run (a user's body without a compiled form, a device without a compiled backend). Its
random draws are those its rule's module documents, from the chains' generator.
"""

from __future__ import annotations

import torch
from tqdm.auto import tqdm

from torch_ising.model.energy import energy
from torch_ising.model.params import IsingParams
from torch_ising.sampler.rules.block_gibbs import block_sweep, class_blocks, colour_classes
from torch_ising.sampler.rules.embodied import Embodiment, embodied_sweep_with_randomness
from torch_ising.sampler.rules.glauber import draw_sweep_randomness, sweep_with_randomness
from torch_ising.sampler.statistics import BehaviourStatistics, SweepStatistics

__all__ = ["glauber_sweeps", "embodied_sweeps", "block_gibbs_sweeps"]


def glauber_sweeps(state: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                   generator: torch.Generator, n_sweeps: int, field: torch.Tensor | None,
                   clamped: torch.Tensor | None, statistics: SweepStatistics | None,
                   progress: bool = False) -> torch.Tensor:
    """``n_sweeps`` sequential Glauber sweeps of state (B, N); statistics take every sweep."""
    for _ in tqdm(range(n_sweeps), disable=not progress, desc="sweeps", leave=False):
        order, uniforms = draw_sweep_randomness(state.shape[0], state.shape[1], generator,
                                                state.dtype)
        state = sweep_with_randomness(state, params, beta, order, uniforms, field, clamped)
        if statistics is not None:
            statistics.update(state, energy(state, params, field))
    return state


def embodied_sweeps(state: torch.Tensor, env_state: torch.Tensor, field: torch.Tensor,
                    params: IsingParams, beta: torch.Tensor, generator: torch.Generator,
                    n_sweeps: int, embodiment: Embodiment,
                    statistics: SweepStatistics | None,
                    behaviour: BehaviourStatistics | None, progress: bool = False
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``n_sweeps`` embodied sweeps: state (B, N), env_state (B, D), field (B, N) after them;
    any embodiment. Recorded energies include the sensor input."""
    for _ in tqdm(range(n_sweeps), disable=not progress, desc="sweeps", leave=False):
        order, uniforms = draw_sweep_randomness(state.shape[0], state.shape[1] + 1, generator,
                                                state.dtype)
        state, env_state, field = embodied_sweep_with_randomness(
            state, env_state, field, params, beta, order, uniforms, embodiment)
        if statistics is not None:
            statistics.update(state, energy(state, params, field))
        if behaviour is not None:
            behaviour.update(embodiment.height(env_state))
    return state, env_state, field


def block_gibbs_sweeps(state: torch.Tensor, params: IsingParams, beta: torch.Tensor,
                       generator: torch.Generator, n_sweeps: int, field: torch.Tensor | None,
                       clamped: torch.Tensor | None, statistics: SweepStatistics | None,
                       progress: bool = False) -> torch.Tensor:
    """``n_sweeps`` colour-class sweeps of state (B, N); the classes and their coupling rows
    are gathered once per call."""
    blocks = class_blocks(params, field, colour_classes(params.topology), state.device)
    two_beta = (2.0 * beta).unsqueeze(1)
    for _ in tqdm(range(n_sweeps), disable=not progress, desc="sweeps", leave=False):
        state = block_sweep(state, two_beta, generator, blocks, clamped)
        if statistics is not None:
            statistics.update(state, energy(state, params, field))
    return state
