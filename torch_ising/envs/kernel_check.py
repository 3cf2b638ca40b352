"""The parity check of a compiled body: its per-chain functions against its torch ones.

Nothing checks a body's compiled form ([`KernelBody`][torch_ising.sampler.kernel_body.KernelBody])
at run time: the compiled backends run what it says. [`check_kernel_body`][] is the check to
run once when writing one (the test suite runs it on every registered body): on many states
it compares the sensor inputs exactly, one step under each action -1, 0, +1 and the height to
``atol`` in float64, and the body's own motor decoder (if its module has ``act``) with the
library's on every motor pattern, which is the one the kernels use.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from torch_ising.envs.coding import decode_motors
from torch_ising.envs.registry import EnvSpec, get_env

__all__ = ["check_kernel_body", "kernel_check_states"]


def kernel_check_states(spec: EnvSpec, params: Any, n_states: int = 256, seed: int = 0
                        ) -> torch.Tensor:
    """float64 (M, D) states to compare on: ``n_states`` starts of ``reset``, the states of
    the same number of chains along a 64-step rollout of random actions, and (for a body with
    finite ``state_bounds``) ``n_states`` uniform states of the bounds widened by 10 % (the
    clipping and wrapping branches), with the corners of the box."""
    g = torch.Generator().manual_seed(seed)
    starts = spec.module.reset(params, n_states, g, dtype=torch.float64, device="cpu")
    rows = [starts]
    state = starts
    for _ in range(64):
        action = torch.randint(-1, 2, (n_states,), generator=g).to(torch.float64)
        state = spec.module.step(state, action, params)
        rows.append(state)
    bounds = getattr(spec.module, "state_bounds", None)
    if bounds is not None:
        low, high = (torch.as_tensor(np.asarray(b, dtype=np.float64)) for b in bounds(params))
        if torch.isfinite(low).all() and torch.isfinite(high).all():
            width = high - low
            u = torch.rand(n_states, spec.state_dim, generator=g, dtype=torch.float64)
            rows.append(low - 0.1 * width + 1.2 * width * u)
            corners = torch.tensor([[(c >> d) & 1 for d in range(spec.state_dim)]
                                    for c in range(2 ** min(spec.state_dim, 8))],
                                   dtype=torch.float64)
            rows.append(low + corners * width)
    return torch.cat(rows)


def _compiled(fn: Any) -> Any:
    from numba import njit
    from numba.core.registry import CPUDispatcher
    return fn if isinstance(fn, CPUDispatcher) else njit(fn)


def check_kernel_body(spec: EnvSpec | str, preset: str | None = None,
                      n_sensors: int | None = None, states: torch.Tensor | None = None,
                      atol: float = 1e-9) -> int:
    """Check ``spec``'s compiled form under ``preset`` against its torch functions; raises
    ValueError naming the first function that disagrees (and the state), returns the number
    of states compared. Needs numba.

    ``states``: float64 (M, D) states to compare on (default [`kernel_check_states`][]).
    Sensor inputs must be equal; a step under each action -1, 0, +1 and the height must agree
    to ``atol`` (float64: cos/sin may round differently); the module's ``act`` (if any) must
    equal the library's motor decoder, the kernels', on all 2^n_motors motor patterns.
    """
    spec = get_env(spec)
    params = spec.params(preset)
    form = spec.kernel_form(params, n_sensors)
    if form is None:
        raise ValueError(f"env {spec.name!r} has no compiled form under preset "
                         f"{preset or spec.default_preset!r}")
    rows = (kernel_check_states(spec, params) if states is None
            else states.detach().to(torch.float64).cpu())
    if rows.ndim != 2 or rows.shape[1] != form.state_dim:
        raise ValueError(f"states must be (M, {form.state_dim}), got {tuple(rows.shape)}")
    p = np.array(form.constants)
    step, sense, height = (_compiled(f) for f in (form.body.step, form.body.sense,
                                                  form.body.height))
    numpy_rows = rows.numpy()

    def fail(what: str, r: int, theirs: Any, ours: Any) -> ValueError:
        return ValueError(f"env {spec.name!r}: the compiled {what} disagrees with the torch "
                          f"one at state {numpy_rows[r].tolist()}: torch {theirs}, compiled "
                          f"{ours}")

    theirs = spec.sense(rows, params, form.n_sensors).to(torch.float64).numpy()
    out = np.empty(form.n_sensors)
    for r in range(numpy_rows.shape[0]):
        sense(numpy_rows[r].copy(), p, out)
        if not np.array_equal(out, theirs[r]):
            raise fail("sense", r, theirs[r].tolist(), out.tolist())
    for a in (-1.0, 0.0, 1.0):
        stepped = spec.module.step(rows, torch.full((rows.shape[0],), a, dtype=torch.float64),
                                   params).numpy()
        for r in range(numpy_rows.shape[0]):
            ours = numpy_rows[r].copy()
            step(ours, a, p)
            if not np.allclose(ours, stepped[r], rtol=0.0, atol=atol):
                raise fail(f"step (action {a:+.0f})", r, stepped[r].tolist(), ours.tolist())
    heights = spec.module.height(rows, params).to(torch.float64).numpy()
    for r in range(numpy_rows.shape[0]):
        y = height(numpy_rows[r].copy(), p)
        if not abs(y - heights[r]) <= atol:
            raise fail("height", r, float(heights[r]), y)
    act = getattr(spec.module, "act", None)
    if act is not None:
        m = spec.n_motors
        patterns = torch.tensor([[1.0 if (c >> q) & 1 else -1.0 for q in range(m)]
                                 for c in range(2 ** m)], dtype=torch.float64)
        if not torch.equal(act(patterns).to(torch.float64), decode_motors(patterns)):
            raise ValueError(f"env {spec.name!r}: its module's act is not the library's motor "
                             f"decoder (envs.coding.decode_motors), which the kernels use")
    return int(numpy_rows.shape[0])
