"""The fused numba kernel for a user's body
([`KernelBody`][torch_ising.envs.kernel_body.KernelBody]).

The built-in kernel (`_sweep_kernels`) branches on an integer env kind over the built-in
physics and is cached on disk. A user's body cannot be added to that branch without
recompiling the cached kernel, and numba caches neither closures nor functions taking other
compiled functions as arguments (checked with numba 0.68: a cache miss on every process). So
the kernel of a body is *generated*: the source of ``run_chain`` and ``run_kernel`` with the
environment slot's calls (the built-in step, speed binning and height) replaced by the body's
``step`` / ``sense`` / ``height``, compiled once per body per process ([`body_kernel`][]).
Everything else, the random streams, thresholds, statistics, histograms and codes, is the
built-in kernel's code, so a body runs exactly as the built-ins do; ``_ANCHORS`` are the lines
replaced, and generation fails loudly (never silently runs built-in physics) if one is missing.

[`body_environment`][] is the user-body half of ``numba_cpu.kernel_environment``: it packs
the constants and checks the compiled functions against the body's torch ones.
"""

from __future__ import annotations

import inspect
import textwrap
import threading
from typing import Any

import numpy as np
import torch

from torch_ising.envs.kernel_body import KernelBody

from torch_ising.sampler.backends import _env_kernels as ek
from torch_ising.sampler.backends import _sweep_kernels as sk

__all__ = ["body_kernel", "body_functions", "body_environment", "BODY_KIND"]

#: the env kind passed to a generated kernel: any value >= 0 makes a sweep N + 1 slots long;
#: the generated code never branches on it.
BODY_KIND = 0

# (line of run_chain, its replacement): the environment slot and the height of a sweep.
_ANCHORS = (
    ("    s, I = s_all[b], I_all[b]\n",
     "    s, I = s_all[b], I_all[b]\n    sensed = np.empty(sensor_units.shape[0])\n"),
    ("ek.env_step(env_kind, env_all[b], a, env_p)", "_body_step(env_all[b], a, env_p)"),
    ("kbin = ek.speed_bin(ek.env_speed(env_kind, env_all[b]), speed_edges)",
     "_body_sense(env_all[b], env_p, sensed)"),
    ("new_input = ek.encode_bit(kbin, q, n_bits)", "new_input = sensed[q]"),
    ("y = ek.env_height(env_kind, env_all[b], height_offset, height_scale)",
     "y = _body_height(env_all[b], env_p)"),
)

_CACHE: dict[int, tuple[KernelBody, Any, tuple]] = {}  # id(body) -> (body, kernel, functions)
_FUNCTIONS: dict[int, tuple[KernelBody, tuple]] = {}   # id(body) -> (body, compiled functions)
_LOCK = threading.RLock()  # body_kernel -> _generate -> body_functions take it again


def _jitted(fn: Any) -> Any:
    """``fn`` as a numba dispatcher (plain functions are compiled, dispatchers kept)."""
    from numba import njit
    from numba.core.registry import CPUDispatcher
    return fn if isinstance(fn, CPUDispatcher) else njit(fn)


def _source(fn: Any) -> str:
    """The ``def`` of a kernel function, without its decorator."""
    src = textwrap.dedent(inspect.getsource(fn.py_func))
    return src[src.index("def "):]


def body_functions(body: KernelBody) -> tuple:
    """The body's (step, sense, height) as numba dispatchers (cheap: compiled on first call)."""
    with _LOCK:
        hit = _FUNCTIONS.get(id(body))
        if hit is None or hit[0] is not body:
            hit = _FUNCTIONS[id(body)] = (body, tuple(_jitted(f) for f in
                                                      (body.step, body.sense, body.height)))
    return hit[1]


def _generate(body: KernelBody) -> tuple[Any, tuple]:
    from numba import njit
    step, sense, height = body_functions(body)
    chain = _source(sk.run_chain)
    for old, new in _ANCHORS:
        if chain.count(old) != 1:
            raise RuntimeError(f"cannot generate a body kernel: _sweep_kernels.run_chain no "
                               f"longer contains {old.strip()!r} once (update "
                               f"backends/body_kernels._ANCHORS)")
        chain = chain.replace(old, new)
    namespace = dict(vars(sk), _body_step=step, _body_sense=sense, _body_height=height)
    exec(compile(chain, f"<run_chain of body {id(body):#x}>", "exec"), namespace)
    namespace["run_chain"] = njit(error_model="numpy")(namespace["run_chain"])
    exec(compile(_source(sk.run_kernel), f"<run_kernel of body {id(body):#x}>", "exec"),
         namespace)
    kernel = njit(parallel=True)(namespace["run_kernel"])
    return kernel, (step, sense, height)


def body_kernel(body: KernelBody) -> tuple[Any, tuple]:
    """(run_kernel of ``body``, its compiled (step, sense, height)), generated on first use.

    The kernel has ``_sweep_kernels.run_kernel``'s signature; pass ``env_kind=BODY_KIND``, the
    packed constants as ``env_p`` and any float64 array as ``speed_edges`` (unused).
    """
    with _LOCK:
        hit = _CACHE.get(id(body))
        if hit is None or hit[0] is not body:
            kernel, fns = _generate(body)
            hit = _CACHE[id(body)] = (body, kernel, fns)
    return hit[1], hit[2]


def _f64(x: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(x.detach().to(torch.float64).cpu().numpy())


def body_environment(embodiment: Any, env_state: torch.Tensor, check_height: bool,
                     environment_type: type) -> Any:
    """``environment_type`` (numba_cpu.KernelEnvironment) for an embodiment whose
    ``kernel_spec`` holds {"body": KernelBody, "env_params": params}, or None when the compiled
    functions disagree with the embodiment's torch callables on (up to 8 rows of) env_state:
    sensor inputs exactly, one step under each action -1, 0, +1 (to 1e-9 in float64, 1e-4
    otherwise), the motor decoder on every pattern, and the height if ``check_height``."""
    spec = embodiment.kernel_spec
    body = spec["body"]
    n_sensors, n_motors = len(embodiment.sensor_units), len(embodiment.motor_units)
    if not 1 <= n_motors <= 8 or n_sensors < 1:
        return None
    packed = body.packed(spec.get("env_params"))
    step, sense, height = body_functions(body)
    try:
        # the functions first (a second or so to compile): only a body that passes the probe
        # pays for generating its kernel
        if not _probe(embodiment, env_state, check_height, packed, step, sense, height,
                      n_sensors, n_motors):
            return None
        kernel, _ = body_kernel(body)
    except Exception as exc:  # numba's typing errors: say which body, keep numba's message
        from numba.core.errors import NumbaError
        if not isinstance(exc, NumbaError):
            raise
        raise TypeError(f"the KernelBody of {embodiment.name!r} does not compile with numba "
                        f"(see envs.kernel_body for the signatures): {exc}") from exc
    # speed_edges is unused by a body kernel; a (1,) array keeps its type that of the built-ins
    return environment_type(BODY_KIND, packed, n_sensors, np.zeros(1), 0.0, 1.0, run=kernel)


def _probe(embodiment: Any, env_state: torch.Tensor, check_height: bool, packed: np.ndarray,
           step: Any, sense: Any, height: Any, n_sensors: int, n_motors: int) -> bool:
    """Whether the compiled functions agree with the embodiment (see body_environment)."""
    probe = env_state[:8].detach()
    tol = 1e-9 if probe.dtype == torch.float64 else 1e-4
    rows = _f64(probe)
    out = np.empty(n_sensors)
    mine = np.empty((rows.shape[0], n_sensors))
    for r in range(rows.shape[0]):
        sense(rows[r].copy(), packed, out)
        mine[r] = out
    theirs = embodiment.sense(probe).detach().cpu().numpy().astype(np.float64)
    if theirs.shape != mine.shape or not np.array_equal(theirs, mine):
        return False
    for a in (-1.0, 0.0, 1.0):
        stepped = embodiment.step(probe, torch.full((probe.shape[0],), a, dtype=probe.dtype,
                                                    device=probe.device))
        ours = rows.copy()
        for r in range(ours.shape[0]):
            step(ours[r], a, packed)
        if not np.allclose(stepped.detach().cpu().numpy(), ours, rtol=0.0, atol=tol):
            return False
    patterns = np.array([[1.0 if (c >> q) & 1 else -1.0 for q in range(n_motors)]
                         for c in range(2 ** n_motors)])
    acts = embodiment.act(torch.from_numpy(patterns).to(probe.device, probe.dtype))
    units = np.arange(n_motors, dtype=np.int64)
    if any(float(acts[c]) != ek.decode_motors(patterns[c], units) for c in range(2 ** n_motors)):
        return False
    if check_height:
        ys = np.array([height(rows[r].copy(), packed) for r in range(rows.shape[0])])
        if not np.allclose(embodiment.height(probe).detach().cpu().numpy(), ys, rtol=0.0,
                           atol=tol):
            return False
    return True
