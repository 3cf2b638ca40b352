"""The environment registry (torch_ising.envs.registry): a toy body registered and used through
the whole library, aliases, refusals, and the built-in bodies resolving exactly as before.

Shapes of the toy body are distinct small primes so a swapped axis cannot pass: B = 11 chains,
state D = 13, 5 sensor bits, N_h = 7 hidden units, 3 motors (N = 15).
"""

from __future__ import annotations

import types
from dataclasses import dataclass

import numpy as np
import pytest
import torch

import torch_ising.envs as envs
from torch_ising.agents.embodied import (
    EmbodiedAgents,
    env_params,
    make_embodiment,
)
from torch_ising.envs import acrobot, kernel_forms, mountain_car, registry
from torch_ising.envs.coding import decode_motors, encode_speed, speed_bin_edges
from torch_ising.envs.registry import (
    DifficultyProtocol,
    EnvSpec,
    get_env,
    register_env,
    registered_envs,
    split_preset_name,
)
from torch_ising.lattice.reference import ReferenceCorrelations

B, D, N_SENSORS, N_HIDDEN, N_MOTORS = 11, 13, 5, 7, 3
REF = ReferenceCorrelations.from_array(np.linspace(0.45, 0.73, 997))


# ----- a toy body ------------------------------------------------------------------------------
@dataclass(frozen=True)
class ToyParams:
    push: float = 0.01
    goal: float = 0.04
    speed_coding: str = "uniform"

    @classmethod
    def paper(cls) -> "ToyParams":
        return cls()

    @classmethod
    def fast(cls) -> "ToyParams":
        return cls(push=0.1)


def _toy_module() -> types.ModuleType:
    m = types.ModuleType("toy_body")
    m.STATE_DIM = D

    def reset(params, batch_size, generator=None, dtype=torch.float64, device=None):
        return 0.1 * torch.rand(batch_size, D, dtype=dtype, device=device,
                                generator=generator) - 0.05

    def step(state, action, params, *, check=True):
        return (state + params.push * action.to(state.dtype)[:, None]).clamp(-1.0, 1.0)

    m.reset, m.step = reset, step
    m.observation = lambda state, params: state.clone()
    m.height = lambda state, params: state[:, 0]
    m.sensor_speed = lambda state, params: state[:, 1]
    m.sensor_range = lambda params: 1.0
    m.goal_reached = lambda state, params: state[:, 0] > params.goal
    m.state_bounds = lambda params: (-np.ones(D), np.ones(D))
    return m


TOY = _toy_module()
DRAWN: list = []


def _toy_spec(**changes) -> EnvSpec:
    fields = dict(name="toy-body", module=TOY, params_type=ToyParams,
                  presets={"paper": ToyParams.paper, "fast": ToyParams.fast},
                  aliases=("toy",), n_sensors=N_SENSORS, n_motors=N_MOTORS, title="Toy",
                  difficulty=DifficultyProtocol(sweeps=3, paper_rate=None),
                  plot_trajectory=lambda params, states, ax, **kw: DRAWN.append(states.shape))
    fields.update(changes)
    return EnvSpec(**fields)


@pytest.fixture
def clean_registry(monkeypatch):
    """Registrations made by a test vanish after it (the registry's tables are copied)."""
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))


def test_a_registered_toy_body_runs_through_the_library(clean_registry, tmp_path):
    spec = register_env(_toy_spec())
    assert get_env("toy-body") is spec and get_env(" Toy_Body ") is spec and get_env("toy") is spec
    assert registered_envs()[-1] == "toy-body"
    assert split_preset_name("toy_body_fast") == (spec, "fast")
    assert envs.preset("toy-body") == ToyParams() and envs.module_for(ToyParams()) is TOY

    emb = make_embodiment("toy", n_hidden=N_HIDDEN)
    assert emb.sensor_units == tuple(range(N_SENSORS))
    assert emb.motor_units == tuple(range(N_SENSORS + N_HIDDEN, N_SENSORS + N_HIDDEN + N_MOTORS))
    assert emb.kernel is None and emb.name == "toy-body-paper"
    state = emb.reset(B, torch.Generator().manual_seed(0), torch.float64)
    assert state.shape == (B, D)
    sensed = emb.sense(state)
    assert sensed.shape == (B, N_SENSORS)
    assert torch.equal(sensed, encode_speed(state[:, 1], 1.0, N_SENSORS, "uniform"))
    action = emb.act(torch.ones(B, N_MOTORS, dtype=torch.float64))
    assert torch.equal(emb.step(state, action), state + 0.01)
    assert emb.goal_reached(state).shape == (B,) and emb.goal_reached(state).dtype == torch.bool

    # Agents, their files and the eager sweep: N = 5 + 7 + 3, read back with the body's counts.
    agents = EmbodiedAgents.new("toy_body", N_HIDDEN, B, torch.Generator().manual_seed(1),
                                reference=REF)
    n = N_SENSORS + N_HIDDEN + N_MOTORS
    assert agents.env == "toy-body" and agents.preset == "paper" and agents.n_units == n
    assert agents.references.shape == (B, n, n - 1)
    back = EmbodiedAgents.load(agents.save(tmp_path))
    assert back.env == "toy-body" and back.n_hidden == N_HIDDEN
    assert back.topology.group("motors") == emb.motor_units

    from torch_ising.agents.rollout import rollout
    r = rollout(agents, 5, backend="auto", generator=torch.Generator().manual_seed(2))
    assert r.env_states.shape == (5, B, D) and r.unit_states.shape == (5, B, n)

    # Task difficulty with the body's protocol (3 sweeps) and its goal.
    from torch_ising.analysis.task_difficulty import PROTOCOL, task_difficulty
    assert PROTOCOL["toy-body"] == 3
    td = task_difficulty("toy", n_controllers=B, n_hidden=N_HIDDEN, seed=4)
    assert td.env == "toy-body" and td.sweeps == 3 and td.success.shape == (B,)

    # Titles and drawing hooks.
    from torch_ising.analysis.figures import ENV_TITLES
    from torch_ising.envs.plotting import plot_trajectory
    assert ENV_TITLES["toy-body"] == "Toy"
    plot_trajectory(ToyParams(), np.zeros((B, D)), ax=object())
    assert DRAWN[-1] == (B, D)
    with pytest.raises(NotImplementedError, match="draw_state"):
        envs.plotting.render_rgb("toy", np.zeros(D))


def test_a_toy_body_trains_and_resumes(clean_registry, tmp_path):
    from torch_ising.agents.training import TrainingConfig, train_embodied

    register_env(_toy_spec())
    config = TrainingConfig(env="toy", sizes=(N_HIDDEN,), n_agents=B, trials=4, sweeps=3,
                            reset_every=2, backend="auto")
    assert config.env == "toy-body"
    whole = train_embodied(config, reference=REF)[N_HIDDEN]
    train_embodied(config, checkpoint_dir=tmp_path, reference=REF, checkpoint_every=1,
                   max_trials=3)
    resumed = train_embodied(config, checkpoint_dir=tmp_path, reference=REF, resume=True)
    assert torch.equal(resumed[N_HIDDEN].params.J, whole.params.J)
    assert whole.params.J.shape == (B, N_SENSORS + N_HIDDEN + N_MOTORS,
                                    N_SENSORS + N_HIDDEN + N_MOTORS)
    with pytest.raises(ValueError, match=r"preset must be one of \['paper', 'fast'\]"):
        TrainingConfig(env="toy", sizes=(1,), preset="classic")


def test_authors_files_of_a_toy_body_load_with_its_counts(clean_registry, tmp_path):
    register_env(_toy_spec())
    n = N_SENSORS + N_HIDDEN + N_MOTORS
    for k in range(2):
        np.savez(tmp_path / f"nh{N_HIDDEN:02d}-agent{k}.npz", h=np.zeros(n), J=np.zeros((n, n)),
                 c_reference=np.zeros((n, n - 1)), m_target=np.zeros(n))
    agents = EmbodiedAgents.from_authors(tmp_path, "toy")
    assert agents.n_hidden == N_HIDDEN and agents.n_agents == 2
    assert agents.topology.group("sensors") == tuple(range(N_SENSORS))


def test_names_are_normalized_and_preset_names_split():
    mc = mountain_car.SPEC
    for spelling in ("mountain-car", "mountain_car", "Mountain_Car", " MOUNTAIN-CAR "):
        assert get_env(spelling) is mc
    assert get_env(mc) is mc
    assert split_preset_name("mountain_car_paper") == (mc, "paper")
    assert split_preset_name("acrobot-classic") == (acrobot.SPEC, "classic")
    assert split_preset_name("acrobot") == (acrobot.SPEC, "paper")


def test_duplicates_and_alias_clashes_are_refused(clean_registry):
    first = register_env(_toy_spec())
    with pytest.raises(ValueError, match="'toy-body' is already registered; pass replace=True"):
        register_env(_toy_spec())
    second = register_env(_toy_spec(title="Toy 2", aliases=("toy2",)), replace=True)
    assert get_env("toy-body") is second is not first and get_env("toy2") is second
    with pytest.raises(ValueError, match="unknown environment 'toy'"):
        get_env("toy")  # the replaced spec's alias went with it
    with pytest.raises(ValueError, match="'mountain-car' of 'other' is already taken by env "
                                         "'mountain-car'"):
        register_env(_toy_spec(name="other", aliases=("mountain_car",)), replace=True)
    with pytest.raises(ValueError, match="'toy2' of 'third' is already taken by env 'toy-body'"):
        register_env(_toy_spec(name="third", aliases=("toy2",)))


def test_unknown_names_list_the_registered_ones():
    with pytest.raises(ValueError, match=r"unknown environment 'pendulum'; known environments: "
                                         r"\['acrobot', 'cartpole', 'mountain-car'\]"):
        get_env("pendulum")
    with pytest.raises(ValueError, match=r"unknown environment preset 'acrobot_hard'; expected "
                                         r"one of \['acrobot_classic', 'acrobot_paper'"):
        split_preset_name("acrobot_hard")
    with pytest.raises(TypeError, match="env must be a string"):
        get_env(3)


def test_bad_specs_are_refused(clean_registry):
    with pytest.raises(ValueError, match="lower case words"):
        _toy_spec(name="Toy Body")
    incomplete = types.ModuleType("incomplete")
    incomplete.__dict__.update({k: v for k, v in vars(TOY).items() if k != "goal_reached"})
    with pytest.raises(ValueError, match=r"lacks the functions \['goal_reached'\]"):
        _toy_spec(module=incomplete)
    with pytest.raises(ValueError, match="default_preset 'paper'"):
        _toy_spec(presets={"fast": ToyParams.fast})
    with pytest.raises(ValueError, match="n_sensors must be an int in 1..16"):
        _toy_spec(n_sensors=0)
    with pytest.raises(ValueError, match="difficulty protocol's preset 'hard'"):
        _toy_spec(difficulty=DifficultyProtocol(sweeps=3, preset="hard"))
    with pytest.raises(TypeError, match="preset 'paper' makes a MountainCarParams"):
        register_env(_toy_spec(presets={"paper": mountain_car.MountainCarParams.paper}))
    with pytest.raises(TypeError, match="takes an EnvSpec"):
        register_env("toy-body")


# ----- the built-in bodies, exactly as before the registry ---------------------------------------
BUILT_INS = [("mountain-car", mountain_car, kernel_forms.MOUNTAIN_CAR,
              mountain_car.MountainCarParams),
             ("acrobot", acrobot, kernel_forms.ACROBOT, acrobot.AcrobotParams)]


@pytest.mark.parametrize("name, module, kernel, cls", BUILT_INS)
@pytest.mark.parametrize("preset", ["paper", "classic"])
def test_built_ins_resolve_to_the_same_params_as_before(name, module, kernel, cls, preset):
    expected = getattr(cls, preset)()
    assert env_params(name, preset) == expected
    assert env_params(name.replace("-", "_"), preset) == expected
    assert envs.preset(f"{name.replace('-', '_')}_{preset}") == expected
    spec = get_env(name)
    assert (spec.module, spec.kernel, spec.params_type) == (module, kernel, cls)
    assert envs.module_for(expected) is module
    assert get_env(name).n_sensors == 4 and get_env(name).n_motors == 2


def test_the_old_tables_are_views_of_the_registry():
    from torch_ising.commands.figure_args import ENVS
    from torch_ising.analysis.figures import ENV_TITLES
    from torch_ising.analysis.task_difficulty import PAPER_RATES, PROTOCOL
    from torch_ising.envs.registration import ENV_IDS

    assert tuple(ENVS) == ("mountain-car", "acrobot", "cartpole") == registered_envs()
    assert dict(ENV_TITLES) == {"mountain-car": "Mountain Car", "acrobot": "Acrobot",
                                "cartpole": "CartPole"}
    assert dict(PROTOCOL) == {"mountain-car": 1000, "acrobot": 5000, "cartpole": 1000}
    assert dict(PAPER_RATES) == {"mountain-car": 0.061, "acrobot": 0.031}
    assert dict(ENV_IDS) == {
        "torch_ising/MountainCarPaper-v0": ("mountain_car_paper", 50_000),
        "torch_ising/MountainCarClassic-v0": ("mountain_car_classic", 200),
        "torch_ising/AcrobotPaper-v0": ("acrobot_paper", 50_000),
        "torch_ising/AcrobotClassic-v0": ("acrobot_classic", 500)}
    assert sorted(envs.PRESETS) == ["acrobot_classic", "acrobot_paper", "cartpole_classic",
                                    "cartpole_swing_up", "mountain_car_classic",
                                    "mountain_car_paper"]


def _old_embodiment(module, params, kernel, n_hidden: int):
    """make_embodiment as it was written before the registry (4 bits, 2 motors, N_h hidden)."""
    v_max = module.sensor_range(params)
    sense = lambda e: encode_speed(module.sensor_speed(e, params), v_max, 4,  # noqa: E731
                                   params.speed_coding)
    return dict(sense=sense, step=lambda e, a: module.step(e, a, params, check=False),
                height=lambda e: module.height(e, params),
                goal=lambda e: module.goal_reached(e, params),
                sensor_units=(0, 1, 2, 3), motor_units=(4 + n_hidden, 5 + n_hidden),
                # the old kernel's constants (pack_env) and speed bin edges, in one row
                constants=np.concatenate((
                    [float(getattr(params, f)) for f in (
                        kernel_forms.MOUNTAIN_CAR_FIELDS if module is mountain_car
                        else kernel_forms.ACROBOT_FIELDS)],
                    speed_bin_edges(float(v_max), 4, params.speed_coding))))


def _fixed_states(module, params) -> torch.Tensor:
    """B states spread over the state box, with the speed sensor at 0 and at both ends."""
    low, high = module.state_bounds(params)
    u = torch.linspace(0, 1, B, dtype=torch.float64)[:, None]
    states = torch.as_tensor(low) + (torch.as_tensor(high) - torch.as_tensor(low)) * u
    col = 1 if module is mountain_car else 2
    states[B // 2, col] = 0.0  # v = 0: where the published codings differ from the uniform one
    return states


@pytest.mark.parametrize("name, module, kernel, cls", BUILT_INS)
@pytest.mark.parametrize("preset", ["paper", "classic"])
def test_make_embodiment_of_built_ins_equals_the_old_one(name, module, kernel, cls, preset):
    params = getattr(cls, preset)()
    new = make_embodiment(name, n_hidden=N_HIDDEN, preset=preset)
    old = _old_embodiment(module, params, kernel, N_HIDDEN)
    states = _fixed_states(module, params)
    assert new.name == f"{name}-{preset}"
    assert new.sensor_units == old["sensor_units"] and new.motor_units == old["motor_units"]
    assert new.kernel.body is kernel and new.kernel.n_sensors == 4
    assert new.kernel.state_dim == module.STATE_DIM
    assert np.array_equal(new.kernel.constants, old["constants"])
    assert torch.equal(new.sense(states), old["sense"](states))
    assert torch.equal(new.height(states), old["height"](states))
    assert torch.equal(new.goal_reached(states), old["goal"](states))
    for a in (-1.0, 0.0, 1.0):
        action = torch.full((B,), a, dtype=torch.float64)
        assert torch.equal(new.step(states, action), old["step"](states, action))
    motors = torch.tensor([[-1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])
    assert torch.equal(new.act(motors), decode_motors(motors))
    gen_new, gen_old = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    assert torch.equal(new.reset(B, gen_new, torch.float64),
                       module.reset(params, B, gen_old, dtype=torch.float64))


def test_the_kernel_form_is_found_from_the_spec():
    pytest.importorskip("numba")
    from torch_ising.sampler.backends.numba_cpu import kernel_environment

    emb = make_embodiment("mountain-car", n_hidden=2)
    state = emb.reset(B, torch.Generator().manual_seed(0), torch.float64)
    assert kernel_environment(emb, state).form is emb.kernel
    # no compiled form, or one that does not fit the chains: None
    import dataclasses
    assert kernel_environment(dataclasses.replace(emb, kernel=None), state) is None
    assert kernel_environment(emb, torch.zeros(B, 3, dtype=torch.float64)) is None
    assert kernel_environment(dataclasses.replace(emb, sensor_units=(0, 1, 2)), state) is None
    # the speed sensor's edges follow the constants
    assert np.array_equal(emb.kernel.constants[6:],
                          speed_bin_edges(0.045, 4, "mountain_car_published"))
