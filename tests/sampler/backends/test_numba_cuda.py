"""The "numba-cuda" backend: under numba's CUDA simulator (a subprocess, any machine) it follows
the CPU kernel trajectory for trajectory and the eager path given the same draws; its kernel
compiles for a real device where NVVM is installed; on a GPU it samples the exact distribution."""

from __future__ import annotations

import ast
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tests._support.sampling import embodied_sweeps, sweeps

pytest.importorskip("numba")

REPO = Path(__file__).resolve().parents[3]
CASES = REPO / "tests" / "_support" / "cuda_sim_cases.py"
CASE_NAMES = [node.name for node in ast.parse(CASES.read_text()).body
              if isinstance(node, ast.FunctionDef) and node.name.startswith("case_")]
GPU = torch.cuda.is_available()
needs_gpu = pytest.mark.skipif(not GPU, reason="needs a CUDA device")


def _subprocess_env(**extra: str) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def simulator_results(tmp_path_factory) -> dict:
    """Every case of cuda_sim_cases.py, run once in a simulator subprocess."""
    out = tmp_path_factory.mktemp("cudasim") / "results.json"
    proc = subprocess.run([sys.executable, str(CASES), str(out)], cwd=REPO,
                          env=_subprocess_env(NUMBA_ENABLE_CUDASIM="1"), capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(out.read_text())


@pytest.mark.parametrize("case", CASE_NAMES)
def test_under_the_simulator(simulator_results: dict, case: str) -> None:
    assert case in simulator_results
    failure = simulator_results[case]
    assert failure is None, failure


def test_not_registered_without_a_device() -> None:
    from torch_ising.sampler.registry import auto_backend_name, backend_names
    if GPU:
        pytest.skip("a CUDA device is present")
    assert "numba-cuda" not in backend_names()
    assert auto_backend_name(torch.device("cuda")) == "torch"


_PTX_SCRIPT = r"""
import importlib.util, sys, types
if importlib.util.find_spec("numba_cuda") is None:
    print("NO-TOOLKIT: the numba-cuda package is not installed")
    sys.exit(0)
import numpy as np, numba
from numba import cuda
if not cuda.is_available():  # compile for an H100 without a driver: tell numba the device
    import numba.cuda.dispatcher as d
    d.get_current_device = lambda: types.SimpleNamespace(compute_capability=(9, 0))
from tests._support.cuda_sim_cases import _kernel_args
from torch_ising.sampler.backends import _cuda_kernels as ck
from torch_ising.sampler.backends._rng import seed_states
b, n = 3, 7
z = np.zeros
args = _kernel_args(z((b, n)), z((b, n, n)), z((b, n)), z((b, n)), z(b), z(n, np.bool_), 2,
                    seed_states(0, b), True)
args += (z((b, n)), z((b, n)), z((b, n), np.int32), z((b, n)), z((b, n), np.uint64))
try:
    ptx, _ = cuda.compile_ptx(ck.sweep_kernel.py_func, tuple(numba.typeof(a) for a in args),
                              cc=(9, 0))
except Exception as err:  # only a missing NVVM / NVRTC is a reason to skip
    text = repr(err)
    if not any(k in text.lower() for k in ("nvvm", "nvrtc", "libdevice", "cudasupporterror")):
        raise
    print("NO-TOOLKIT", text[:300])
    sys.exit(0)
assert "popc" in ptx  # the packed-word statistics use the population count instruction
print("PTX-OK", len(ptx))
"""


def test_kernel_compiles_for_a_device() -> None:
    """Real (not simulated) compilation of the kernel to PTX for sm_90 with the numba-cuda
    package: checks that the @njit functions it reuses are valid device code. Skips without
    numba-cuda or NVVM."""
    proc = subprocess.run([sys.executable, "-c", _PTX_SCRIPT], cwd=REPO, env=_subprocess_env(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    if "NO-TOOLKIT" in proc.stdout:
        pytest.skip(f"no CUDA toolkit for numba here: {proc.stdout.strip()[:200]}")
    assert "PTX-OK" in proc.stdout


# ----- on a GPU ----------------------------------------------------------------------------
CHAINS = 12000  # independent chains per beta
BETAS = (0.5, 1.0, 2.0)


def _tv_bound(p: torch.Tensor, m: int) -> float:
    # i.i.d. final states of independent chains: E[TV] <= mu, sd(TV) <= 0.5 / sqrt(M).
    return float(0.5 * torch.sqrt(p * (1 - p) / m).sum()) + 5 * 0.5 / math.sqrt(m)


@needs_gpu
def test_registered_as_cuda_default() -> None:
    from torch_ising.sampler.registry import auto_backend_name, backend_names
    assert auto_backend_name(torch.device("cuda")) == "numba-cuda"
    assert auto_backend_name(torch.device("cuda"), "embodied") == "numba-cuda"
    assert "numba-cuda" in backend_names("embodied")


@needs_gpu
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("inputs", [False, True])
def test_cuda_equilibrium_matches_exact_enumeration(dtype: torch.dtype, inputs: bool) -> None:
    from torch_ising.model.exact import exact_statistics
    from torch_ising.sampler.rules.glauber import random_state
    from torch_ising.model.params import IsingParams
    from torch_ising.sampler.statistics import SweepStatistics
    from torch_ising.model.topology import fully_connected
    n, dev = 7, torch.device("cuda")
    g = torch.Generator(device=dev).manual_seed(200 + 10 * inputs)
    model = IsingParams.random(1, fully_connected(n), g, field_scale=0.5, coupling_scale=0.5,
                               dtype=dtype)
    m = CHAINS * len(BETAS)
    params = model.repeat(m)
    beta = torch.tensor(BETAS, dtype=dtype, device=dev).repeat_interleave(CHAINS)
    field = clamped = None
    state = random_state(m, n, g, dtype)
    if inputs:
        field = (0.7 * torch.randn(1, n, generator=g, dtype=torch.float64, device=dev)
                 ).to(dtype).expand(m, n)
        clamped = torch.zeros(n, dtype=torch.bool, device=dev)
        clamped[[1, n - 1]] = True
        state[:, 1], state[:, n - 1] = 1.0, -1.0
    free = torch.ones(n, dtype=torch.bool, device=dev) if clamped is None else ~clamped
    state = sweeps(state, params, beta, g, 25, field=field, clamped=clamped,
                       backend="numba-cuda")
    stats = SweepStatistics(m, n, dev)
    state = sweeps(state, params, beta, g, 10, field=field, clamped=clamped,
                       statistics=stats, backend="numba-cuda")
    assert state.device.type == "cuda" and state.dtype == dtype
    exact = exact_statistics(model.repeat(len(BETAS)).to(dtype=torch.float64),
                             torch.tensor(BETAS, dtype=torch.float64, device=dev),
                             field=None if field is None else field[:3].double(),
                             clamped=clamped, clamped_state=state[:3].double(),
                             return_probabilities=True)
    bits = (state[:, free] > 0).to(torch.int64)
    codes = bits @ (2 ** torch.arange(bits.shape[1] - 1, -1, -1, device=dev))
    tol = 5 / math.sqrt(CHAINS)
    for k in range(len(BETAS)):
        chains = slice(k * CHAINS, (k + 1) * CHAINS)
        p = exact.probabilities[k].to(dev)
        counts = torch.bincount(codes[chains], minlength=p.numel()).double()
        assert float(0.5 * (counts / CHAINS - p).abs().sum()) < _tv_bound(p, CHAINS)
        assert (stats.means[chains].mean(0) - exact.means[k].to(dev)).abs().max() < tol
        assert (stats.correlations[chains].mean(0)
                - exact.correlations[k].to(dev)).abs().max() < tol


@needs_gpu
def test_cuda_clamped_input_environment_matches_exact_enumeration() -> None:
    """A Mountain Car that cannot move (force = gravity = 0, v = 0) feeds a constant input: the
    embodied kernel must sample the network's Boltzmann distribution with that input."""
    import dataclasses

    from torch_ising.agents.embodied import make_embodiment
    from torch_ising.model.exact import exact_statistics
    from torch_ising.sampler.rules.glauber import random_state
    from torch_ising.model.params import IsingParams
    from torch_ising.model.topology import embodied
    from torch_ising.envs.registry import get_env
    emb = make_embodiment("mountain-car", n_hidden=1)
    still = dataclasses.replace(get_env("mountain-car").params("paper"), force=0.0,
                                gravity=0.0)
    import torch_ising.envs.mountain_car as mc
    emb = dataclasses.replace(
        emb, step=lambda e, a: mc.step(e, a, still, check=False),
        kernel=get_env("mountain-car").kernel_form(still, 4))
    top, dev = embodied(1), torch.device("cuda")
    n, m = top.n_units, CHAINS * len(BETAS)
    g = torch.Generator(device=dev).manual_seed(21)
    model = IsingParams.random(1, top, g, field_scale=0.5, coupling_scale=0.5)
    params = model.repeat(m)
    beta = torch.tensor(BETAS, dtype=torch.float64, device=dev).repeat_interleave(CHAINS)
    env_state = emb.reset(m, g, torch.float64)
    env_state[:, 1] = 0.0
    field = torch.zeros(m, n, dtype=torch.float64, device=dev)
    state = random_state(m, n, g, torch.float64)
    state, env_after, field = embodied_sweeps(state, env_state, field, params, beta, g, 30,
                                                  emb, backend="numba-cuda")
    assert torch.equal(env_after, env_state)
    exact = exact_statistics(model.repeat(3), torch.tensor(BETAS, dtype=torch.float64,
                                                           device=dev),
                             field=field[:3], return_probabilities=True)
    codes = (state > 0).to(torch.int64) @ (2 ** torch.arange(n - 1, -1, -1, device=dev))
    for k in range(len(BETAS)):
        p = exact.probabilities[k].to(dev)
        counts = torch.bincount(codes[k * CHAINS:(k + 1) * CHAINS], minlength=p.numel())
        assert float(0.5 * (counts.double() / CHAINS - p).abs().sum()) < _tv_bound(p, CHAINS)


@needs_gpu
def test_cuda_given_draws_follow_the_eager_cuda_sweep() -> None:
    from torch_ising.sampler.backends import numba_cuda as nc
    from torch_ising.sampler.rules.glauber import (
        draw_sweep_randomness,
        random_state,
        sweep_with_randomness,
    )
    from torch_ising.model.params import IsingParams
    from torch_ising.model.topology import fully_connected
    b, n, t, dev = 64, 13, 20, torch.device("cuda")
    g = torch.Generator(device=dev).manual_seed(3)
    params = IsingParams.random(b, fully_connected(n), g)
    state = random_state(b, n, g)
    beta = torch.ones(b, dtype=torch.float64, device=dev)
    s, orders, uniforms = state, [], []
    for _ in range(t):
        order, u = draw_sweep_randomness(b, n, g, torch.float64)
        orders.append(order)
        uniforms.append(u)
        s = sweep_with_randomness(s, params, beta, order, u)
    out = nc.numba_cuda_sweeps_with_randomness(state, params, beta, torch.stack(orders),
                                               torch.stack(uniforms))
    assert out.device.type == "cuda"
    # exp on the GPU may round differently from torch's: a spin whose uniform lies within
    # rounding of its probability may flip the other way (never seen at this size).
    assert float((out != s).double().mean()) < 1e-3
