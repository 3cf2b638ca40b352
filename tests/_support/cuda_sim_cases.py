"""Checks of the numba-cuda backend under numba's CUDA simulator, run by tests/test_numba_cuda.py
in a subprocess with NUMBA_ENABLE_CUDASIM=1 (so the simulator does not leak into other tests).

Every ``case_*`` function raises on failure. ``python tests/_support/cuda_sim_cases.py OUT.json`` runs
them all and writes {case: null | traceback}. Sizes are tiny: the simulator starts a Python
thread per CUDA thread. Ns are distinct primes so a transposed index cannot pass.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import traceback

import math

import numpy as np
import torch
from numba import cuda

from tests._support.speed_probes import edge_probes, published_bin
from torch_ising.envs.coding import SPEED_CODINGS, speed_bin, speed_bin_edges

from torch_ising.agents.embodied import make_embodiment
from torch_ising.sampler.backends import numba_cpu as nb
from torch_ising.sampler.backends import numba_cuda as nc
from torch_ising.envs.registry import get_env
from torch_ising.sampler.kernel_body import speed_bits
from torch_ising.sampler.backends._cuda_kernels import SIMULATOR, _plain, run_cuda_kernel
from torch_ising.sampler.backends._rng import seed_states
from torch_ising.sampler.backends._sweep_kernels import run_kernel
from torch_ising.sampler.rules.embodied import embodied_sweep_with_randomness
from torch_ising.sampler.statistics import BehaviourStatistics
from torch_ising.model.energy import energy
from torch_ising.sampler.rules.glauber import (
    draw_sweep_randomness,
    random_state,
    sweep_with_randomness,
)
from torch_ising.model.params import IsingParams
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.model.topology import embodied, fully_connected

import torch_ising.envs.cartpole  # noqa: E402,F401  (a user-style body: the same kernel path)

ENVS = {"mountain-car": 7, "acrobot": 1, "cartpole": 5}  # n_hidden: N = 13, 7 and 11 units


def _isolated_model(b: int, n: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    params = IsingParams.random(b, fully_connected(n), g, coupling_scale=1.5)
    state = random_state(b, n, g)
    beta = 0.5 + torch.rand(b, generator=g, dtype=torch.float64)
    field = torch.randn(b, n, generator=g, dtype=torch.float64)
    return params, state, beta, field, g


def _embodied_model(env: str, b: int, seed: int):
    emb = make_embodiment(env, n_hidden=ENVS[env])
    n = len(emb.sensor_units) + ENVS[env] + len(emb.motor_units)
    g = torch.Generator().manual_seed(seed)
    params = IsingParams.random(b, embodied(ENVS[env]), g, coupling_scale=2.0)
    beta = 0.5 + torch.rand(b, generator=g, dtype=torch.float64)
    state = random_state(b, n, g)
    env_state = emb.reset(b, g, torch.float64)
    return emb, params, state, env_state, emb.input_field(env_state, n), beta, g


def _kernel_args(s, J, h, I, two_beta, clamped, t, rng, incremental, env=None, e=None,
                 emb=None, layout=None, code_units=None):
    """run_kernel's argument tuple with every accumulator and recording switched on."""
    b, n = s.shape
    z = np.zeros
    packed = z(0) if env is None else env.packed
    units = ((z(0, np.int64), z(0, np.int64)) if emb is None else
             (np.asarray(emb.sensor_units, np.int64), np.asarray(emb.motor_units, np.int64)))
    recording = nb.NO_RECORDING
    if layout is not None:
        words = -(-len(code_units) // 63)
        recording = (True, layout.units, layout.sizes, layout.offsets, layout.new_counts(b),
                     True, code_units, z((t, b, words), np.int64))
    return ((s, J, h, I, two_beta, clamped, t, rng, False, z((0, 0, 0), np.int64),
             z((0, 0, 0)), incremental, env is not None, z((b, 1)) if e is None else e, packed)
            + units + (True, True, z((b, n), np.int64),
               z((b, n, n), np.int64), z(b), z(b), z(b), env is not None, z(b),
               np.full(b, -np.inf)) + recording)


def _same(cpu: tuple, gpu: tuple, float_atol: float) -> None:
    for k, (x, y) in enumerate(zip(cpu, gpu)):
        if isinstance(x, np.ndarray):
            if x.dtype.kind == "f":
                np.testing.assert_allclose(y, x, rtol=0, atol=float_atol, err_msg=f"arg {k}")
            else:
                np.testing.assert_array_equal(y, x, err_msg=f"arg {k}")


def case_simulator_is_on() -> None:
    assert SIMULATOR and os.environ.get("NUMBA_ENABLE_CUDASIM") == "1"
    assert not nc.cuda_usable()
    from torch_ising.sampler.registry import BACKENDS, auto_backend_name
    # under the simulator the kernel is registered for CPU tensors as a session only, never
    # chosen by "auto"
    simulated = BACKENDS["numba-cuda"]
    assert simulated.devices == ("cpu",) and simulated.session is not None
    assert not simulated.auto_for and auto_backend_name("cpu", "embodied") == "numba"


def case_isolated_equals_cpu_kernel() -> None:
    b, n, t = 5, 11, 70  # t > 64 crosses a packed-word boundary of the sums
    params, state, beta, field, _ = _isolated_model(b, n, 1)
    clamped = np.zeros(n, dtype=np.bool_)
    clamped[[2, 7]] = True
    for incremental in (True, False):
        runs = []
        for kernel in (run_kernel, run_cuda_kernel):
            args = _kernel_args(state.numpy().copy(), params.J.numpy(), params.h.numpy(),
                                field.numpy().copy(), 2 * beta.numpy(), clamped, t,
                                seed_states(7, b), incremental)
            kernel(*args)
            runs.append(args)
        _same(runs[0], runs[1], 1e-12)
        assert not np.array_equal(runs[1][0], state.numpy())  # the chains moved
        assert np.array_equal(runs[1][0][:, clamped], state.numpy()[:, clamped])


def case_embodied_equals_cpu_kernel() -> None:
    for env_name in ENVS:
        emb, params, state, env_state, field, beta, _ = _embodied_model(env_name, 3, 2)
        n = state.shape[1]
        env = nb.kernel_environment(emb, env_state)
        layout = nb.HistogramLayout([tuple(emb.sensor_units), (n - 1, 0, n // 2)])
        code_units = np.arange(n, dtype=np.int64)[::-1].copy()
        clamped = np.zeros(n, dtype=np.bool_)
        clamped[len(emb.sensor_units)] = True  # a hidden unit
        runs = []
        cuda_kernel = nc.body_cuda_kernel(env)
        for kernel in (env.run, lambda *a: run_cuda_kernel(*a, kernel=cuda_kernel)):
            args = _kernel_args(state.numpy().copy(), params.J.numpy(), params.h.numpy(),
                                field.numpy().copy(), 2 * beta.numpy(), clamped, 40,
                                seed_states(8, 3), True, env,
                                env_state.numpy().copy(), emb, layout, code_units)
            kernel(*args)
            runs.append(args)
        _same(runs[0], runs[1], 1e-12)
        assert not np.array_equal(runs[1][13], env_state.numpy()), env_name  # env moved
        assert np.array_equal(runs[1][0][:, clamped], state.numpy()[:, clamped])
        assert runs[1][-4].sum() == 3 * 40 * 2  # each chain counted once per sweep and group


def case_backend_equals_numba_backend() -> None:
    # Same generator state -> same seed -> same xoshiro streams as the CPU backend.
    b, n = 4, 13
    params, state, beta, field, _ = _isolated_model(b, n, 3)
    clamped = torch.zeros(n, dtype=torch.bool)
    clamped[5] = True
    out = []
    for fn, progress in ((nb.numba_backend, False), (nc.numba_cuda_backend, False),
                         (nc.numba_cuda_backend, True)):
        g = torch.Generator().manual_seed(4)
        stats = SweepStatistics(b, n)
        out.append((fn(state, params, beta, g, 30, field, clamped, stats, progress=progress),
                    stats))
    for s, stats in out[1:]:
        assert torch.equal(s, out[0][0])
        assert torch.equal(stats.sum_s, out[0][1].sum_s)
        assert torch.equal(stats.sum_ss, out[0][1].sum_ss)
        torch.testing.assert_close(stats.energy_var, out[0][1].energy_var, rtol=0, atol=1e-9)
    f32 = nc.numba_cuda_backend(state.float(), params.to(dtype=torch.float32), beta.float(),
                                torch.Generator().manual_seed(4), 3, None, None, None)
    assert f32.dtype == torch.float32 and bool(((f32 == 1) | (f32 == -1)).all())
    for env_name in ENVS:
        emb, params, state, env_state, field, beta, _ = _embodied_model(env_name, 3, 5)
        runs = []
        for fn in (nb.numba_embodied_backend, nc.numba_cuda_embodied_backend):
            g = torch.Generator().manual_seed(6)
            stats, beh = SweepStatistics(3, state.shape[1]), BehaviourStatistics(3)
            runs.append(fn(state, env_state, field, params, beta, g, 25, emb, stats, beh)
                        + (stats.sum_ss, beh.max_height))
        for x, y in zip(*runs):
            torch.testing.assert_close(y, x, rtol=0, atol=1e-12)


def case_given_draws_equal_eager_isolated() -> None:
    b, n, t = 3, 7, 20
    params, state, beta, field, g = _isolated_model(b, n, 9)
    clamped = torch.zeros(n, dtype=torch.bool)
    clamped[[0, 4]] = True
    s, orders, uniforms = state, [], []
    eager = SweepStatistics(b, n)
    for _ in range(t):
        order, u = draw_sweep_randomness(b, n, g, torch.float64)
        orders.append(order)
        uniforms.append(u)
        s = sweep_with_randomness(s, params, beta, order, u, field, clamped)
        eager.update(s, energy(s, params, field))
    for local_field in ("incremental", "dot"):
        stats = SweepStatistics(b, n)
        out = nc.numba_cuda_sweeps_with_randomness(state, params, beta, torch.stack(orders),
                                                   torch.stack(uniforms), field, clamped,
                                                   statistics=stats, local_field=local_field)
        assert torch.equal(out, s)
        assert torch.equal(stats.sum_s, eager.sum_s) and torch.equal(stats.sum_ss, eager.sum_ss)
        torch.testing.assert_close(stats.energy_mean, eager.energy_mean, rtol=0, atol=1e-10)
    one = nc.numba_cuda_sweeps_with_randomness(state, params, beta, orders[0], uniforms[0])
    assert torch.equal(one, sweep_with_randomness(state, params, beta, orders[0], uniforms[0]))


def case_given_draws_equal_eager_embodied() -> None:
    for env_name, sweeps in (("mountain-car", 30), ("acrobot", 15)):
        emb, params, state, env_state, field, beta, g = _embodied_model(env_name, 3, 11)
        b, n = state.shape
        s, e, f = state, env_state, field
        orders, uniforms = [], []
        eager, eager_beh = SweepStatistics(b, n), BehaviourStatistics(b)
        for _ in range(sweeps):
            order, u = draw_sweep_randomness(b, n + 1, g, torch.float64)
            orders.append(order)
            uniforms.append(u)
            s, e, f = embodied_sweep_with_randomness(s, e, f, params, beta, order, u, emb)
            eager.update(s, energy(s, params, f))
            eager_beh.update(emb.height(e))
        stats, beh = SweepStatistics(b, n), BehaviourStatistics(b)
        s2, e2, f2 = nc.numba_cuda_embodied_sweeps_with_randomness(
            state, env_state, field, params, beta, torch.stack(orders), torch.stack(uniforms),
            emb, statistics=stats, behaviour=beh)
        assert torch.equal(s2, s), env_name
        torch.testing.assert_close(e2, e, rtol=0, atol=1e-12)
        assert torch.equal(f2, f) and not torch.equal(e, env_state)
        assert torch.equal(stats.sum_s, eager.sum_s) and torch.equal(stats.sum_ss, eager.sum_ss)
        torch.testing.assert_close(stats.energy_mean, eager.energy_mean, rtol=0, atol=1e-10)
        torch.testing.assert_close(beh.mean_height, eager_beh.mean_height, rtol=0, atol=1e-10)


def _raises(fn, match: str) -> None:
    try:
        fn()
    except ValueError as err:
        assert match in str(err), (match, str(err))
    else:
        raise AssertionError(f"no ValueError ({match!r})")


def case_equilibrium_matches_exact_enumeration() -> None:
    """The backend's final states of independent chains against exact enumeration (N = 7,
    beta 0.5 / 1 / 2, with a field and two clamped units): total-variation distance within its
    i.i.d. bound (mean + 5 sd) and means / correlations within 5 standard errors. Run under the
    simulator, whose threads run the compiled chain code, so 9000 chains take seconds."""

    from torch_ising.model.exact import exact_statistics

    n, chains, betas = 7, 3000, (0.5, 1.0, 2.0)
    g = torch.Generator().manual_seed(210)
    model = IsingParams.random(1, fully_connected(n), g, field_scale=0.5, coupling_scale=0.5)
    m = chains * len(betas)
    params = model.repeat(m)
    beta = torch.tensor(betas, dtype=torch.float64).repeat_interleave(chains)
    field = (0.7 * torch.randn(1, n, generator=g, dtype=torch.float64)).expand(m, n)
    clamped = torch.zeros(n, dtype=torch.bool)
    clamped[[1, n - 1]] = True
    state = random_state(m, n, g)
    state[:, 1], state[:, n - 1] = 1.0, -1.0
    state = nc.numba_cuda_backend(state, params, beta, g, 25, field, clamped, None)
    stats = SweepStatistics(m, n)
    state = nc.numba_cuda_backend(state, params, beta, g, 10, field, clamped, stats)
    assert bool((state[:, 1] == 1).all()) and bool((state[:, n - 1] == -1).all())
    exact = exact_statistics(model.repeat(len(betas)), torch.tensor(betas, dtype=torch.float64),
                             field=field[:3], clamped=clamped, clamped_state=state[:3],
                             return_probabilities=True)
    free = ~clamped
    bits = (state[:, free] > 0).to(torch.int64)
    codes = bits @ (2 ** torch.arange(bits.shape[1] - 1, -1, -1))
    tol = 5 / math.sqrt(chains)
    for k in range(len(betas)):
        rows = slice(k * chains, (k + 1) * chains)
        p = exact.probabilities[k]
        counts = torch.bincount(codes[rows], minlength=p.numel()).double()
        bound = float(0.5 * torch.sqrt(p * (1 - p) / chains).sum()) + 2.5 / math.sqrt(chains)
        assert float(0.5 * (counts / chains - p).abs().sum()) < bound, k
        assert float((stats.means[rows].mean(0) - exact.means[k]).abs().max()) < tol, k
        assert float((stats.correlations[rows].mean(0)
                      - exact.correlations[k]).abs().max()) < tol, k


def case_clamped_input_environment_matches_exact_enumeration() -> None:
    """A Mountain Car that cannot move (force = gravity = 0, v = 0) feeds a constant input: the
    embodied kernel must sample the network's Boltzmann distribution with that input (N = 7,
    3 betas x 3000 chains; total-variation distance within mean + 5 sd of its i.i.d. law)."""
    import math
    import torch_ising.envs.mountain_car as mc
    from torch_ising.model.exact import exact_statistics

    emb = make_embodiment("mountain-car", n_hidden=1)
    still = dataclasses.replace(get_env("mountain-car").params("paper"), force=0.0,
                                gravity=0.0)
    emb = dataclasses.replace(emb, step=lambda e, a: mc.step(e, a, still, check=False),
                              kernel=get_env("mountain-car").kernel_form(still, 4))
    top, chains, betas = embodied(1), 3000, (0.5, 1.0, 2.0)
    n, m = top.n_units, chains * len(betas)
    g = torch.Generator().manual_seed(21)
    model = IsingParams.random(1, top, g, field_scale=0.5, coupling_scale=0.5)
    beta = torch.tensor(betas, dtype=torch.float64).repeat_interleave(chains)
    env_state = emb.reset(m, g, torch.float64)
    env_state[:, 1] = 0.0
    field = torch.zeros(m, n, dtype=torch.float64)
    state = random_state(m, n, g)
    state, env_after, field = nc.numba_cuda_embodied_backend(
        state, env_state, field, model.repeat(m), beta, g, 30, emb, None, None)
    assert torch.equal(env_after, env_state) and bool((field[:, :4] != 0).all())
    exact = exact_statistics(model.repeat(3), torch.tensor(betas, dtype=torch.float64),
                             field=field[:3], return_probabilities=True)
    codes = (state > 0).to(torch.int64) @ (2 ** torch.arange(n - 1, -1, -1))
    for k in range(len(betas)):
        p = exact.probabilities[k]
        counts = torch.bincount(codes[k * chains:(k + 1) * chains], minlength=p.numel())
        bound = float(0.5 * torch.sqrt(p * (1 - p) / chains).sum()) + 2.5 / math.sqrt(chains)
        assert float(0.5 * (counts.double() / chains - p).abs().sum()) < bound, k


def case_beta_sweep_recorder_equals_cpu_kernel() -> None:
    """record_beta_sweep on the CUDA kernel (histograms counted in the kernel, the full state
    densely or, with a zero budget, through the kernel's code words) gives the CPU kernel's
    counts exactly: same seeding, same chain streams."""
    from torch_ising.analysis import beta_sweep as bs
    from torch_ising.agents.embodied import EmbodiedAgents

    for env, n_hidden, budget in (("mountain-car", 3, None), ("acrobot", 13, 0)):
        agents = EmbodiedAgents.new(env, n_hidden, 2, torch.Generator().manual_seed(11))
        from torch_ising.sampler.backends import sessions
        saved = sessions.KERNEL_DENSE_BYTES
        if budget is not None:
            sessions.KERNEL_DENSE_BYTES = budget
        try:
            out = {}
            for backend in ("auto", "numba-cuda"):
                cfg = bs.SweepConfig(sweeps=263, reset_every=101, warmup=3, chunk=37,
                                     max_group_units=19, backend=backend)
                out[backend] = bs.record_beta_sweep(
                    agents.params, agents.embodiment, [0.5, 2.0], cfg,
                    torch.Generator().manual_seed(7), keep_counts=True)
        finally:
            sessions.KERNEL_DENSE_BYTES = saved
        cpu, gpu = out["auto"], out["numba-cuda"]
        assert cpu.histograms == gpu.histograms == "kernel" and gpu.path == "kernel", env
        assert set(gpu.counts) == {"hidden", "sensors", "motors", "all"}
        for g in cpu.counts:
            assert torch.equal(gpu.counts[g], cpu.counts[g]), (env, g)
        np.testing.assert_allclose(gpu.mean_height, cpu.mean_height, rtol=0, atol=1e-12)
        assert cpu.n_states["all"].max() > 20  # varied states: the comparison can fail


def case_bad_inputs_are_refused() -> None:
    b, n = 2, 5
    params, state, beta, field, g = _isolated_model(b, n, 12)
    args = _kernel_args(state.numpy().copy(), params.J.numpy(), params.h.numpy(),
                        field.numpy().copy(), 2 * beta.numpy(), np.zeros(n, np.bool_), 2,
                        seed_states(1, b), True)
    bad = list(args)
    bad[1] = params.J.numpy()[:, :-1]
    _raises(lambda: run_cuda_kernel(*bad), "J must be float64 of shape (2, 5, 5)")
    bad = list(args)
    bad[0] = state.numpy().astype(np.float32)
    _raises(lambda: run_cuda_kernel(*bad), "s_all must be float64")
    bad = list(args)
    bad[7] = seed_states(1, b + 1)
    _raises(lambda: run_cuda_kernel(*bad), "rng must be uint64 of shape (2, 4)")
    bad = list(args)
    bad[8] = True  # given draws of the wrong length
    _raises(lambda: run_cuda_kernel(*bad), "order must be")
    order, u = draw_sweep_randomness(b, n, g, torch.float64)
    _raises(lambda: nc.numba_cuda_sweeps_with_randomness(state, params, beta, order[:, :-1],
                                                         u[:, :-1]), "shape")
    _raises(lambda: nc.numba_cuda_sweeps_with_randomness(state, params, beta,
                                                         torch.zeros_like(order), u),
            "permutation")
    _raises(lambda: nc.numba_cuda_backend(state, params, beta, g, 1, None, None, None,
                                          local_field="fast"), "local_field")
    emb, params, state, env_state, field, beta, g = _embodied_model("acrobot", 2, 13)
    user = dataclasses.replace(emb, kernel=None)
    assert nc.numba_cuda_embodied_backend(state, env_state, field, params, beta, g, 2, user,
                                          None, None) is NotImplemented
    _raises(lambda: nc.numba_cuda_embodied_sweeps_with_randomness(
        state, env_state, field, params, beta, *draw_sweep_randomness(2, 8, g, torch.float64),
        user), "no compiled form")


@cuda.jit
def _speed_bins(speeds, edges, bits, out):
    """out[i] = the bin of speeds[i], by the device form of the kernels' speed coding
    (bits (M, 4) scratch rows of the sensor bits)."""
    i = cuda.grid(1)
    if i < speeds.shape[0]:
        row = _plain(bits)[i]
        speed_bits(speeds[i], _plain(edges), row)
        k = 0
        for q in range(4):
            k = 2 * k + (1 if row[q] > 0 else 0)
        out[i] = k


def case_speed_bins_at_every_edge_equal_torch_encoder() -> None:
    """The speed coding the CUDA kernel compiles (speed_bits as a device function) reads the
    torch encoder's bin at every edge of every coding, and a car pinned at the wall (v = 0)
    reads bin 7 through the CUDA embodied backend (the published Mountain Car coding)."""
    for name in SPEED_CODINGS:
        for v_max in (0.045, 4 * math.pi):
            edges = speed_bin_edges(v_max, 4, name)
            v = edge_probes(v_max, edges)
            out = np.full(v.shape[0], -1, dtype=np.int64)
            _speed_bins[1, v.shape[0]](v, edges, np.zeros((v.shape[0], 4)), out)
            expected = speed_bin(torch.from_numpy(v), v_max, 4, name).numpy()
            assert np.array_equal(out, expected), (name, v_max)
    emb = make_embodiment("mountain-car", n_hidden=2)
    b, n = 3, 8
    h = torch.zeros(b, n, dtype=torch.float64)
    h[:, list(emb.motor_units)] = -2.0
    params = IsingParams(h, torch.zeros(b, n, n, dtype=torch.float64), embodied(2))
    env_state = torch.tensor([[-math.pi / 2, 0.0]] * 2 + [[-0.3, 0.01]], dtype=torch.float64)
    state = torch.ones(b, n, dtype=torch.float64)
    state[:, list(emb.motor_units)] = -1.0
    field = emb.input_field(env_state, n)
    _, e, f = nc.numba_cuda_embodied_backend(state, env_state, field, params,
                                             torch.full((b,), 20.0, dtype=torch.float64),
                                             torch.Generator().manual_seed(3), 4, emb, None,
                                             None)
    sensors = list(emb.sensor_units)
    assert f[:2, sensors].tolist() == [[-1.0, 1.0, 1.0, 1.0]] * 2  # bin 7
    bits = ((f[:, sensors] + 1) / 2).long().numpy() @ np.array([8, 4, 2, 1])
    assert np.array_equal(bits, published_bin("mountain_car", e[:, 1].numpy()))


def main(out_path: str) -> None:
    results = {}
    for name, fn in list(globals().items()):
        if name.startswith("case_") and callable(fn):
            try:
                fn()
                results[name] = None
            except Exception:
                results[name] = traceback.format_exc()
    with open(out_path, "w") as f:
        json.dump(results, f)


if __name__ == "__main__":
    main(sys.argv[1])
