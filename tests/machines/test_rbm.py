"""RBM (torch_ising.machines.rbm): the {0,1} <-> +-1 conversion exact on every state, free
energy and conditionals against enumeration, block Gibbs against exact marginals, the
learning-rate relation between the conventions, generators, files, errors."""

from __future__ import annotations

import pytest
import torch

from torch_ising.analysis.likelihood import binary_states
from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.machines.rbm import RBM
from torch_ising.model.energy import energy
from torch_ising.model.topology import bipartite, fully_connected

NV, NH = 6, 4


def _rbm(seed: int = 0, nv: int = NV, nh: int = NH, scale: float = 1.0) -> RBM:
    g = torch.Generator().manual_seed(seed)
    rbm = RBM(nv, nh, weight_scale=scale, generator=g, dtype=torch.float64)
    with torch.no_grad():
        rbm.visible_bias.normal_(0, 1, generator=g)
        rbm.hidden_bias.normal_(0, 1, generator=g)
    return rbm


def _joint_states(nv: int = NV, nh: int = NH) -> tuple[torch.Tensor, torch.Tensor]:
    x = binary_states(nv + nh, torch.float64, torch.device("cpu"))
    return x[:, :nv], x[:, nv:]


def test_ising_form_has_the_same_energy_up_to_the_stated_constant_on_every_state():
    rbm = _rbm()
    v, h = _joint_states()
    params = rbm.to_ising()
    assert params.topology.n_units == NV + NH
    assert torch.equal(params.topology.coupling_mask, bipartite(NV, NH).coupling_mask)
    spins = torch.cat([2 * v - 1, 2 * h - 1], 1)                     # (1024, 10)
    e_ising = energy(spins, params.repeat(spins.shape[0]))
    diff = rbm.energy(v, h).detach() - e_ising
    torch.testing.assert_close(diff, rbm.energy_offset().expand_as(diff), atol=1e-12, rtol=0)
    back = RBM.from_ising(params, NV)
    for name in ("weight", "visible_bias", "hidden_bias"):
        torch.testing.assert_close(getattr(back, name), getattr(rbm, name), atol=1e-14,
                                   rtol=0)


def test_from_ising_refuses_couplings_within_a_layer():
    params = BoltzmannMachine(fully_connected(5)).params()
    params = type(params)(params.h, params.J + 0.1 * (1 - torch.eye(5)), params.topology)
    with pytest.raises(ValueError, match="within the visible or the hidden layer"):
        RBM.from_ising(params, 3)


def test_free_energy_and_conditionals_match_enumeration():
    rbm = _rbm(1)
    v, h = _joint_states()
    e = rbm.energy(v, h).detach().reshape(2 ** NV, 2 ** NH)          # rows: v, columns: h
    vs = v.reshape(2 ** NV, 2 ** NH, NV)[:, 0]
    hs = h[: 2 ** NH]
    for beta in (1.0, 0.6):
        f = -torch.logsumexp(-beta * e, 1) / beta
        torch.testing.assert_close(rbm.free_energy(vs, beta).detach(), f)
        p_h = torch.softmax(-beta * e, 1) @ hs                      # p(h_j = 1 | v)
        torch.testing.assert_close(rbm.hidden_probs(vs, beta).detach(), p_h)
        p_v = torch.softmax(-beta * e.t(), 1) @ vs                  # p(v_i = 1 | h)
        torch.testing.assert_close(rbm.visible_probs(hs, beta).detach(), p_v)


def test_block_gibbs_reaches_the_exact_marginals():
    # 4000 chains x 200 steps from random states; the visible means' sampling sd is
    # <= 0.5 / sqrt(4000) = 0.008 per unit (last step only, chains independent), so 0.035 is
    # more than 4 sd; a chain with a wrong conditional (e.g. a missing bias) misses by > 0.1.
    rbm = _rbm(2, scale=0.8)
    v, h = _joint_states()
    p = torch.softmax(-rbm.energy(v, h).detach(), 0)
    exact_means = p @ v
    g = torch.Generator().manual_seed(3)
    samples = rbm.sample(4000, 200, generator=g)
    assert set(samples.unique().tolist()) <= {0.0, 1.0}
    assert (samples.mean(0) - exact_means).abs().max() < 0.035
    means = rbm.sample(4000, 200, generator=g, means=True)
    assert (means.mean(0) - exact_means).abs().max() < 0.035


def test_chains_persist_between_calls():
    rbm = _rbm(4)
    g1 = torch.Generator().manual_seed(5)
    chains = rbm.init_chains(7, g1)
    once = rbm.gibbs(chains, 6, g1)
    g2 = torch.Generator().manual_seed(5)
    chains = rbm.init_chains(7, g2)
    twice = rbm.gibbs(rbm.gibbs(chains, 2, g2), 4, g2)
    assert all(torch.equal(a, b) for a, b in zip(once, twice))


def test_sampling_without_a_generator_uses_torchs_global_one():
    rbm = _rbm(6)
    torch.manual_seed(11)
    a = rbm.sample(5, 3)
    b = rbm.sample(5, 3)
    torch.manual_seed(11)
    c = rbm.sample(5, 3)
    assert torch.equal(a, c) and not torch.equal(a, b)


def test_mean_field_states():
    rbm = _rbm(7, scale=0.3)
    v = torch.tensor([[1.0, 0, 1, 1, 0, 0]], dtype=torch.float64)
    mv, mh = rbm.mean_field(v)
    assert torch.equal(mv, v)
    torch.testing.assert_close(mh, rbm.hidden_probs(v).detach())
    mv, mh = rbm.mean_field(n_iter=500, tol=1e-12)
    # the naive mean-field fixed point of the joint model
    torch.testing.assert_close(mh, rbm.hidden_probs(mv).detach(), atol=1e-9, rtol=0)
    torch.testing.assert_close(mv, rbm.visible_probs(mh).detach(), atol=1e-9, rtol=0)
    # energies take real-valued states: the energy of independent units with these means
    assert rbm.energy(mv, mh).shape == (1,)


def test_the_learning_rate_of_the_ising_module_moves_the_rbm_weights_eight_times_as_far():
    # One SGD step with rate eta on the BoltzmannMachine of the RBM's Ising form, with the
    # loss mean E(data) - mean E(model) (the negative log-likelihood gradient), moves W by
    # 8 eta d<vh> - 4 eta (d<v> 1^T + 1 d<h>^T) (module docstring); the RBM's own step is
    # eta d<vh>.
    rbm, eta = _rbm(8), 0.01
    g = torch.Generator().manual_seed(9)
    vp, hp = (torch.bernoulli(torch.full((50, n), 0.5, dtype=torch.float64), generator=g)
              for n in (NV, NH))
    vn, hn = (torch.bernoulli(torch.full((50, n), 0.3, dtype=torch.float64), generator=g)
              for n in (NV, NH))
    bm = BoltzmannMachine.from_params(rbm.to_ising())
    opt = torch.optim.SGD(bm.parameters(), lr=eta)
    pos = torch.cat([2 * vp - 1, 2 * hp - 1], 1)[None]
    neg = torch.cat([2 * vn - 1, 2 * hn - 1], 1)[None]
    (bm.energy(pos).mean() - bm.energy(neg).mean()).backward()
    opt.step()
    moved = RBM.from_ising(bm.params(), NV)
    d_vh = vp.t() @ hp / 50 - vn.t() @ hn / 50
    d_v, d_h = vp.mean(0) - vn.mean(0), hp.mean(0) - hn.mean(0)
    want = 8 * eta * d_vh - 4 * eta * (d_v[:, None] + d_h[None, :])
    torch.testing.assert_close(moved.weight - rbm.weight, want, atol=1e-12, rtol=0)


def test_save_and_load_round_trip(tmp_path):
    rbm = _rbm(10)
    rbm.save(tmp_path / "rbm.npz")
    back = RBM.load(tmp_path / "rbm.npz")
    assert back.dtype == torch.float64 and back.layer_sizes() == (NV, NH)
    assert all(torch.equal(a, b) for a, b in zip(rbm.parameters(), back.parameters()))
    BoltzmannMachine(fully_connected(3)).save(tmp_path / "bm.npz")
    with pytest.raises(ValueError, match="not an RBM file"):
        RBM.load(tmp_path / "bm.npz")


def test_repr_and_errors_name_the_argument():
    rbm = _rbm(12)
    assert repr(rbm) == ("RBM(n_visible=6, n_hidden=4, dtype=torch.float64, device=cpu, "
                         "convention='{0,1}')")
    with pytest.raises(ValueError, match=r"v must have shape \(S, 6\)"):
        rbm.free_energy(torch.zeros(3, 5, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"h must have shape \(S, 4\)"):
        rbm.visible_probs(torch.zeros(3, 6, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"chains\[1\] \(hidden\) must have shape"):
        rbm.gibbs([torch.zeros(2, 6), torch.zeros(2, 3)])
    with pytest.raises(ValueError, match="n_hidden must be an int >= 1"):
        RBM(3, 0)
    with pytest.raises(TypeError, match="generator must be a torch.Generator"):
        rbm.sample(2, 1, generator=3)
