"""Spin-bath agents through their joint network: the sampled heat capacity against exact
enumeration, and a resumed training against an uninterrupted one."""

import numpy as np
import pytest
import torch

from torch_ising.envs.spin_bath import SpinBathParams, exact_heat_capacity
from torch_ising.experiments.spin_bath_agents import (load_spin_bath_agents,
                                                      spin_bath_heat_capacity,
                                                      train_spin_bath_agents)


def test_sampled_heat_capacity_matches_enumeration(tmp_path):
    params = train_spin_bath_agents(2, tmp_path, n_agents=2, trials=10, sweeps=300)
    betas = np.array([0.4, 1.0, 2.5])
    res = spin_bath_heat_capacity(params, betas, sweeps=40_000, warmup=500,
                                  generator=torch.Generator().manual_seed(5))
    exact = exact_heat_capacity(params, SpinBathParams(), torch.as_tensor(betas)).numpy()
    # 4e4 sweeps of an 16-spin system with autocorrelation times of a few sweeps: the
    # relative standard error of a variance is ~sqrt(2 tau / T) ~ 1-2%; 8% is > 4 sigma
    np.testing.assert_allclose(res["heat_capacity"], exact, rtol=0.08)
    np.testing.assert_allclose(res["per_unit"], res["heat_capacity"] / 16)


def test_a_resumed_training_is_the_uninterrupted_one(tmp_path):
    whole = train_spin_bath_agents(1, tmp_path / "a", n_agents=2, trials=8, sweeps=200,
                                   checkpoint_every=2)
    train_spin_bath_agents(1, tmp_path / "b", n_agents=2, trials=4, sweeps=200,
                           checkpoint_every=2)
    for f in (tmp_path / "b").glob("nh01-agent*.npz"):
        f.unlink()  # keep only the checkpoint: the run goes on from trial 4
    resumed = train_spin_bath_agents(1, tmp_path / "b", n_agents=2, trials=8, sweeps=200,
                                     checkpoint_every=2)
    torch.testing.assert_close(resumed.J, whole.J, rtol=0, atol=0)
    torch.testing.assert_close(load_spin_bath_agents(tmp_path / "b", 1).J, whole.J)


def test_a_checkpoint_of_other_settings_is_refused(tmp_path):
    train_spin_bath_agents(1, tmp_path, n_agents=2, trials=2, sweeps=50, checkpoint_every=1)
    for f in tmp_path.glob("nh01-agent*.npz"):
        f.unlink()
    with pytest.raises(ValueError, match="other settings"):
        train_spin_bath_agents(1, tmp_path, n_agents=2, trials=4, sweeps=60)
