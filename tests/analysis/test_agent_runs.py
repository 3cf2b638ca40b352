"""Tests of analysis.agent_runs.goal_rate: the probability that a run reaches the goal (Fig. 7).

Trajectories and Zipf counts of the same module are tested in test_beta_sweep.py and
test_zipf.py.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.analysis.agent_runs import goal_rate
from torch_ising.model.params import IsingParams
from torch_ising.lattice.reference import ReferenceCorrelations

REF = ReferenceCorrelations.from_array(np.linspace(0.45, 0.73, 997))


def _pumping_and_idle(n_idle: int) -> EmbodiedAgents:
    """Acrobot agents (N_h = 1): agent 0 pumps energy, the next ``n_idle`` apply no torque.

    Agent 0 torques against the first link's angular velocity (the sensor MSB is its sign,
    the hidden unit copies it, both motors take the opposite sign; near-deterministic at
    beta = 10), which lifts the heavy Acrobot over y = 1.8 within a few hundred sweeps (as
    in test_task_difficulty). The idle agents' motor fields pin the motors opposite (mean
    torque 0), so the links hang near y = -2 and never reach the goal.
    """
    agents = EmbodiedAgents.new("acrobot", 1, 1 + n_idle, torch.Generator().manual_seed(3),
                                reference=REF)
    topo = agents.params.topology
    p = IsingParams.zeros(1 + n_idle, topo)
    h, J = p.h.clone(), p.J.clone()
    hidden, (m0, m1) = topo.group("hidden")[0], topo.group("motors")
    J[0, 0, hidden] = J[0, hidden, 0] = 0.9
    J[0, hidden, m0] = J[0, m0, hidden] = J[0, hidden, m1] = J[0, m1, hidden] = -0.3
    h[1:, m0], h[1:, m1] = 50.0, -50.0
    agents.params = IsingParams(h, J, topo)
    return agents


def test_each_agent_gets_its_own_rate():
    # 3 agents x 5 runs x 2 betas in one batch: a wrong reshape would mix the pumping agent's
    # successes into the idle ones' rows or into the other beta's column.
    agents = _pumping_and_idle(2)
    rate = goal_rate(agents, [10.0, 0.05], 1500, runs=5, seed=7)
    assert rate.shape == (3, 2)
    assert rate[0, 0] == 1.0  # pumping at beta = 10 reaches y > 1.8 in every run
    assert np.all(rate[1:] == 0.0)  # no torque never lifts the links
    # at beta = 0.05 the pumping agent's motors are nearly random: too weak to lift the links
    assert rate[0, 1] == 0.0
    assert np.all(rate * 5 == np.round(rate * 5))  # multiples of 1 / runs


def test_deterministic_with_a_seed():
    agents = _pumping_and_idle(1)
    # at beta = 3 the pumping agent succeeds in about half of its runs (5 of 11 with seed 2;
    # all or none of 11 would have odds below 1%), so the rate is really drawn by chance
    a = goal_rate(agents, [3.0], 1500, runs=11, seed=2)
    b = goal_rate(agents, [3.0], 1500, runs=11, seed=2)
    assert np.array_equal(a, b)
    assert 0.0 < a[0, 0] < 1.0 and a[1, 0] == 0.0


def test_bad_input():
    agents = _pumping_and_idle(1)
    with pytest.raises(ValueError, match="runs"):
        goal_rate(agents, [1.0], 10, runs=0)
    with pytest.raises(ValueError, match="n_sweeps"):
        goal_rate(agents, [1.0], 2.5)
    with pytest.raises(ValueError, match="betas is empty"):
        goal_rate(agents, [], 10)
    with pytest.raises(ValueError, match="beta"):
        goal_rate(agents, [float("nan")], 10)
