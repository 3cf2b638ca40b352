"""Learning rules as data (torch_ising.learning.rules): the paper's rule unchanged, plain
moment matching recovering a teacher exactly, and named errors."""

from __future__ import annotations

import pytest
import torch

from torch_ising.model.exact import exact_statistics
from torch_ising.learning.learner import CriticalLearner
from torch_ising.learning.rules import (
    LEARNING_RULES,
    CriticalRule,
    MomentMatching,
    boltzmann_update,
    register_learning_rule,
)
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import bipartite, fully_connected

B, N = 3, 5


def critical_learning_update(params, means, correlations, references, m_target=None,
                             learning_rate=0.01, clip=None):
    """One step of the paper's rule, as the learner takes it."""
    from torch_ising.learning.rules import CriticalRule, boltzmann_update
    return boltzmann_update(params, means, correlations, CriticalRule(references, m_target),
                            learning_rate, clip)


def _teacher(topology, seed: int = 1) -> IsingParams:
    g = torch.Generator().manual_seed(seed)
    return IsingParams.random(B, topology, g, field_scale=0.5, coupling_scale=0.5)


def test_critical_rule_is_the_papers_update():
    g = torch.Generator().manual_seed(2)
    params = _teacher(fully_connected(N))
    refs = torch.rand(B, N, N - 1, generator=g, dtype=torch.float64).sort(
        -1, descending=True).values
    ex = exact_statistics(params)
    a = critical_learning_update(params, ex.means, ex.correlations, refs, learning_rate=0.1)
    b = boltzmann_update(params, ex.means, ex.correlations, CriticalRule(refs), 0.1)
    assert torch.equal(a.J, b.J) and torch.equal(a.h, b.h)
    assert not torch.equal(a.J, params.J)  # the step moved something: the check can fail


@pytest.mark.parametrize("topology", [fully_connected(N), bipartite(3, 2)])
def test_moment_matching_learns_a_teachers_moments_exactly(topology):
    """Noise-free (exact statistics) Boltzmann learning is gradient ascent of a concave
    log-likelihood, so it converges to the teacher; 1500 steps at mu = 0.3 bring every
    parameter within 1e-3 (measured ~1e-5), a missing mask or sign would not."""
    teacher = _teacher(topology)
    ex = exact_statistics(teacher)
    learner = CriticalLearner(IsingParams.zeros(B, topology), rule=MomentMatching(
        ex.means, ex.correlations), learning_rate=0.3, exact=True)
    errors = learner.run(1500)
    assert learner.references is None
    assert float((learner.params.J - teacher.J).abs().max()) < 1e-3
    assert float((learner.params.h - teacher.h).abs().max()) < 1e-3
    assert float(errors[-1].max()) < 1e-4 < float(errors[0].min())


def test_rules_are_registered_and_bad_input_is_named():
    assert LEARNING_RULES["critical"] is CriticalRule
    assert LEARNING_RULES["moment-matching"] is MomentMatching
    with pytest.raises(ValueError, match="registered already"):
        register_learning_rule("critical", CriticalRule)
    params = IsingParams.zeros(B, fully_connected(N))
    with pytest.raises(ValueError, match="needs references"):
        CriticalLearner(params)
    with pytest.raises(TypeError, match="rule must have targets"):
        CriticalLearner(params, rule=object())
    with pytest.raises(ValueError, match="must match"):
        MomentMatching(torch.zeros(N, dtype=torch.float64),
                       torch.zeros(N + 1, N + 1, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"lie in \[-1, 1\]"):
        MomentMatching(torch.full((N,), 2.0, dtype=torch.float64),
                       torch.zeros(N, N, dtype=torch.float64))
