"""The entry points as they were before the one sampler core (commit c60261c), kept only so
``bench_sweeps.py`` can time old against new in one run (issue 14 asks speed to stay within
5%). Not used by the library."""

from __future__ import annotations

from torch_ising.sampler.registry import select_backend
from torch_ising.sampler.rules.embodied import _torch_embodied_backend
from torch_ising.model.energy import check_field
from torch_ising.sampler.rules.glauber import check_clamped
from torch_ising._utils.validation import check_beta, check_generator, check_spins


def old_run_sweeps(state, params, beta, generator, n_sweeps, *, field=None, clamped=None,
                   statistics=None, backend="torch", progress=False):
    check_spins("state", state, params.batch_size, params.n_units, params.h)
    beta = check_beta(beta, params.batch_size, params.h)
    check_generator(generator, state.device)
    check_field(field, params)
    clamped = check_clamped(clamped, params.n_units, state.device)
    if isinstance(n_sweeps, bool) or not isinstance(n_sweeps, int) or n_sweeps < 0:
        raise ValueError(f"n_sweeps must be an int >= 0, got {n_sweeps!r}")
    if statistics is not None and (statistics.batch_size, statistics.n_units) != tuple(state.shape):
        raise ValueError("statistics were made for another batch size or number of units")
    chosen = select_backend(backend, "isolated", state.device)
    return chosen.isolated(state, params, beta, generator, n_sweeps, field, clamped, statistics,
                           progress=progress)


def old_run_embodied_sweeps(state, env_state, field, params, beta, generator, n_sweeps,
                            embodiment, *, statistics=None, behaviour=None, backend="torch",
                            progress=False):
    check_spins("state", state, params.batch_size, params.n_units, params.h)
    beta = check_beta(beta, params.batch_size, params.h)
    check_generator(generator, state.device)
    if isinstance(n_sweeps, bool) or not isinstance(n_sweeps, int) or n_sweeps < 0:
        raise ValueError(f"n_sweeps must be an int >= 0, got {n_sweeps!r}")
    if env_state.ndim != 2 or env_state.shape[0] != params.batch_size:
        raise ValueError(f"env_state must have shape ({params.batch_size}, D), got "
                         f"{tuple(env_state.shape)}")
    if field.shape != state.shape:
        raise ValueError(f"field must have shape {tuple(state.shape)}, got {tuple(field.shape)}")
    chosen = select_backend(backend, "embodied", state.device)
    out = chosen.embodied(state, env_state, field, params, beta, generator, n_sweeps,
                          embodiment, statistics, behaviour, progress=progress)
    if out is NotImplemented:
        out = _torch_embodied_backend(state, env_state, field, params, beta, generator,
                                      n_sweeps, embodiment, statistics, behaviour, progress)
    return out


def old_session_sweep(session, state) -> None:
    """What the old ``SweepRecorder.sweep`` did per sweep on the kernel path."""
    if state is None:
        raise ValueError("call reset() before sweep()")
    session.step()
