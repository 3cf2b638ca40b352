"""Tensor-level sampling for tests: many sweeps through the one core, accumulators given.

The library samples through :func:`torch_ising.sampler.core.run` only; these two helpers let a
test pass tensors and the accumulators it holds (``SweepStatistics``, ``BehaviourStatistics``)
in one line, so the many backend-parity tests stay short.
"""

from __future__ import annotations

import torch

from torch_ising.sampler.core import Chains, run
from torch_ising.sampler.recorders import Behaviour, EnergyMoments, Moments, Recording


def _recording(statistics, behaviour) -> Recording | None:
    if statistics is None and behaviour is None:
        return None
    recorders: list = []
    b = n = 0
    if statistics is not None:
        recorders += [Moments(statistics.sum_ss is not None), EnergyMoments()]
        b, n = statistics.batch_size, statistics.n_units
    if behaviour is not None:
        recorders.append(Behaviour())
        b = b or behaviour.sum_height.shape[0]
    return Recording(tuple(recorders), b, n, statistics=statistics, behaviour=behaviour)


def sweeps(state: torch.Tensor, params, beta, generator: torch.Generator, n_sweeps: int, *,
           field=None, clamped=None, statistics=None, backend: str = "auto", rule=None,
           progress: bool = False) -> torch.Tensor:
    """``n_sweeps`` sweeps of isolated chains state (B, N); returns the new state."""
    return run(Chains(state, generator, field=field), params, beta, n_sweeps, clamped=clamped,
               recording=_recording(statistics, None), rule=rule, backend=backend,
               progress=progress).spins


def embodied_sweeps(state, env_state, field, params, beta, generator, n_sweeps, embodiment, *,
                    statistics=None, behaviour=None, backend: str = "auto",
                    progress: bool = False):
    """``n_sweeps`` embodied sweeps; returns (state, env_state, field)."""
    out = run(Chains(state, generator, env_state, field), params, beta, n_sweeps,
              embodiment=embodiment, recording=_recording(statistics, behaviour),
              backend=backend, progress=progress)
    return out.spins, out.env_state, out.field
