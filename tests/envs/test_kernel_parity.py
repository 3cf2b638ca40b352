"""The compiled form of every registered body equals its torch functions (the parity check,
``envs.kernel_check.check_kernel_body``): sensor inputs exactly, a step under each action and
the height to 1e-9 in float64 (cos/sin may round differently), on starts, random-action
rollouts and states of the (widened) state box, under every preset. The library runs a
compiled form without checking it at run time, so this is what stands behind the compiled
backends' numbers. The check must be able to fail: forms broken in one function are caught,
each by its name."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import torch

pytest.importorskip("numba")

from torch_ising.envs import kernel_forms, registry  # noqa: E402
from torch_ising.envs.kernel_check import check_kernel_body, kernel_check_states  # noqa: E402
from torch_ising.envs.registry import EnvSpec, get_env  # noqa: E402
from torch_ising.sampler.kernel_body import KernelBody, kernel_function  # noqa: E402


@pytest.fixture
def bodies(monkeypatch):
    """Every body of the library (the paper's and CartPole), registered in a registry copy
    that vanishes after the test."""
    monkeypatch.setattr(registry, "_SPECS", dict(registry._SPECS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    cartpole = importlib.import_module("torch_ising.envs.cartpole")
    registry.register_env(cartpole.SPEC, replace=True)
    return [s for s in registry.registered_specs() if s.kernel is not None]


def test_every_registered_body_with_a_compiled_form_agrees_with_its_torch_functions(bodies):
    assert {s.name for s in bodies} >= {"mountain-car", "acrobot", "cartpole"}
    for spec in bodies:
        for preset in spec.presets:
            params = spec.params(preset)
            if spec.kernel_form(params) is None:
                continue
            n = check_kernel_body(spec, preset)
            assert n >= 64 * 256, (spec.name, preset)


def test_the_states_cover_the_clipping_branches():
    spec = get_env("mountain-car")
    params = spec.params("paper")
    states = kernel_check_states(spec, params)
    low, high = spec.state_bounds(params)
    assert bool((states[:, 0] <= low[0]).any()) and bool((states[:, 0] >= high[0]).any())
    assert bool((states[:, 1] == 0).any())  # v = 0: where the published coding differs


@kernel_function
def _height_plus(state, p):
    return kernel_forms.mountain_car_height(state, p) + 1e-6


@kernel_function
def _sense_flipped(state, p, out):
    kernel_forms.mountain_car_sense(state, p, out)
    out[3] = -out[3]


@kernel_function
def _step_slow(state, a, p):
    kernel_forms.mountain_car_step(state, 0.5 * a, p)


@pytest.mark.parametrize("broken, what", [
    ({"height": _height_plus}, "compiled height"),
    ({"sense": _sense_flipped}, "compiled sense"),
    ({"step": _step_slow}, r"compiled step \(action -1\)"),
])
def test_a_form_broken_in_one_function_is_caught_by_name(broken, what):
    mc = kernel_forms.MOUNTAIN_CAR
    parts = {"step": mc.step, "sense": mc.sense, "height": mc.height, **broken}
    spec = get_env("mountain-car")
    wrong = EnvSpec(name="mountain-car", module=spec.module, params_type=spec.params_type,
                    presets=dict(spec.presets), kernel=KernelBody(pack=mc.pack, **parts))
    with pytest.raises(ValueError, match=what):
        check_kernel_body(wrong)


def test_the_acrobot_has_no_compiled_form_under_torque_noise():
    import dataclasses
    spec = get_env("acrobot")
    noisy = dataclasses.replace(spec.params("paper"), torque_noise_max=0.1)
    assert spec.kernel_form(noisy) is None and spec.kernel_form(spec.params("paper"))
    states = torch.zeros(3, 4, dtype=torch.float64)
    assert check_kernel_body(spec, "paper", states=states) == 3
    assert np.isfinite(spec.kernel_form().constants).all()
