"""Preset names and the params -> module lookup."""

import pytest

import torch_ising.envs as envs
from torch_ising.envs import acrobot, mountain_car


def test_presets_and_aliases():
    assert envs.preset("mountain_car") == envs.MountainCarParams.paper()
    assert envs.preset("acrobot") == envs.AcrobotParams.paper()
    assert envs.preset("acrobot_classic") == envs.AcrobotParams()
    assert envs.module_for(envs.preset("mountain_car_classic")) is mountain_car
    module, params = envs.resolve("acrobot_paper")
    assert module is acrobot and params.link_mass_1 == 1.75


def test_bad_names_and_types():
    with pytest.raises(ValueError, match="unknown environment preset 'pendulum'"):
        envs.preset("pendulum")
    with pytest.raises(TypeError, match="MountainCarParams, AcrobotParams or CartPoleParams"):
        envs.module_for(object())


def test_params_are_frozen_plain_floats():
    p = envs.MountainCarParams.paper()
    with pytest.raises(AttributeError):
        p.max_speed = 1.0
    for params in (p, envs.AcrobotParams.paper()):
        for name, value in vars(params).items():
            if name == "speed_coding":  # a name; kernels get its float64 bin edges
                assert value in envs.SPEED_CODINGS
                continue
            assert type(value) in (float, bool)  # a numba kernel can take every field
