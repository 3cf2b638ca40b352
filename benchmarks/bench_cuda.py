"""The "numba-cuda" backend on a GPU: correctness checks, then a table of unit updates/s against
the eager torch sweep on the same device, in one run of under 4 minutes.

    python3 benchmarks/bench_cuda.py              # from the repo root, package not installed
    python3 benchmarks/bench_cuda.py --no-pytest  # skip the pytest stage

Stages: (1) ``pytest -q tests/test_numba_cuda.py`` (simulator cases, PTX compilation and the GPU
tests: exact enumeration, the clamped-input environment, parity with the eager CUDA sweep);
(2) its own asserts: the CUDA kernel against the CPU kernel from the same xoshiro states
(float64; spins equal, env state within 1e-9) and a chi-square of the final states of
independent chains against exact enumeration at N = 7; (3) updates/s for the isolated network
(N = 10, 64, 70) and the embodied sweep (Mountain Car, Acrobot; N = 10, 70) at 10^3, 10^4 and
10^5 chains, next to the eager torch CUDA sweep; before them, one beta-sweep point as
``torch_ising.analysis.beta_sweep`` runs it (1010 chains, kernel histograms). Figures count N updates per sweep and chain
(the environment slot is not counted). Writes ``$OUT/bench_cuda.json`` when OUT is set. Exits
with status 1 ("no CUDA device") where torch sees no GPU.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from torch_ising.envs.registry import get_env, registered_specs  # noqa: E402

# The registered bodies the compiled backends run (those with a kernel form).
ENVS = tuple(spec.name for spec in registered_specs() if spec.kernel is not None)
BATCHES = (10**3, 10**4, 10**5)


def _topology(env: str, n: int):
    """The controller of ``n`` units in all for body ``env`` (its sensors and motors included)."""
    from torch_ising.model.topology import embodied
    spec = get_env(env)
    return embodied(n - spec.n_io_units, spec.n_sensors, spec.n_motors)


def device_info() -> dict:
    import numba
    p = torch.cuda.get_device_properties(0)
    info = {"name": p.name, "multiprocessors": p.multi_processor_count,
            "memory_gib": round(p.total_memory / 2**30, 1), "torch": torch.__version__,
            "torch_cuda": torch.version.cuda, "numba": numba.__version__}
    try:
        from importlib.metadata import version
        info["numba_cuda"] = version("numba-cuda")
    except Exception:
        info["numba_cuda"] = None
    return info


def sync() -> None:
    torch.cuda.synchronize()


# ----- stage 1: pytest --------------------------------------------------------------------
def run_pytest(timeout: float) -> dict:
    cmd = [sys.executable, "-m", "pytest", "-q", "-rs", "tests/test_numba_cuda.py"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=timeout)
        tail = (proc.stdout + proc.stderr).strip().splitlines()[-15:]
        rc = proc.returncode
    except subprocess.TimeoutExpired:
        tail, rc = [f"timed out after {timeout:.0f} s"], None
    out = {"rc": rc, "seconds": round(time.perf_counter() - t0, 1), "tail": tail}
    print("\n".join(["## pytest tests/test_numba_cuda.py", *tail, ""]))
    return out


# ----- stage 2: own asserts -----------------------------------------------------------------
def _kernel_args(s, J, h, I, two_beta, t, rng, env, e, emb, stats):
    """The argument tuple shared by run_kernel and run_cuda_kernel (no recording)."""
    from torch_ising.sampler.backends.numba_cpu import NO_RECORDING
    b, n = s.shape
    z = np.zeros
    packed = z(1) if env is None else env.packed
    units = ((z(1, np.int64), z(1, np.int64)) if emb is None else
             (np.asarray(emb.sensor_units, np.int64), np.asarray(emb.motor_units, np.int64)))
    return ((s, J, h, I, two_beta, z(n, np.bool_), t, rng, False, z((1, 1, 1), np.int64),
             z((1, 1, 1)), True, env is not None, z((b, 1)) if e is None else e, packed)
            + units + stats + (False, z(1), z(1)) + NO_RECORDING)


def check_against_cpu_kernel() -> dict:
    """The same chains (same xoshiro states) through both kernels, float64 throughout."""
    from numba import cuda

    from torch_ising.agents.embodied import make_embodiment
    from torch_ising.sampler.backends import numba_cpu as nb
    from torch_ising.sampler.backends import numba_cuda as nc
    from torch_ising.sampler.backends._cuda_kernels import run_cuda_kernel
    from torch_ising.sampler.backends._rng import seed_states
    from torch_ising.sampler.backends._sweep_kernels import run_kernel
    from torch_ising.sampler.rules.glauber import random_state
    from torch_ising.model.params import IsingParams
    from torch_ising.model.topology import fully_connected
    out = {}
    b = 512
    # (the first body's sweeps are as cheap as the isolated network's; the others' steps cost
    # more, so fewer sweeps)
    plan = [("isolated", 13, 40)] + [(e, 10, 40 if i == 0 else 10) for i, e in enumerate(ENVS)]
    for kind, n, t in plan:
        g = torch.Generator().manual_seed(1)
        top = fully_connected(n) if kind == "isolated" else _topology(kind, n)
        params = IsingParams.random(b, top, g, coupling_scale=1.0)
        state = random_state(b, n, g).numpy()
        emb = env = e = None
        I = np.zeros((b, n))
        if kind != "isolated":
            emb = make_embodiment(kind, n_hidden=n - get_env(kind).n_io_units)
            env_state = emb.reset(b, g, torch.float64)
            env = nb.kernel_environment(emb, env_state)
            e = env_state.numpy().copy()
            I = emb.input_field(env_state, n).numpy().copy()
        J, h, tb = params.J.numpy(), params.h.numpy(), np.full(b, 2.0)

        def stats():
            return (True, True, np.zeros((b, n), np.int64), np.zeros((b, n, n), np.int64),
                    np.zeros(b), np.zeros(b), np.zeros(b))

        cpu = _kernel_args(state.copy(), J, h, I.copy(), tb, t, seed_states(5, b), env,
                           None if e is None else e.copy(), emb, stats())
        (run_kernel if env is None else env.run)(*cpu)
        gpu = _kernel_args(state.copy(), J, h, I.copy(), tb, t, seed_states(5, b), env,
                           None if e is None else e.copy(), emb, stats())
        dev = [cuda.to_device(a) if isinstance(a, np.ndarray) else a for a in gpu]
        run_cuda_kernel(*dev, kernel=None if env is None else nc.body_cuda_kernel(env))
        s_gpu = dev[0].copy_to_host()
        same = (s_gpu == cpu[0]).all(axis=1)
        row = {"chains_identical": float(same.mean()),
               "sum_ss_equal_on_identical": bool(
                   (dev[20].copy_to_host()[same] == cpu[20][same]).all())}
        if e is not None:
            e_gpu = dev[13].copy_to_host()
            row["env_max_abs_diff_identical"] = float(np.abs(e_gpu - cpu[13])[same].max())
        out[kind] = row
        print(f"parity with the CPU kernel, {kind} N={n} {t} sweeps: {row}")
        assert row["chains_identical"] >= 0.99, row
        assert row["sum_ss_equal_on_identical"], row
        if e is not None:
            assert row["env_max_abs_diff_identical"] < 1e-9, row
    return out


def check_exact_chi_square() -> dict:
    """Final states of 30000 independent chains at N = 7 against the exact distribution."""
    from torch_ising.model.exact import exact_statistics
    from torch_ising.sampler.core import Chains, run
    from torch_ising.sampler.rules.glauber import random_state
    from torch_ising.model.params import IsingParams
    from torch_ising.model.topology import fully_connected
    n, m, dev = 7, 30000, torch.device("cuda")
    g = torch.Generator(device=dev).manual_seed(7)
    model = IsingParams.random(1, fully_connected(n), g, field_scale=0.5, coupling_scale=0.5)
    state = run(Chains(random_state(m, n, g), g), model.repeat(m), 1.0, 40,
                backend="numba-cuda").spins
    p = exact_statistics(model, torch.ones(1, dtype=torch.float64, device=dev),
                         return_probabilities=True).probabilities[0]
    codes = (state > 0).to(torch.int64) @ (2 ** torch.arange(n - 1, -1, -1, device=dev))
    observed = torch.bincount(codes, minlength=2**n).double().cpu()
    expected = (m * p).cpu()
    big = expected >= 5  # pool the rare states into one bin
    obs = torch.cat([observed[big], observed[~big].sum().reshape(1)])
    exp = torch.cat([expected[big], expected[~big].sum().reshape(1)])
    keep = exp > 0
    chi2 = float(((obs - exp) ** 2 / exp)[keep].sum())
    dof = int(keep.sum()) - 1
    limit = dof + 5 * math.sqrt(2 * dof)  # 5 standard deviations of a chi-square
    print(f"exact enumeration N=7: chi2 = {chi2:.1f} on {dof} dof (limit {limit:.0f})")
    assert chi2 < limit
    return {"chi2": chi2, "dof": dof, "limit": limit}


# ----- stage 3: throughput ------------------------------------------------------------------
def setup(kind: str, n: int, batch: int):
    from torch_ising.agents.embodied import make_embodiment
    from torch_ising.sampler.rules.glauber import random_state
    from torch_ising.model.params import IsingParams
    from torch_ising.model.topology import fully_connected
    g = torch.Generator(device="cuda").manual_seed(0)
    top = fully_connected(n) if kind == "isolated" else _topology(kind, n)
    # couplings ~1/sqrt(N) as a learned network's, so flips are neither rare nor certain
    params = IsingParams.random(batch, top, g, field_scale=0.2, coupling_scale=1 / math.sqrt(n))
    state = random_state(batch, n, g)
    beta = torch.ones(batch, dtype=torch.float64, device="cuda")
    if kind == "isolated":
        return g, params, state, beta, None
    emb = make_embodiment(kind, n_hidden=n - get_env(kind).n_io_units)
    env_state = emb.reset(batch, g, torch.float64)
    return g, params, state, beta, (emb, env_state, emb.input_field(env_state, n))


def sweeps(g, params, state, beta, env, n_sweeps, backend):
    from torch_ising.sampler.core import Chains, run
    if env is None:
        return run(Chains(state, g), params, beta, n_sweeps, backend=backend).spins
    return run(Chains(state, g, env[1], env[2]), params, beta, n_sweeps, embodiment=env[0],
               backend=backend).spins


def rate(fn, updates_per_sweep: int, target: float) -> tuple[float, int]:
    """(updates/s, sweeps timed): one warm-up sweep, one probe, then ~``target`` seconds."""
    fn(1)
    sync()
    t0 = time.perf_counter()
    fn(1)
    sync()
    probe = time.perf_counter() - t0
    k = max(1, min(5000, int(target / max(probe, 1e-6))))
    t0 = time.perf_counter()
    fn(k)
    sync()
    return updates_per_sweep * k / (time.perf_counter() - t0), k


def measure(kind: str, n: int, batch: int, target: float) -> dict:
    """One table row: both backends on the same chains (freed on return)."""
    row = {"sweep": kind, "N": n, "chains": batch}
    g, params, state, beta, env = setup(kind, n, batch)
    for backend in ("numba-cuda", "torch"):
        r, k = rate(lambda s: sweeps(g, params, state, beta, env, s, backend), batch * n,
                    target)
        row[backend], row[f"{backend}_sweeps"] = r, k
    row["ratio"] = row["numba-cuda"] / row["torch"]
    return row


def throughput(deadline: float, target: float) -> list[dict]:
    rows = []
    plan = [("isolated", n) for n in (10, 64, 70)] + [(e, n) for e in ENVS for n in (10, 70)]
    print("| sweep | N | chains | numba-cuda upd/s | torch upd/s | ratio |")
    print("|---|---|---|---|---|---|")
    for kind, n in plan:
        for batch in BATCHES:
            if time.perf_counter() > deadline:
                rows.append({"sweep": kind, "N": n, "chains": batch, "skipped": "time budget"})
                continue
            row = measure(kind, n, batch, target)
            torch.cuda.empty_cache()
            rows.append(row)
            print(f"| {kind} | {n} | {batch} | {row['numba-cuda']:.3g} | {row['torch']:.3g} "
                  f"| {row['ratio']:.1f} |", flush=True)
    return rows


def beta_sweep_point(sweeps: int = 500) -> dict:
    """One beta-sweep point as analysis.beta_sweep runs it on the GPU: 10 new Mountain Car
    agents with N_h = 64 at 101 betas (1010 chains), kernel histograms and heights."""
    from torch_ising.analysis.beta_sweep import SweepConfig, log_betas, record_beta_sweep
    from torch_ising.agents.embodied import EmbodiedAgents
    agents = EmbodiedAgents.new(ENVS[0], 64, 10,
                                torch.Generator().manual_seed(0)).to("cuda")
    gen = torch.Generator(device="cuda").manual_seed(0)
    cfg = SweepConfig(sweeps=sweeps, reset_every=sweeps, chunk=256)
    warm = SweepConfig(sweeps=2, reset_every=2, chunk=256)
    record_beta_sweep(agents.params, agents.embodiment, log_betas(), warm, gen)
    sync()
    t0 = time.perf_counter()
    res = record_beta_sweep(agents.params, agents.embodiment, log_betas(), cfg, gen)
    sync()
    sec = time.perf_counter() - t0
    row = {"chains": 1010, "N": agents.n_units, "sweeps": sweeps, "seconds": round(sec, 3),
           "path": res.path, "histograms": res.histograms,
           "updates_per_s": 1010 * agents.n_units * sweeps / sec,
           "paper_point_hours": sec * 1e6 / sweeps / 3600}
    print(f"beta-sweep point (1010 chains, N = {agents.n_units}, {sweeps} sweeps): {sec:.2f} s, "
          f"path {res.path}, histograms {res.histograms}, {row['updates_per_s']:.3g} upd/s; "
          f"10^6 sweeps would take {row['paper_point_hours']:.3g} h", flush=True)
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-pytest", action="store_true", help="skip the pytest stage")
    ap.add_argument("--budget", type=float, default=210.0,
                    help="seconds for the whole run; throughput rows past it are skipped")
    ap.add_argument("--target", type=float, default=0.25, help="seconds timed per figure")
    args = ap.parse_args()
    start = time.perf_counter()
    if not torch.cuda.is_available():
        print("no CUDA device: nothing to check or time (torch.cuda.is_available() is False)")
        return 1
    from torch_ising.sampler.registry import auto_backend_name
    result = {"device": device_info(), "auto_backend": auto_backend_name("cuda")}
    print(json.dumps(result))
    if result["auto_backend"] != "numba-cuda":
        print("numba-cuda is not registered for CUDA tensors (numba-cuda missing?)")
        return 1
    if not args.no_pytest:
        result["pytest"] = run_pytest(timeout=min(120.0, 0.45 * args.budget))
    t0 = time.perf_counter()
    result["cpu_kernel_parity"] = check_against_cpu_kernel()
    result["exact_chi_square"] = check_exact_chi_square()
    result["checks_seconds"] = round(time.perf_counter() - t0, 1)
    try:
        result["beta_sweep_point"] = beta_sweep_point()
    except Exception as err:  # report, and still time the sweeps
        result["beta_sweep_point"] = {"error": repr(err)}
        print(f"beta-sweep point failed: {err!r}", flush=True)
    result["throughput"] = throughput(start + args.budget, args.target)
    result["seconds"] = round(time.perf_counter() - start, 1)
    out = os.environ.get("OUT")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "bench_cuda.json").write_text(json.dumps(result, indent=1))
    print(f"done in {result['seconds']} s")
    ok = result.get("pytest", {"rc": 0})["rc"] == 0
    return 0 if ok else 2


if __name__ == "__main__":
    sys.exit(main())
