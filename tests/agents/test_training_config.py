"""Any body and any controller through the trainer (torch_ising.agents.training_config, bodies,
agent files): an Embodiment or an unregistered EnvSpec trains, a layered topology trains and
reloads with its own mask, files of an unregistered body load their parameters with a warning
saying how to register it, and files without a stored mask load as before.

Sizes are distinct small primes: B = 3 agents, 5 trials of 13 sweeps; the Embodiment body has
D = 3, 5 sensors and 3 motors.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
import torch

from torch_ising.agents.embodied import EmbodiedAgents, make_embodiment
from torch_ising.agents.bodies import spec_from_embodiment
from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.agents.training import TrainingConfig, train_embodied
from torch_ising.envs.coding import decode_motors, encode_speed
from torch_ising._utils.io import load_npz, save_npz_atomic, settings_of
from torch_ising.lattice.reference import ReferenceCorrelations
from torch_ising.model.topology import Topology, embodied, layered

REF = ReferenceCorrelations.from_array(np.linspace(0.46, 0.72, 499))
B, D, N_SENSORS, N_MOTORS = 3, 3, 5, 3


def _pendulum_like() -> Embodiment:
    def reset(batch_size, generator, dtype):
        return torch.rand(batch_size, D, generator=generator, dtype=dtype) - 0.5

    def step(state, action):
        th, w, t = state.unbind(1)
        w = (w + 0.05 * (action.to(state.dtype) - torch.sin(th))).clamp(-1.0, 1.0)
        return torch.stack((th + w, w, t + 1.0), dim=1)

    top = embodied(1, N_SENSORS, N_MOTORS)  # only the counts matter: rewired per size
    return Embodiment(reset=reset, step=step,
                      sense=lambda s: encode_speed(s[:, 1], 1.0, N_SENSORS),
                      act=decode_motors, height=lambda s: torch.cos(s[:, 0]),
                      sensor_units=top.group("sensors"), motor_units=top.group("motors"),
                      name="My Pendulum")


def _config(**kw) -> TrainingConfig:
    base = dict(sizes=(2,), n_agents=B, trials=5, sweeps=13, seed=7, reset_every=2,
                backend="torch")
    base.update(kw)
    return TrainingConfig(**base)


def test_an_embodiment_trains_through_the_trainer_and_reloads_with_the_body(tmp_path):
    emb = _pendulum_like()
    config = _config(env=emb, sizes=(2, 7))
    assert config.env == "my-pendulum" and config.preset == "default"
    assert config.spec.n_sensors == N_SENSORS and config.spec.n_motors == N_MOTORS
    out = train_embodied(config, reference=REF)
    for nh, agents in out.items():
        n = N_SENSORS + nh + N_MOTORS
        assert agents.n_units == n and agents.n_hidden == nh
        assert agents.embodiment.motor_units == tuple(range(n - N_MOTORS, n))  # rewired
        assert agents.embodiment.step is emb.step
        assert agents.logs["mean_height"].shape == (5, B)
    # same seed, same agents; resumable from checkpoints like a registered body
    again = train_embodied(config, reference=REF)
    assert torch.equal(again[7].params.J, out[7].params.J)
    train_embodied(config, reference=REF, checkpoint_dir=tmp_path / "ck", max_trials=3)
    resumed = train_embodied(config, reference=REF, checkpoint_dir=tmp_path / "ck",
                             resume=True)
    assert torch.equal(resumed[7].params.J, out[7].params.J)
    # Files of an unregistered body: parameters load with a warning naming register_env ...
    paths = out[7].save(tmp_path / "agents")
    with pytest.warns(UserWarning, match=r"register_env\(EnvSpec\(name='my-pendulum'"):
        bare = EmbodiedAgents.load(paths)
    assert bare.embodiment is None and torch.equal(bare.params.J, out[7].params.J)
    with pytest.raises(ValueError, match="not registered"):
        bare.spec
    # ... and the whole agents when the body is passed
    back = EmbodiedAgents.load(paths, env=emb)
    assert back.env == "my-pendulum" and back.embodiment.sensor_units == tuple(range(5))
    assert torch.equal(back.params.h, out[7].params.h)


def test_a_layered_controller_trains_and_reloads_with_its_mask(tmp_path):
    config = _config(env="acrobot", sizes=(4,), topology=layered, learning_rate=40.0)
    assert config.as_settings()["topology"] == "torch_ising.model.topology.layered"
    agents = train_embodied(config, reference=REF)[4]
    mask = agents.topology.coupling_mask
    assert agents.topology.n_couplings() == 16 and embodied(4).n_couplings() == 30
    assert bool((agents.params.J[:, ~mask] == 0).all())
    assert float(agents.params.J[:, mask].abs().min()) > 0  # every allowed pair learned
    back = EmbodiedAgents.load(agents.save(tmp_path))
    assert torch.equal(back.topology.coupling_mask, mask)  # not rebuilt as embodied(4)
    assert back.topology.group("h2") == (6, 7) and back.n_hidden == 4
    assert back.topology.n_couplings() == 16 and torch.equal(back.params.J, agents.params.J)
    # a fixed Topology trains its one size; a wrong count of motor units is refused
    fixed = _config(env="acrobot", sizes=(4,), topology=layered(4))
    assert fixed.as_settings()["topology"].startswith("mask:")
    with pytest.raises(ValueError, match="one size"):
        _config(env="acrobot", sizes=(3,), topology=layered(4))
    with pytest.raises(ValueError, match="group 'motors' of 2 units"):
        _config(env="acrobot", sizes=(4,), topology=lambda nh, ns, nm: layered(nh, ns, nm + 1))


def test_default_runs_keep_their_settings_and_old_files_load_as_before(tmp_path):
    config = _config(env="mountain-car")
    assert "topology" not in config.as_settings() and config.preset == "paper"
    agents = train_embodied(config, reference=REF)[2]
    paths = agents.save(tmp_path)
    data = load_npz(paths[0])
    assert data["coupling_mask"].dtype == np.bool_
    assert np.array_equal(data["coupling_mask"], agents.topology.coupling_mask.numpy())
    # A file as written before masks were stored: no mask arrays, no groups in the settings.
    old = tmp_path / "old"
    for p in paths:
        d = load_npz(p)
        s = settings_of(d)
        for key in ("groups", "input_units"):
            s.pop(key)
        save_npz_atomic(old / p.name, {k: v for k, v in d.items()
                                       if k not in ("coupling_mask", "field_mask",
                                                    "settings_json")}, settings=s)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        back = EmbodiedAgents.load(sorted(old.glob("*.npz")))
    assert torch.equal(back.topology.coupling_mask, embodied(2).coupling_mask)
    assert torch.equal(back.params.J, agents.params.J) and back.env == "mountain-car"


def test_a_stored_mask_wins_over_the_rebuilt_one_and_bad_bodies_are_refused(tmp_path):
    # An agent over a sparse mask of the embodied layout (one hidden-motor pair cut).
    top = embodied(3)
    mask = top.coupling_mask.clone()
    mask[6, 8] = mask[8, 6] = False
    sparse = Topology.from_mask(mask, top.groups, top.field_mask, top.input_units)
    agents = EmbodiedAgents.new("mountain-car", 3, B, torch.Generator().manual_seed(3),
                                reference=REF, topology=sparse)
    back = EmbodiedAgents.load(agents.save(tmp_path))
    assert torch.equal(back.topology.coupling_mask, mask)
    assert back.topology.n_couplings() == top.n_couplings() - 1
    with pytest.raises(TypeError, match="registered body's name, an EnvSpec or an Embodiment"):
        TrainingConfig(env=42, sizes=(1,))
    with pytest.raises(ValueError, match="unknown environment"):
        TrainingConfig(env="no-such-body", sizes=(1,))


def test_spec_from_embodiment_reads_the_counts_and_the_state_width():
    spec = spec_from_embodiment(_pendulum_like(), name="pend_v2")
    assert spec.name == "pend-v2" and spec.state_dim == D
    assert (spec.n_sensors, spec.n_motors, spec.default_preset) == (N_SENSORS, N_MOTORS,
                                                                    "default")
    emb = make_embodiment(spec, n_hidden=11)
    assert emb.motor_units == (16, 17, 18) and math.isclose(
        float(emb.height(torch.zeros(1, D))[0]), 1.0)
