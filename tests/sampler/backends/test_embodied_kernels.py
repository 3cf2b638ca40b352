"""The numba embodied backend: kernel forms of the environments equal the torch ones, the fused
sweep reproduces the eager one given the same draws, and a fixed environment samples the exact
distribution of the network with the sensor input as a field."""

from __future__ import annotations

import math

import pytest
import torch

pytest.importorskip("numba")
np = pytest.importorskip("numpy")

import torch_ising.envs.acrobot as acrobot  # noqa: E402
import torch_ising.envs.mountain_car as mountain_car  # noqa: E402
from tests._support.speed_probes import PAPER_SENSORS, edge_probes, published_bin  # noqa: E402
from torch_ising.envs.coding import decode_motors, encode_speed, speed_bin, speed_bin_edges  # noqa: E402
from torch_ising.envs import kernel_forms  # noqa: E402
from torch_ising.envs.registry import get_env  # noqa: E402
from torch_ising.sampler.kernel_body import speed_bits  # noqa: E402
from torch_ising.sampler.backends._sweep_kernels import decode_motors as kernel_decode  # noqa: E402
from torch_ising.sampler.backends import numba_cpu as nb  # noqa: E402
from torch_ising.sampler.registry import BACKENDS  # noqa: E402
from torch_ising.sampler.rules.embodied import Embodiment, embodied_sweep_with_randomness
from torch_ising.sampler.statistics import BehaviourStatistics
from torch_ising.model.energy import energy  # noqa: E402
from torch_ising.model.exact import exact_statistics  # noqa: E402
from torch_ising.sampler.rules.glauber import draw_sweep_randomness, random_state  # noqa: E402
from torch_ising.model.params import IsingParams  # noqa: E402
from torch_ising.sampler.statistics import SweepStatistics  # noqa: E402
from torch_ising.model.topology import embodied  # noqa: E402
from tests._support.sampling import embodied_sweeps

MODULES = {"mountain_car": mountain_car, "acrobot": acrobot}
KERNELS = {"mountain_car": kernel_forms.MOUNTAIN_CAR, "acrobot": kernel_forms.ACROBOT}


def make_embodiment(env: str, env_params, n_hidden: int, spec: bool = True
                    ) -> tuple[Embodiment, object]:
    """The paper's embodiment of ``env`` (4-bit speed sensors, 2 motors) and its topology."""
    mod = MODULES[env]
    top = embodied(n_hidden)
    v_max = mod.sensor_range(env_params)
    form = get_env(env).kernel_form(env_params, 4)
    emb = Embodiment(
        reset=lambda b, g, dtype: mod.reset(env_params, b, g, dtype),
        step=lambda e, a: mod.step(e, a, env_params),
        sense=lambda e: encode_speed(mod.sensor_speed(e, env_params), v_max, 4,
                                     env_params.speed_coding),
        act=decode_motors, height=lambda e: mod.height(e, env_params),
        sensor_units=top.group("sensors"), motor_units=top.group("motors"), name=env,
        kernel=form if spec else None)
    return emb, top


PAPER = {"mountain_car": mountain_car.MountainCarParams.paper(),
         "acrobot": acrobot.AcrobotParams.paper()}


def test_registered() -> None:
    assert BACKENDS["numba"].implements("embodied") and BACKENDS["numba"].session is not None


def _random_states(env: str, m: int, g: torch.Generator) -> torch.Tensor:
    u = torch.rand(m, 4 if env == "acrobot" else 2, generator=g, dtype=torch.float64)
    if env == "mountain_car":
        p = PAPER[env]
        x = p.min_position + (p.max_position - p.min_position) * u[:, 0]
        v = (2 * u[:, 1] - 1) * p.max_speed
        x[:5] = p.min_position  # on the walls, moving outwards
        x[5:10] = p.max_position
        v[:5], v[5:10] = -p.max_speed, p.max_speed
        return torch.stack((x, v), 1)
    lim = torch.tensor([math.pi, math.pi, 4 * math.pi, 9 * math.pi], dtype=torch.float64)
    return (2 * u - 1) * lim * 1.1  # slightly outside the ranges, to exercise wrap and clip


@pytest.mark.parametrize("env", ["mountain_car", "acrobot"])
@pytest.mark.parametrize("preset", ["paper", "classic"])
def test_kernel_physics_equals_torch(env: str, preset: str) -> None:
    mod = MODULES[env]
    params = getattr(mod.__dict__[[k for k in mod.__dict__ if k.endswith("Params")][0]], preset)()
    g = torch.Generator().manual_seed(3)
    m = 211
    states = _random_states(env, m, g)
    actions = torch.randint(-1, 2, (m,), generator=g).double()
    theirs = mod.step(states, actions, params)
    form = get_env(env).kernel_form(params, 4)
    body, packed = form.body, np.array(form.constants)
    mine = states.numpy().copy()
    for b in range(m):
        body.step(mine[b], float(actions[b]), packed)
    np.testing.assert_allclose(mine, theirs.numpy(), rtol=0, atol=1e-12)
    heights = np.array([body.height(states[b].numpy(), packed) for b in range(m)])
    np.testing.assert_allclose(heights, mod.height(states, params).numpy(), rtol=0, atol=1e-12)
    sensed = np.empty((m, 4))
    for b in range(m):
        body.sense(states[b].numpy().copy(), packed, sensed[b])
    v_max = mod.sensor_range(params)
    np.testing.assert_array_equal(sensed, encode_speed(mod.sensor_speed(states, params), v_max,
                                                       4, params.speed_coding).numpy())


@pytest.mark.parametrize("coding,v_max", [("uniform", 0.045), ("uniform", 4 * math.pi),
                                           ("mountain_car_published", 0.045),
                                           ("acrobot_published", 4 * math.pi)])
def test_kernel_encoder_and_decoder_equal_torch(coding: str, v_max: float) -> None:
    g = torch.Generator().manual_seed(4)
    edges = speed_bin_edges(v_max, 4, coding)
    speed = (2 * torch.rand(503, generator=g, dtype=torch.float64) - 1) * 1.2 * v_max
    # every edge (nominal and exact) with its neighbouring floats, 0, -0 and the ends
    speed = torch.cat((speed, torch.from_numpy(edge_probes(v_max, edges))))
    bins = speed_bin(speed, v_max, 4, coding)
    codes = encode_speed(speed, v_max, 4, coding)
    for name, env in PAPER_SENSORS.items():
        if (coding, v_max) == (env[1], env[0]):
            np.testing.assert_array_equal(bins.numpy(), published_bin(name, speed.numpy()))
    out = np.empty(4)
    for b in range(speed.numel()):
        speed_bits(float(speed[b]), edges, out)
        assert out.tolist() == codes[b].tolist(), (float(speed[b]), int(bins[b]))
    for m in (1, 2, 3):
        patterns = torch.tensor([[1.0 if (c >> q) & 1 else -1.0 for q in range(m)]
                                 for c in range(2 ** m)], dtype=torch.float64)
        actions = decode_motors(patterns)
        units = np.arange(m, dtype=np.int64)
        assert [kernel_decode(p.numpy(), units) for p in patterns] == actions.tolist()


@pytest.mark.parametrize("env,sweeps,n_hidden", [("mountain_car", 67, 5), ("acrobot", 23, 5),
                                                  ("mountain_car", 41, 31)])
def test_given_draws_reproduce_eager_trajectory(env: str, sweeps: int, n_hidden: int) -> None:
    # The acrobot is chaotic: rounding differences of cos/sin grow along the trajectory, so it
    # runs fewer sweeps to stay within the 1e-12 that the comparison asks for. N = 11 and 37
    # take the kernel's two field-update forms (branch-free up to 32 units).
    emb, top = make_embodiment(env, PAPER[env], n_hidden=n_hidden)
    b, n = 7, top.n_units
    g = torch.Generator().manual_seed(11)
    params = IsingParams.random(b, top, g, coupling_scale=2.0)
    beta = 0.5 + torch.rand(b, generator=g, dtype=torch.float64)
    state = random_state(b, n, g)
    env_state = emb.reset(b, g, torch.float64)
    field = emb.input_field(env_state, n)
    s, e, f = state, env_state, field
    orders, uniforms = [], []
    eager_stats, eager_beh = SweepStatistics(b, n), BehaviourStatistics(b)
    for _ in range(sweeps):
        order, u = draw_sweep_randomness(b, n + 1, g, torch.float64)
        orders.append(order)
        uniforms.append(u)
        s, e, f = embodied_sweep_with_randomness(s, e, f, params, beta, order, u, emb)
        eager_stats.update(s, energy(s, params, f))
        eager_beh.update(emb.height(e))
    stats, beh = SweepStatistics(b, n), BehaviourStatistics(b)
    s2, e2, f2 = nb.numba_embodied_sweeps_with_randomness(
        state, env_state, field, params, beta, torch.stack(orders), torch.stack(uniforms), emb,
        statistics=stats, behaviour=beh)
    assert torch.equal(s2, s)
    torch.testing.assert_close(e2, e, rtol=0, atol=1e-12)
    assert torch.equal(f2, f)
    assert not torch.equal(e, env_state)  # the environment did move
    assert torch.equal(stats.sum_s, eager_stats.sum_s)
    assert torch.equal(stats.sum_ss, eager_stats.sum_ss)
    torch.testing.assert_close(stats.energy_mean, eager_stats.energy_mean, rtol=0, atol=1e-10)
    torch.testing.assert_close(stats.energy_var, eager_stats.energy_var, rtol=0, atol=1e-9)
    torch.testing.assert_close(beh.mean_height, eager_beh.mean_height, rtol=0, atol=1e-10)
    torch.testing.assert_close(beh.max_height, eager_beh.max_height, rtol=0, atol=1e-12)


def test_backend_runs_and_is_deterministic() -> None:
    emb, top = make_embodiment("acrobot", PAPER["acrobot"], n_hidden=3)
    b, n = 13, top.n_units
    g = torch.Generator().manual_seed(2)
    params = IsingParams.random(b, top, g, dtype=torch.float32)
    state = random_state(b, n, g, torch.float32)
    env_state = emb.reset(b, g, torch.float32)
    field = emb.input_field(env_state, n)
    outs = []
    for _ in range(2):
        g.manual_seed(9)
        beh = BehaviourStatistics(b)
        outs.append(embodied_sweeps(state, env_state, field, params, 1.0, g, 50, emb,
                                        behaviour=beh, backend="numba") + (beh.max_height,))
    for x, y in zip(*outs):
        assert torch.equal(x, y)
    s, e, f, _ = outs[0]
    assert s.dtype == e.dtype == f.dtype == torch.float32
    torch.testing.assert_close(f, emb.input_field(e, n))  # inputs follow the final env state


def test_user_environment_falls_back_to_torch() -> None:
    emb, top = make_embodiment("mountain_car", PAPER["mountain_car"], 2, spec=False)
    b, n = 3, top.n_units
    g = torch.Generator().manual_seed(0)
    params = IsingParams.random(b, top, g)
    for e_ in (emb,):  # no compiled form
        env_state = e_.reset(b, g, torch.float64)
        field = e_.input_field(env_state, n)
        state = random_state(b, n, g)
        assert nb.numba_embodied_backend(state, env_state, field, params, torch.ones(b), g, 2,
                                         e_, None, None) is NotImplemented
        with pytest.raises(ValueError, match="cannot run"):
            embodied_sweeps(state, env_state, field, params, 1.0, g, 2, e_,
                                backend="numba")
        g1, g2 = torch.Generator().manual_seed(1), torch.Generator().manual_seed(1)
        auto = embodied_sweeps(state, env_state, field, params, 1.0, g1, 2, e_,
                                   backend="auto")
        eager = embodied_sweeps(state, env_state, field, params, 1.0, g2, 2, e_,
                                    backend="torch")
        for x, y in zip(auto, eager):
            assert torch.equal(x, y)


CHAINS = 12000  # independent chains per beta


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_fixed_environment_matches_exact_enumeration(dtype: torch.dtype) -> None:
    # With force = gravity = 0 and v = 0 the car never moves, so the sensors see a constant
    # input (speed 0 -> bin 8 -> bits 1000) and the network samples its Boltzmann distribution
    # with that input as a field.
    still = mountain_car.MountainCarParams(force=0.0, gravity=0.0)
    emb, top = make_embodiment("mountain_car", still, n_hidden=1)
    n = top.n_units  # 7
    betas = (0.5, 1.0, 2.0)
    m = CHAINS * len(betas)
    g = torch.Generator().manual_seed(21)
    model = IsingParams.random(1, top, g, field_scale=0.5, coupling_scale=0.5, dtype=dtype)
    params = model.repeat(m)
    beta = torch.tensor(betas, dtype=dtype).repeat_interleave(CHAINS)
    env_state = emb.reset(m, g, dtype)
    field = torch.zeros(m, n, dtype=dtype)  # the kernel must fill the inputs in at its env step
    state = random_state(m, n, g, dtype)
    state, env_state, field = embodied_sweeps(state, env_state, field, params, beta, g, 25,
                                                  emb, backend="numba")
    assert field[:, list(top.group("sensors"))].eq(
        torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=dtype)).all()
    stats, beh = SweepStatistics(m, n), BehaviourStatistics(m)
    state, env_after, _ = embodied_sweeps(state, env_state, field, params, beta, g, 10,
                                              emb, statistics=stats, behaviour=beh,
                                              backend="numba")
    assert torch.equal(env_after, env_state)
    torch.testing.assert_close(beh.mean_height, torch.sin(3 * env_state[:, 0]).double(),
                               rtol=0, atol=1e-6)
    exact = exact_statistics(model.repeat(3).to(dtype=torch.float64),
                             torch.tensor(betas, dtype=torch.float64),
                             field=field[:3].double(), return_probabilities=True)
    codes = ((state > 0).to(torch.int64) @ (2 ** torch.arange(n - 1, -1, -1)))
    for k in range(len(betas)):
        chains = slice(k * CHAINS, (k + 1) * CHAINS)
        p = exact.probabilities[k]
        counts = torch.bincount(codes[chains], minlength=p.numel()).double()
        tv = 0.5 * (counts / CHAINS - p).abs().sum()
        # i.i.d. final states of independent chains: E[TV] <= mu, sd(TV) <= 0.5/sqrt(M).
        mu = 0.5 * torch.sqrt(p * (1 - p) / CHAINS).sum()
        assert tv < mu + 5 * 0.5 / math.sqrt(CHAINS), (betas[k], float(tv), float(mu))
        # Time averages of independent chains lie in [-1, 1]: sd of their mean <= 1/sqrt(M).
        tol = 5 / math.sqrt(CHAINS)
        assert (stats.means[chains].mean(0) - exact.means[k]).abs().max() < tol
        assert (stats.correlations[chains].mean(0) - exact.correlations[k]).abs().max() < tol


@pytest.mark.parametrize("env", ["mountain-car", "acrobot"])
def test_library_embodiments_have_a_kernel_form(env: str) -> None:
    agents = pytest.importorskip("torch_ising.agents.embodied")
    emb = agents.make_embodiment(env, n_hidden=3)
    g = torch.Generator().manual_seed(0)
    env_state = emb.reset(5, g, torch.float64)
    assert nb.kernel_environment(emb, env_state) is not None


def _run_recording(s, J, h, I, two_beta, rng, n_sweeps, env, e, emb, recording):
    e1, i2, i3 = np.zeros(0), np.zeros((0, 0), dtype=np.int64), np.zeros((0, 0, 0), np.int64)
    env.run(s, J, h, I, two_beta, np.zeros(s.shape[1], dtype=np.bool_), n_sweeps, rng,
            False, i3, np.zeros((0, 0, 0)), True, True, e, env.packed,
            np.asarray(emb.sensor_units, dtype=np.int64),
            np.asarray(emb.motor_units, dtype=np.int64),
            False, False, i2, i3, e1, e1, e1, False, e1, e1, *recording)


def test_kernel_histograms_and_codes_equal_packed_trajectory() -> None:
    """One call of T sweeps counting group codes and writing full-state code words equals, count
    for count and word for word, pack_states of the trajectory recorded one sweep per call with
    the same chain streams (whose states carry over between calls)."""
    from torch_ising.sampler.histograms import pack_states
    from torch_ising.sampler.backends._rng import seed_states

    n_hidden, b, t = 61, 3, 41                           # N = 67 units: two code words
    emb, top = make_embodiment("acrobot", PAPER["acrobot"], n_hidden)
    g = torch.Generator().manual_seed(13)
    params = IsingParams.random(b, top, g)
    state = random_state(b, top.n_units, g, torch.float64)
    env_state = emb.reset(b, g, torch.float64)
    field = emb.input_field(env_state, top.n_units)
    env = nb.kernel_environment(emb, env_state)
    groups = [tuple(top.group("sensors")), tuple(top.group("motors")),
              (5, 0, 66, 17, 3, 40, 2, 9, 11, 12, 13, 14, 15, 16, 18, 19)]   # 16 units, shuffled
    layout = nb.HistogramLayout(groups)
    code_units = np.arange(top.n_units, dtype=np.int64)[::-1].copy()    # reversed order
    J, h = params.J.numpy().copy(), params.h.numpy().copy()
    two_beta = np.full(b, 2.0 * 0.8)

    def start():
        return (state.numpy().copy(), field.numpy().copy(), env_state.numpy().copy(),
                seed_states(99, b))

    s, I, e, rng = start()
    counts = layout.new_counts(b)
    codes = np.zeros((t, b, 2), dtype=np.int64)
    _run_recording(s, J, h, I, two_beta, rng, t, env, e, emb,
                   (True, layout.units, layout.sizes, layout.offsets, counts, True,
                    code_units, codes))
    s2, I2, e2, rng2 = start()
    traj = []
    for _ in range(t):
        _run_recording(s2, J, h, I2, two_beta, rng2, 1, env, e2, emb, nb.NO_RECORDING)
        traj.append(torch.from_numpy(s2.copy()))
    traj = torch.stack(traj)                             # (T, B, N)
    np.testing.assert_array_equal(s, s2)                 # recording leaves the chains alone
    assert torch.equal(torch.from_numpy(codes), pack_states(traj[..., code_units.tolist()]))
    for units, table in zip(groups, layout.split(counts)):
        ref = pack_states(traj[..., list(units)])[..., 0]          # (T, B)
        expected = np.zeros_like(table)
        for chain in range(b):
            np.add.at(expected[chain], ref[:, chain].numpy(), 1)
        np.testing.assert_array_equal(table, expected)
        assert table.sum() == b * t and (table > 0).sum() > b  # several states: can fail


def test_histogram_layout_rejects_large_groups() -> None:
    with pytest.raises(ValueError, match="1..30 units"):
        nb.HistogramLayout([tuple(range(31))])
    lay = nb.HistogramLayout([(0, 1), (2, 3, 4)])
    assert lay.width == 12 and lay.offsets.tolist() == [0, 4]


@pytest.mark.parametrize("backend", ["torch", "numba"])
def test_a_car_pinned_at_the_wall_reads_bin_7(backend: str) -> None:
    # Motors held at -1 (strong negative fields, no couplings) push cars that start at the
    # left wall into it: after every env step v = 0 exactly, which the published coding puts
    # in bin 7 (inputs -1 +1 +1 +1); the uniform coding would read bin 8. The other chains
    # start elsewhere: their inputs must follow the final speed under the same coding.
    from torch_ising.agents.embodied import make_embodiment as paper_embodiment
    emb = paper_embodiment("mountain-car", n_hidden=3)
    top = embodied(3)
    b, n = 11, top.n_units
    h = torch.zeros(b, n, dtype=torch.float64)
    h[:, list(emb.motor_units)] = -2.0
    params = IsingParams(h, torch.zeros(b, n, n, dtype=torch.float64), top)
    g = torch.Generator().manual_seed(5)
    env_state = emb.reset(b, g, torch.float64)
    env_state[:5] = torch.tensor([-math.pi / 2, 0.0], dtype=torch.float64)
    state = random_state(b, n, g)
    state[:, list(emb.motor_units)] = -1.0
    field = emb.input_field(env_state, n)
    s, e, f = embodied_sweeps(state, env_state, field, params, 20.0, g, 7, emb,
                                  backend=backend)
    assert torch.equal(e[:5], env_state[:5])  # still pinned, v = 0
    sensors = list(emb.sensor_units)
    assert f[:5, sensors].tolist() == [[-1.0, 1.0, 1.0, 1.0]] * 5
    expected = encode_speed(e[:, 1], 0.045, 4, "mountain_car_published")
    assert torch.equal(f[:, sensors], expected)
    np.testing.assert_array_equal(_code(f[:, sensors]), published_bin("mountain_car",
                                                                        e[:, 1].numpy()))


def _code(inputs: torch.Tensor) -> np.ndarray:
    bits = ((inputs + 1) / 2).long().numpy()
    return bits @ (2 ** np.arange(bits.shape[1] - 1, -1, -1))
