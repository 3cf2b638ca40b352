"""Fully visible Boltzmann machines fitted to data (torch_ising.learning.fully_visible).

Data: 20000 exact draws of a 5-unit teacher. The maximum-likelihood and the maximum
pseudo-likelihood estimates both have standard errors ~0.01 per parameter at this size
(pseudo-likelihood somewhat larger); within 0.05 (exact) and 0.06 (pseudo) of the teacher's
couplings and fields is ~5 standard errors, while a wrong factor (e.g. 2 s_i H_i written
s_i H_i) misses by > 0.2.
"""

from __future__ import annotations

import pytest
import torch

from torch_ising.learning.fully_visible import (fit_exact_likelihood, fit_pseudo_likelihood,
                                                ising_pseudo_log_likelihood, spins_of)
from torch_ising.model.exact import all_states, exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import fully_connected

N = 5


@pytest.fixture(scope="module")
def teacher_and_data():
    g = torch.Generator().manual_seed(1)
    teacher = IsingParams.random(1, fully_connected(N), g, field_scale=0.5,
                                 coupling_scale=0.5)
    p = exact_statistics(teacher, return_probabilities=True).probabilities[0]
    spins = all_states(N)[torch.multinomial(p, 20000, replacement=True, generator=g)]
    return teacher, (spins + 1) / 2


def test_exact_likelihood_recovers_the_teacher(teacher_and_data):
    teacher, data = teacher_and_data
    result = fit_exact_likelihood(data, steps=400, learning_rate=0.05)
    assert result.losses[-1] < result.losses[0]
    assert (result.model.couplings() - teacher.J).abs().max() < 0.05
    assert (result.model.fields() - teacher.h).abs().max() < 0.05


def test_pseudo_likelihood_recovers_the_teacher(teacher_and_data):
    teacher, data = teacher_and_data
    result = fit_pseudo_likelihood(data, steps=400, learning_rate=0.05)
    assert (result.model.couplings() - teacher.J).abs().max() < 0.06
    assert (result.model.fields() - teacher.h).abs().max() < 0.06


def test_pseudo_log_likelihood_is_the_sum_of_exact_conditionals():
    g = torch.Generator().manual_seed(2)
    params = IsingParams.random(1, fully_connected(4), g)
    states = all_states(4)
    p = exact_statistics(params, return_probabilities=True).probabilities[0]
    code = {tuple(s.tolist()): i for i, s in enumerate(states)}
    want = []
    for s in states:
        total = 0.0
        for i in range(4):
            flip = s.clone()
            flip[i] = -flip[i]
            a, b = p[code[tuple(s.tolist())]], p[code[tuple(flip.tolist())]]
            total += float(torch.log(a / (a + b)))
        want.append(total)
    got = ising_pseudo_log_likelihood(params.h[0], params.J[0], states)
    torch.testing.assert_close(got, torch.tensor(want, dtype=torch.float64))


def test_bad_data_is_named():
    with pytest.raises(ValueError, match="data entries must be 0 or 1"):
        spins_of(torch.tensor([[1.0, -1.0]]))
    with pytest.raises(ValueError, match="exceeds 20"):
        fit_exact_likelihood(torch.zeros(3, 21), steps=1)
    with pytest.raises(ValueError, match="steps must be an int >= 1"):
        fit_pseudo_likelihood(torch.zeros(3, 4), steps=0)
