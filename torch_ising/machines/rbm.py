"""A Bernoulli restricted Boltzmann machine as a ``torch.nn.Module``, in the {0, 1} convention.

Energy of a visible state v in {0,1}^n_v and a hidden state h in {0,1}^n_h:

    E(v, h) = -a . v - b . h - v^T W h,      P(v, h) = exp(-beta E(v, h)) / Z(beta),

with ``weight`` W (n_v, n_h), ``visible_bias`` a (n_v,) and ``hidden_bias`` b (n_h,) (the
convention of scikit-learn's ``BernoulliRBM`` and of Hinton's guide). Summing out h gives the
free energy F(v) = -a . v - sum_j softplus(b_j + (v W)_j), so P(v) = exp(-F(v)) / Z at beta = 1.

**The +-1 (Ising) form.** With spins s = 2 v - 1 (visible) and t = 2 h - 1 (hidden), the same
distribution is an Ising model over [`bipartite`][torch_ising.model.topology.bipartite] (n_v, n_h)
(visible units first) with, exactly,

    J_vh = W / 4,     h_v = a / 2 + W 1 / 4,     h_h = b / 2 + W^T 1 / 4,
    E_01(v, h) = E_ising(s, t) + c,   c = -(sum a + sum b) / 2 - (sum W) / 4,

and back: W = 4 J_vh, a = 2 h_v - 2 J_vh 1, b = 2 h_h - 2 J_vh^T 1 ([`RBM.to_ising`][],
[`RBM.from_ising`][], [`RBM.energy_offset`][]). The constant c cancels from every
probability (Z_01 = exp(-beta c) Z_ising), so sampling, likelihoods and the heat capacity agree.

**Learning rates across conventions.** The map is affine, so parameter *steps* map linearly:
dW = 4 dJ, da = 2 dh_v - 2 dJ 1, db = 2 dh_h - 2 dJ^T 1. The log-likelihood gradients are
dL/dW = <v h^T>_data - <v h^T>_model (what this module and scikit-learn step along, scaled by the
learning rate) and dL/dJ = <s t^T>_data - <s t^T>_model = 4 d<vh> - 2 d<v> 1^T - 2 1 d<h>^T
(d<x> = data minus model). Plain SGD with rate eta on the Ising couplings therefore moves W by
4 eta dL/dJ = 16 eta d<vh> - 8 eta (d<v> 1^T + 1 d<h>^T); on
[`BoltzmannMachine`][torch_ising.machines.boltzmann_machine.BoltzmannMachine], whose couplings are
J = (w + w^T) / 2 of a full weight w (each entry gets half the gradient), it moves W by
2 eta dL/dJ = 8 eta d<vh> - 4 eta (d<v> 1^T + 1 d<h>^T): eight times this module's coupling step
at the same eta, plus field-mixing terms, so no single rescaling of eta makes the two runs
equal. Train RBMs in this module's coordinates to get scikit-learn's steps.

Sampling draws from the ``generator`` given, else from torch's global generator of the
parameters' device (so ``torch.manual_seed`` is respected). All methods accept real-valued
states in [0, 1] where an expectation makes sense (energies of mean-field states).
"""

from __future__ import annotations

import math
import os
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from torch_ising._utils.io import FileFormatError, load_npz, save_npz_atomic, settings_of
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import bipartite

__all__ = ["RBM", "bernoulli", "check_states", "check_generator_for", "check_positive_int",
           "check_beta_value"]

_DTYPES = {"float32": torch.float32, "float64": torch.float64}


def check_positive_int(name: str, value: object, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum`` (bools refused), else an error naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value


def check_beta_value(beta: object) -> float:
    """A positive finite inverse temperature (0 allowed: the uniform-hidden base of AIS)."""
    if isinstance(beta, bool) or not isinstance(beta, (int, float)) or not beta >= 0 \
            or math.isinf(beta):
        raise ValueError(f"beta must be a finite number >= 0, got {beta!r}")
    return float(beta)


def check_generator_for(generator: object, like: torch.Tensor) -> torch.Generator | None:
    """None (torch's global generator) or a torch.Generator on ``like``'s device type."""
    if generator is None:
        return None
    if not isinstance(generator, torch.Generator):
        raise TypeError(f"generator must be a torch.Generator or None, got "
                        f"{type(generator).__name__}")
    if torch.device(generator.device).type != like.device.type:
        raise ValueError(f"generator is on {generator.device} but the model is on "
                         f"{like.device}")
    return generator


def check_states(name: str, x: object, n_units: int, like: torch.Tensor) -> torch.Tensor:
    """(S, n_units) or (n_units,) float states of ``like``'s dtype and device -> (S, n_units).

    Values are not checked (a per-call scan of every entry would cost as much as the product
    it guards); they should lie in [0, 1] (binary states or mean-field probabilities).
    """
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.ndim == 1:
        x = x.unsqueeze(0)
    if x.ndim != 2 or x.shape[1] != n_units:
        raise ValueError(f"{name} must have shape (S, {n_units}) (S states of {n_units} "
                         f"units), got {tuple(x.shape)}")
    if x.device != like.device:
        raise ValueError(f"{name} is on {x.device}; the model is on {like.device}")
    if x.dtype != like.dtype:
        x = x.to(like.dtype)
    return x


def bernoulli(p: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
    """Binary samples (same shape and dtype as ``p``, no autograd) with P(1) = p, from
    ``generator`` (None: torch's global generator).

    One uniform u in [0, 1) per entry, then 1 where u < p: twice as fast on the CPU as
    ``torch.bernoulli`` for minibatch-sized tensors (which matters at one call per Gibbs
    half-step), and exact (P(u < p) = p).
    """
    u = torch.empty_like(p, memory_format=torch.contiguous_format,
                         requires_grad=False).uniform_(generator=generator)
    return torch.lt(u, p.detach(), out=u)


class RBM(nn.Module):
    """One Bernoulli-Bernoulli RBM in the {0, 1} convention (see the module docstring).

    Args:
        n_visible: visible units.
        n_hidden: hidden units.
        weight_scale: the weights start as N(0, weight_scale^2) (scikit-learn: 0.01), biases 0.
        generator: draws the initial weights (None: torch's global generator).
        dtype: of the parameters.
        device: of the parameters.

    Parameters: ``weight`` (n_visible, n_hidden), ``visible_bias`` (n_visible,),
    ``hidden_bias`` (n_hidden,).
    """

    def __init__(self, n_visible: int, n_hidden: int, *, weight_scale: float = 0.01,
                 generator: torch.Generator | None = None, dtype: torch.dtype = torch.float32,
                 device: torch.device | str | None = None) -> None:
        super().__init__()
        check_positive_int("n_visible", n_visible)
        check_positive_int("n_hidden", n_hidden)
        if dtype not in _DTYPES.values():
            raise TypeError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if isinstance(weight_scale, bool) or not isinstance(weight_scale, (int, float)) \
                or not weight_scale >= 0 or math.isinf(weight_scale):
            raise ValueError(f"weight_scale must be a finite number >= 0, got {weight_scale!r}")
        w = torch.empty(n_visible, n_hidden, dtype=dtype, device=device)
        check_generator_for(generator, w)
        w.normal_(0.0, 1.0, generator=generator).mul_(float(weight_scale))
        self.weight = nn.Parameter(w)
        self.visible_bias = nn.Parameter(torch.zeros(n_visible, dtype=dtype, device=device))
        self.hidden_bias = nn.Parameter(torch.zeros(n_hidden, dtype=dtype, device=device))

    # ----- shape --------------------------------------------------------------------------------
    @property
    def n_visible(self) -> int:
        return int(self.weight.shape[0])

    @property
    def n_hidden(self) -> int:
        return int(self.weight.shape[1])

    @property
    def dtype(self) -> torch.dtype:
        return self.weight.dtype

    @property
    def device(self) -> torch.device:
        return self.weight.device

    def extra_repr(self) -> str:
        """What ``print(model)`` shows: the layer sizes, dtype and device."""
        return (f"n_visible={self.n_visible}, n_hidden={self.n_hidden}, dtype={self.dtype}, "
                f"device={self.device}, convention='{{0,1}}'")

    def layer_sizes(self) -> tuple[int, int]:
        """(n_visible, n_hidden)."""
        return self.n_visible, self.n_hidden

    # ----- energies and conditionals --------------------------------------------------------------
    def energy(self, v: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """E (S,) of states v (S, n_visible), h (S, n_hidden); real values in [0, 1] give the
        energy's multilinear extension (the mean-field energy of independent units)."""
        v = check_states("v", v, self.n_visible, self.weight)
        h = check_states("h", h, self.n_hidden, self.weight)
        if v.shape[0] != h.shape[0]:
            raise ValueError(f"v has {v.shape[0]} states but h has {h.shape[0]}")
        return -(v @ self.visible_bias) - (h @ self.hidden_bias) - ((v @ self.weight) * h).sum(1)

    def free_energy(self, v: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
        """F_beta(v) (S,) of visible states (S, n_visible), with hidden units summed out:
        P_beta(v) = exp(-beta F_beta(v)) / Z(beta), F_beta(v) = -a.v - sum_j
        softplus(beta (b + v W)_j) / beta (beta = 1: -a.v - sum_j softplus((b + v W)_j))."""
        v = check_states("v", v, self.n_visible, self.weight)
        beta = check_beta_value(beta)
        if beta == 0:
            raise ValueError("free_energy needs beta > 0")
        pre = torch.addmm(self.hidden_bias, v, self.weight)
        return -(v @ self.visible_bias) - F.softplus(beta * pre).sum(1) / beta

    def hidden_probs(self, v: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
        """p(h_j = 1 | v) (S, n_hidden) = sigmoid(beta (b + v W))."""
        v = check_states("v", v, self.n_visible, self.weight)
        pre = torch.addmm(self.hidden_bias, v, self.weight)
        return torch.sigmoid(pre if beta == 1.0 else check_beta_value(beta) * pre)

    def visible_probs(self, h: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
        """p(v_i = 1 | h) (S, n_visible) = sigmoid(beta (a + W h))."""
        h = check_states("h", h, self.n_hidden, self.weight)
        pre = torch.addmm(self.visible_bias, h, self.weight.t())
        return torch.sigmoid(pre if beta == 1.0 else check_beta_value(beta) * pre)

    def sample_hidden(self, v: torch.Tensor, generator: torch.Generator | None = None,
                      beta: float = 1.0) -> torch.Tensor:
        """Binary h (S, n_hidden) drawn from p(h | v)."""
        return bernoulli(self.hidden_probs(v, beta), check_generator_for(generator,
                                                                          self.weight))

    def sample_visible(self, h: torch.Tensor, generator: torch.Generator | None = None,
                       beta: float = 1.0) -> torch.Tensor:
        """Binary v (S, n_visible) drawn from p(v | h)."""
        return bernoulli(self.visible_probs(h, beta), check_generator_for(generator,
                                                                           self.weight))

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        """The free energy F(v) (S,) (what a contrastive loss on visible data needs)."""
        return self.free_energy(v)

    def mean_field(self, v: torch.Tensor | None = None, *, n_iter: int = 50,
                   damping: float = 0.5, tol: float = 1e-6, beta: float = 1.0
                   ) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean-field states (m_v (S, n_visible), m_h (S, n_hidden)).

        Given ``v`` (clamped data), m_v = v and m_h = p(h | v), exact. Without it, the naive
        mean-field fixed point m_h = sigmoid(beta (b + m_v W)), m_v = sigmoid(beta (a + W m_h))
        from m_v = 1/2, damped (new = damping * old + (1 - damping) * update) and stopped after
        ``n_iter`` iterations or when no entry moves more than ``tol``.
        """
        beta = check_beta_value(beta)
        with torch.no_grad():
            if v is not None:
                v = check_states("v", v, self.n_visible, self.weight)
                return v, self.hidden_probs(v, beta)
            check_positive_int("n_iter", n_iter)
            if not 0 <= damping < 1:
                raise ValueError(f"damping must be in [0, 1), got {damping!r}")
            mv = torch.full((1, self.n_visible), 0.5, dtype=self.dtype, device=self.device)
            mh = self.hidden_probs(mv, beta)
            for _ in range(n_iter):
                new_v = damping * mv + (1 - damping) * self.visible_probs(mh, beta)
                new_h = damping * mh + (1 - damping) * self.hidden_probs(new_v, beta)
                moved = max(float((new_v - mv).abs().max()), float((new_h - mh).abs().max()))
                mv, mh = new_v, new_h
                if moved < tol:
                    break
            return mv, mh

    # ----- sampling ---------------------------------------------------------------------------
    def init_chains(self, n_chains: int, generator: torch.Generator | None = None
                    ) -> list[torch.Tensor]:
        """[v (C, n_visible), h (C, n_hidden)]: uniformly random binary states."""
        check_positive_int("n_chains", n_chains)
        g = check_generator_for(generator, self.weight)
        half_v = torch.full((n_chains, self.n_visible), 0.5, dtype=self.dtype,
                            device=self.device)
        half_h = torch.full((n_chains, self.n_hidden), 0.5, dtype=self.dtype,
                            device=self.device)
        return [bernoulli(half_v, g), bernoulli(half_h, g)]

    @torch.no_grad()
    def gibbs(self, chains: list[torch.Tensor], k: int = 1,
              generator: torch.Generator | None = None, beta: float = 1.0
              ) -> list[torch.Tensor]:
        """k block-Gibbs steps, each v ~ p(v | h) then h ~ p(h | v), of chains
        [v (C, n_visible), h (C, n_hidden)]; returns new [v, h] (binary), inputs unchanged.

        The chains' state is their h: a step starts from it (as scikit-learn's persistent
        chains do), so [v, h] from one call continues exactly in the next (persistent chains).
        """
        v, h = self._check_chains(chains)
        check_positive_int("k", k, minimum=0)
        g = check_generator_for(generator, self.weight)
        beta = check_beta_value(beta)
        for _ in range(k):
            v = bernoulli(self.visible_probs(h, beta), g)
            h = bernoulli(self.hidden_probs(v, beta), g)
        return [v, h]

    @torch.no_grad()
    def sample(self, n_samples: int, n_steps: int = 1000, *,
               generator: torch.Generator | None = None, chains: list[torch.Tensor] | None
               = None, beta: float = 1.0, means: bool = False) -> torch.Tensor:
        """Visible samples (n_samples, n_visible) after ``n_steps`` block-Gibbs steps from
        random states (or from ``chains``, whose count then sets n_samples). ``means``: return
        p(v | h) of the last hidden state instead of a binary draw."""
        check_positive_int("n_samples", n_samples)
        if chains is None:
            chains = self.init_chains(n_samples, generator)
        v, h = self.gibbs(chains, n_steps, generator, beta)
        return self.visible_probs(h, beta) if means else v

    def _check_chains(self, chains: object) -> tuple[torch.Tensor, torch.Tensor]:
        if not isinstance(chains, (list, tuple)) or len(chains) != 2:
            raise TypeError("chains must be a list [v (C, n_visible), h (C, n_hidden)]")
        v = check_states("chains[0] (visible)", chains[0], self.n_visible, self.weight)
        h = check_states("chains[1] (hidden)", chains[1], self.n_hidden, self.weight)
        if v.shape[0] != h.shape[0]:
            raise ValueError(f"chains: v has {v.shape[0]} rows but h has {h.shape[0]}")
        return v, h

    # ----- the step functions' interface (see torch_ising.learning.data) ---------------------
    def positive_phase(self, v: torch.Tensor) -> list[torch.Tensor]:
        """[v, p(h | v)]: the data statistics' states (no validation: called per minibatch)."""
        return [v, torch.sigmoid(torch.addmm(self.hidden_bias, v, self.weight))]

    def negative_phase(self, chains: list[torch.Tensor], k: int,
                       generator: torch.Generator | None) -> tuple[list[torch.Tensor],
                                                                   list[torch.Tensor]]:
        """k Gibbs steps of ``chains`` (no validation): (new chains, the states whose
        statistics the gradient uses: [v, p(h | v)], Rao-Blackwellised over h)."""
        h = chains[1]
        w, a, b = self.weight, self.visible_bias, self.hidden_bias
        for _ in range(k):
            v = bernoulli(torch.sigmoid(torch.addmm(a, h, w.t())), generator)
            ph = torch.sigmoid(torch.addmm(b, v, w))
            h = bernoulli(ph, generator)
        return [v, h], [v, ph]

    def accumulate_gradient(self, positive: list[torch.Tensor],
                            negative: list[torch.Tensor]) -> None:
        """Set ``.grad`` to minus the log-likelihood gradient estimate (so an optimizer's
        step ascends the likelihood): -(<v h^T>_pos - <v h^T>_neg) and likewise for biases,
        averaged over rows."""
        vp, hp = positive
        vn, hn = negative
        for p in (self.weight, self.visible_bias, self.hidden_bias):
            if p.grad is None:
                p.grad = torch.zeros_like(p)
        # grad W = (vn^T hn) / n_neg - (vp^T hp) / n_pos, written in place
        torch.addmm(torch.mm(vn.t(), hn), vp.t(), hp, beta=1.0 / vn.shape[0],
                    alpha=-1.0 / vp.shape[0], out=self.weight.grad)
        torch.sub(vn.mean(0), vp.mean(0), out=self.visible_bias.grad)
        torch.sub(hn.mean(0), hp.mean(0), out=self.hidden_bias.grad)

    def sgd_update(self, positive: list[torch.Tensor], negative: list[torch.Tensor],
                   learning_rate: float, weight_decay: float = 0.0) -> None:
        """Plain SGD on the parameters in place, without ``.grad`` or an optimizer: exactly
        ``accumulate_gradient`` followed by ``torch.optim.SGD(lr=learning_rate).step()``
        (plus ``weight_decay * W`` in the weight gradient), in fewer operations."""
        vp, hp = positive
        vn, hn = negative
        w, a, b = self.weight.data, self.visible_bias.data, self.hidden_bias.data
        if weight_decay:
            w.mul_(1.0 - learning_rate * weight_decay)
        w.addmm_(vp.t(), hp, alpha=learning_rate / vp.shape[0])
        w.addmm_(vn.t(), hn, alpha=-learning_rate / vn.shape[0])
        a.add_(vp.sum(0), alpha=learning_rate / vp.shape[0])
        a.add_(vn.sum(0), alpha=-learning_rate / vn.shape[0])
        b.add_(hp.sum(0), alpha=learning_rate / vp.shape[0])
        b.add_(hn.sum(0), alpha=-learning_rate / vn.shape[0])

    def weight_parameters(self) -> list[nn.Parameter]:
        """The coupling weights (what weight decay acts on; biases are left alone)."""
        return [self.weight]

    def init_chains_for_fit(self, n_chains: int, generator: torch.Generator | None
                            ) -> list[torch.Tensor]:
        """Persistent chains as scikit-learn starts them: v = 0, h = 0."""
        return [torch.zeros(n_chains, self.n_visible, dtype=self.dtype, device=self.device),
                torch.zeros(n_chains, self.n_hidden, dtype=self.dtype, device=self.device)]

    # ----- the Ising form ------------------------------------------------------------------
    def energy_offset(self) -> torch.Tensor:
        """c (scalar): E_01(v, h) = E_ising(2v - 1, 2h - 1) + c."""
        with torch.no_grad():
            return -(self.visible_bias.sum() + self.hidden_bias.sum()) / 2 \
                - self.weight.sum() / 4

    def to_ising(self) -> IsingParams:
        """The same distribution as one Ising model (B = 1) over ``bipartite(n_visible,
        n_hidden)``: J_vh = W / 4, h_v = a / 2 + W 1 / 4, h_h = b / 2 + W^T 1 / 4."""
        with torch.no_grad():
            w = self.weight.detach()
            nv, n = self.n_visible, self.n_visible + self.n_hidden
            J = torch.zeros(1, n, n, dtype=self.dtype, device=self.device)
            J[0, :nv, nv:] = w / 4
            J[0, nv:, :nv] = w.t() / 4
            h = torch.cat([self.visible_bias / 2 + w.sum(1) / 4,
                           self.hidden_bias / 2 + w.sum(0) / 4]).unsqueeze(0)
            return IsingParams(h.clone(), J, bipartite(nv, self.n_hidden))

    @classmethod
    def from_ising(cls, params: IsingParams, n_visible: int, index: int = 0) -> RBM:
        """The RBM of model ``index`` of ``params`` over a bipartite topology whose first
        ``n_visible`` units are visible: W = 4 J_vh, a = 2 h_v - 2 J_vh 1,
        b = 2 h_h - 2 J_vh^T 1. Couplings within a layer are refused."""
        if not isinstance(params, IsingParams):
            raise TypeError(f"params must be IsingParams, got {type(params).__name__}")
        n = params.n_units
        check_positive_int("n_visible", n_visible)
        if n_visible >= n:
            raise ValueError(f"n_visible must be < the {n} units of params, got {n_visible}")
        if not 0 <= index < params.batch_size:
            raise ValueError(f"index must be in 0 .. {params.batch_size - 1}, got {index}")
        J, h = params.J[index].detach(), params.h[index].detach()
        within = torch.cat([J[:n_visible, :n_visible].flatten(),
                            J[n_visible:, n_visible:].flatten()])
        if bool((within != 0).any()):
            raise ValueError("params couple units within the visible or the hidden layer; an "
                             "RBM couples visible to hidden only")
        jvh = J[:n_visible, n_visible:]
        rbm = cls(n_visible, n - n_visible, weight_scale=0.0, dtype=params.dtype,
                  device=params.device)
        with torch.no_grad():
            rbm.weight.copy_(4 * jvh)
            rbm.visible_bias.copy_(2 * h[:n_visible] - 2 * jvh.sum(1))
            rbm.hidden_bias.copy_(2 * h[n_visible:] - 2 * jvh.sum(0))
        return rbm

    # ----- files -------------------------------------------------------------------------------
    def settings(self) -> dict[str, Any]:
        """What [`load`][] needs besides the arrays."""
        return {"kind": "rbm", "n_visible": self.n_visible, "n_hidden": self.n_hidden,
                "dtype": str(self.dtype).removeprefix("torch."), "convention": "{0,1}"}

    def save(self, path: str | os.PathLike) -> None:
        """Write weights, biases and settings to a ``.npz`` file atomically (no pickle)."""
        save_npz_atomic(path, {"weight": self.weight, "visible_bias": self.visible_bias,
                               "hidden_bias": self.hidden_bias}, self.settings())

    @classmethod
    def load(cls, path: str | os.PathLike, device: torch.device | str | None = None) -> RBM:
        """An RBM saved by [`save`][] (on ``device``; default CPU)."""
        data = load_npz(path, real=("weight", "visible_bias", "hidden_bias"))
        settings = settings_of(data)
        if settings.get("kind") != "rbm":
            raise FileFormatError(f"{path}: not an RBM file (kind {settings.get('kind')!r})")
        missing = [k for k in ("weight", "visible_bias", "hidden_bias") if k not in data]
        if missing:
            raise FileFormatError(f"{path}: missing array(s) {missing}")
        dtype = _DTYPES.get(settings.get("dtype", ""), None)
        if dtype is None:
            raise FileFormatError(f"{path}: unknown dtype {settings.get('dtype')!r}")
        w = torch.as_tensor(data["weight"], dtype=dtype)
        nv, nh = int(settings["n_visible"]), int(settings["n_hidden"])
        if tuple(w.shape) != (nv, nh) or data["visible_bias"].shape != (nv,) \
                or data["hidden_bias"].shape != (nh,):
            raise FileFormatError(f"{path}: array shapes do not match n_visible={nv}, "
                                  f"n_hidden={nh}")
        rbm = cls(nv, nh, weight_scale=0.0, dtype=dtype, device=device)
        with torch.no_grad():
            rbm.weight.copy_(w)
            rbm.visible_bias.copy_(torch.as_tensor(data["visible_bias"], dtype=dtype))
            rbm.hidden_bias.copy_(torch.as_tensor(data["hidden_bias"], dtype=dtype))
        return rbm
