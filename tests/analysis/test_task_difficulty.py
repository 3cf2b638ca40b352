"""Tests of analysis.task_difficulty: determinism and the success criterion."""

from __future__ import annotations

import math

import pytest
import torch

from torch_ising.analysis.task_difficulty import (
    random_controllers,
    success_of,
    task_difficulty,
)
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import embodied


def test_deterministic_with_a_seed():
    a = task_difficulty("mountain-car", n_controllers=37, n_hidden=3, sweeps=300, seed=11)
    b = task_difficulty("mountain-car", n_controllers=37, n_hidden=3, sweeps=300, seed=11)
    c = task_difficulty("mountain-car", n_controllers=37, n_hidden=3, sweeps=300, seed=12)
    assert torch.equal(a.success, b.success) and torch.equal(a.first_success, b.first_success)
    assert not torch.equal(a.first_success, c.first_success)
    assert a.success.shape == (37,) and 0.0 <= a.rate <= 1.0


def test_random_controllers_respect_the_topology_and_range():
    p = random_controllers(13, 5, torch.Generator().manual_seed(0))
    topo = embodied(5)
    assert p.h.abs().max() <= 2.0 and p.J.abs().max() <= 2.0
    assert p.h.abs().max() > 1.5  # uniform over [-2, 2], not [-1, 1]
    assert torch.all(p.h[:, list(topo.group("sensors"))] == 0)
    assert torch.all(p.J[:, ~topo.coupling_mask] == 0)


def _motor_driven(n_hidden: int, push: float, batch: int) -> IsingParams:
    """Controllers whose motors are pinned at sign(push) by their fields (action = sign)."""
    topo = embodied(n_hidden)
    p = IsingParams.zeros(batch, topo)
    h = p.h.clone()
    h[:, list(topo.group("motors"))] = push
    return IsingParams(h, p.J, topo)


def test_success_criterion_mountain_car():
    gen = torch.Generator().manual_seed(2)
    # Always pushing left: the car cannot climb the right hill from the valley in 300 steps.
    fail, first = success_of(_motor_driven(2, -50.0, 7), "mountain-car", 300, gen)
    assert not fail.any() and torch.all(first == -1)
    # Bang-bang on the velocity sign pumps energy and reaches x = pi/6 within 1000 sweeps:
    # the sensor MSB is the speed's sign (input +-1 beats the 0.9 coupling), the hidden unit
    # copies it (0.9 beats 2 x 0.3 from the motors), both motors copy the hidden unit; at
    # beta = 10 every such choice is made with probability > 1 - e^-4. The published coding
    # reads v = 0 as bin 7 (MSB "moving left"), so a car that reaches the left wall first
    # stays pinned there pushing left: only the cars that reach the right end first succeed
    # (with the uniform coding, v = 0 reads bin 8 and every car got out and succeeded).
    topo = embodied(1)
    p = IsingParams.zeros(5, topo)
    J = p.J.clone()
    sensor_msb, hidden, motors = 0, topo.group("hidden")[0], topo.group("motors")
    J[:, sensor_msb, hidden] = J[:, hidden, sensor_msb] = 0.9
    for m in motors:
        J[:, hidden, m] = J[:, m, hidden] = 0.3
    ok, first = success_of(IsingParams(p.h, J, topo), "mountain-car", 1000, gen, beta=10.0)
    assert ok.any()
    assert torch.all((first[ok] > 0) & (first[ok] <= 1000)) and torch.all(first[~ok] == -1)


def test_success_criterion_acrobot():
    gen = torch.Generator().manual_seed(3)
    # No torque at all (motors opposite: mean 0): the links hang near the bottom, y ~ -2.
    topo = embodied(1)
    p = IsingParams.zeros(4, topo)
    h = p.h.clone()
    m0, m1 = topo.group("motors")
    h[:, m0], h[:, m1] = 50.0, -50.0
    fail, _ = success_of(IsingParams(h, p.J, topo), "acrobot", 500, gen)
    assert not fail.any()
    # Torque against the first link's angular velocity (its sign is the sensor MSB; the
    # hidden unit copies it, the motors take the opposite sign; near-deterministic at
    # beta = 10) pumps the heavy Acrobot over y = 1.8 in a few hundred sweeps.
    J = p.J.clone()
    hidden, motors = topo.group("hidden")[0], topo.group("motors")
    J[:, 0, hidden] = J[:, hidden, 0] = 0.9
    for m in motors:
        J[:, hidden, m] = J[:, m, hidden] = -0.3
    ok, first = success_of(IsingParams(p.h, J, topo), "acrobot", 5000, gen, beta=10.0)
    assert ok.all() and torch.all(first > 0)


def test_bad_input():
    with pytest.raises(ValueError, match="n_controllers"):
        task_difficulty("acrobot", n_controllers=0)
    with pytest.raises(ValueError, match="unknown environment"):
        task_difficulty("pendulum")
    assert math.isfinite(task_difficulty("acrobot", 5, 1, sweeps=10).stderr)
