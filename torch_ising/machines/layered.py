"""A layered (deep) Boltzmann machine in the {0, 1} convention, on the RBM's pieces.

Layers x_0 (visible), x_1, ..., x_L of sizes (n_0, ..., n_L), couplings only between
consecutive layers:

    E(x) = -sum_l b_l . x_l - sum_{l < L} x_l^T W_l x_{l+1},   W_l (n_l, n_{l+1}).

Given its two neighbours a layer's units are independent, p(x_l = 1 | rest) =
sigmoid(b_l + x_{l-1} W_{l-1} + W_l x_{l+1}), so block Gibbs alternates the odd layers and the
even layers (two blocks, as for an RBM: L = 1 *is* an RBM). The positive phase of training
needs the hidden layers given data, which are not independent for L > 1: they are inferred by
mean field ([`LayeredBoltzmannMachine.mean_field`][], a variational lower bound on the
likelihood), and [`torch_ising.learning.data.fit`][] trains the machine by PCD with the same
step functions as an RBM. The +-1 form follows layer by layer as for the RBM
([`torch_ising.machines.rbm`][]).
"""

from __future__ import annotations

import os
from typing import Any
from collections.abc import Sequence

import torch
from torch import nn

from torch_ising._utils.io import (FileFormatError, load_npz, require_real, save_npz_atomic,
                                  settings_of)
from torch_ising.machines.rbm import (bernoulli, check_beta_value, check_generator_for,
                                      check_positive_int, check_states)

__all__ = ["LayeredBoltzmannMachine"]

_DTYPES = {"float32": torch.float32, "float64": torch.float64}


class LayeredBoltzmannMachine(nn.Module):
    """A deep Boltzmann machine with layers of ``sizes`` = (n_0, n_1, ..., n_L), L >= 1.

    Parameters: ``weights[l]`` (n_l, n_{l+1}) started N(0, weight_scale^2), ``biases[l]``
    (n_l,) started at 0. Sampling uses ``generator`` when given, else torch's global one.
    """

    def __init__(self, sizes: Sequence[int], *, weight_scale: float = 0.01,
                 generator: torch.Generator | None = None, dtype: torch.dtype = torch.float32,
                 device: torch.device | str | None = None) -> None:
        super().__init__()
        sizes = tuple(sizes)
        if len(sizes) < 2:
            raise ValueError(f"sizes must name at least 2 layers, got {sizes!r}")
        for i, n in enumerate(sizes):
            check_positive_int(f"sizes[{i}]", n)
        if dtype not in _DTYPES.values():
            raise TypeError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        weights = []
        for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
            w = torch.empty(n_in, n_out, dtype=dtype, device=device)
            w.normal_(0.0, 1.0, generator=check_generator_for(generator, w))
            weights.append(nn.Parameter(w.mul_(float(weight_scale))))
        self.weights = nn.ParameterList(weights)
        self.biases = nn.ParameterList(
            [nn.Parameter(torch.zeros(n, dtype=dtype, device=device)) for n in sizes])
        self.sizes = sizes

    @property
    def dtype(self) -> torch.dtype:
        return self.biases[0].dtype

    @property
    def device(self) -> torch.device:
        return self.biases[0].device

    def layer_sizes(self) -> tuple[int, ...]:
        """The units per layer, bottom (visible) to top."""
        return self.sizes

    def extra_repr(self) -> str:
        """What ``print(model)`` shows: the layer sizes, dtype and device."""
        return f"sizes={self.sizes}, dtype={self.dtype}, device={self.device}, " \
               f"convention='{{0,1}}'"

    def _check_layers(self, name: str, x: object) -> list[torch.Tensor]:
        if not isinstance(x, (list, tuple)) or len(x) != len(self.sizes):
            raise TypeError(f"{name} must be a list of {len(self.sizes)} layer states "
                            f"(S, n_l) for sizes {self.sizes}")
        out = [check_states(f"{name}[{l}]", t, n, self.biases[0])
               for l, (t, n) in enumerate(zip(x, self.sizes, strict=False))]
        if len({t.shape[0] for t in out}) != 1:
            raise ValueError(f"{name}: every layer needs the same number of states S, got "
                             f"{[t.shape[0] for t in out]}")
        return out

    def energy(self, layers: list[torch.Tensor]) -> torch.Tensor:
        """E (S,) of states [x_0 (S, n_0), ..., x_L (S, n_L)]; real values in [0, 1] give
        the mean-field energy."""
        x = self._check_layers("layers", layers)
        field = x[0] @ self.biases[0]  # summed in order, as sum() did: the same numbers
        for t, b in zip(x[1:], self.biases[1:], strict=True):
            field = field + t @ b
        e = -field
        for l, w in enumerate(self.weights):
            e = e - ((x[l] @ w) * x[l + 1]).sum(1)
        return e

    def _input(self, x: list[torch.Tensor], l: int) -> torch.Tensor:
        """b_l + x_{l-1} W_{l-1} + W_l x_{l+1}: the total input of layer l (S, n_l)."""
        pre = self.biases[l]
        if l > 0:
            pre = torch.addmm(pre, x[l - 1], self.weights[l - 1])
        if l < len(self.sizes) - 1:
            pre = torch.addmm(pre, x[l + 1], self.weights[l].t())
        return pre

    def layer_probs(self, layers: list[torch.Tensor], l: int, beta: float = 1.0
                    ) -> torch.Tensor:
        """p(x_l = 1 | neighbours) (S, n_l) = sigmoid(beta * input of layer l)."""
        x = self._check_layers("layers", layers)
        if not 0 <= l < len(self.sizes):
            raise ValueError(f"l must be in 0 .. {len(self.sizes) - 1}, got {l}")
        return torch.sigmoid(check_beta_value(beta) * self._input(x, l))

    @torch.no_grad()
    def mean_field(self, v: torch.Tensor, n_iter: int = 10) -> list[torch.Tensor]:
        """[v, mu_1, ..., mu_L]: mean-field states of the hidden layers with v clamped.

        Starts with a bottom-up pass (mu_l = sigmoid(b_l + mu_{l-1} W_{l-1})), then ``n_iter``
        sweeps updating each hidden layer from both neighbours (a coordinate ascent of the
        mean-field bound; for L = 1 the first pass is exact: p(h | v))."""
        v = check_states("v", v, self.sizes[0], self.biases[0])
        check_positive_int("n_iter", n_iter, minimum=0)
        return self._mean_field(v, n_iter)

    def _mean_field(self, v: torch.Tensor, n_iter: int) -> list[torch.Tensor]:
        mu = [v]
        for l in range(1, len(self.sizes)):
            mu.append(torch.sigmoid(torch.addmm(self.biases[l], mu[l - 1],
                                                self.weights[l - 1])))
        if len(self.sizes) > 2:
            for _ in range(n_iter):
                for l in range(1, len(self.sizes)):
                    mu[l] = torch.sigmoid(self._input(mu, l))
        return mu

    def init_chains(self, n_chains: int, generator: torch.Generator | None = None
                    ) -> list[torch.Tensor]:
        """Uniformly random binary layers [x_0 (C, n_0), ..., x_L (C, n_L)]."""
        check_positive_int("n_chains", n_chains)
        g = check_generator_for(generator, self.biases[0])
        return [bernoulli(torch.full((n_chains, n), 0.5, dtype=self.dtype,
                                     device=self.device), g) for n in self.sizes]

    def _gibbs(self, x: list[torch.Tensor], k: int, generator: torch.Generator | None,
               beta: float) -> list[torch.Tensor]:
        x = list(x)
        for _ in range(k):
            for parity in (1, 0):  # odd layers given even ones, then even given odd
                for l in range(parity, len(self.sizes), 2):
                    pre = self._input(x, l)
                    x[l] = bernoulli(torch.sigmoid(pre if beta == 1.0 else beta * pre),
                                           generator=generator)
        return x

    @torch.no_grad()
    def gibbs(self, chains: list[torch.Tensor], k: int = 1,
              generator: torch.Generator | None = None, beta: float = 1.0
              ) -> list[torch.Tensor]:
        """k block-Gibbs steps (odd layers, then even layers) of chains; new binary layers."""
        x = self._check_layers("chains", chains)
        check_positive_int("k", k, minimum=0)
        return self._gibbs(x, k, check_generator_for(generator, self.biases[0]),
                           check_beta_value(beta))

    @torch.no_grad()
    def sample(self, n_samples: int, n_steps: int = 1000, *,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """Visible samples (n_samples, n_0) after ``n_steps`` Gibbs steps from random states."""
        return self.gibbs(self.init_chains(n_samples, generator), n_steps, generator)[0]

    # ----- the step functions' interface (see torch_ising.learning.data) --------------------
    def positive_phase(self, v: torch.Tensor) -> list[torch.Tensor]:
        """[v, mu_1, ..., mu_L] by 10 mean-field sweeps (no validation)."""
        return self._mean_field(v, 10)

    def negative_phase(self, chains: list[torch.Tensor], k: int,
                       generator: torch.Generator | None
                       ) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """k Gibbs steps of ``chains``: (new chains, the same states for the statistics)."""
        x = self._gibbs(chains, k, generator, 1.0)
        return x, x

    def accumulate_gradient(self, positive: list[torch.Tensor],
                            negative: list[torch.Tensor]) -> None:
        """``.grad`` = -(positive - negative statistics), row-averaged, for every layer."""
        for p in self.parameters():
            if p.grad is None:
                p.grad = torch.zeros_like(p)
        n_pos, n_neg = positive[0].shape[0], negative[0].shape[0]
        for l, w in enumerate(self.weights):
            torch.addmm(torch.mm(negative[l].t(), negative[l + 1]), positive[l].t(),
                        positive[l + 1], beta=1.0 / n_neg, alpha=-1.0 / n_pos, out=w.grad)
        for l, b in enumerate(self.biases):
            torch.sub(negative[l].mean(0), positive[l].mean(0), out=b.grad)

    def weight_parameters(self) -> list[nn.Parameter]:
        """The weight matrices (what weight decay applies to), bottom to top."""
        return list(self.weights)

    def init_chains_for_fit(self, n_chains: int, generator: torch.Generator | None
                            ) -> list[torch.Tensor]:
        """Persistent chains for a fit: ``n_chains`` uniformly random states of every layer."""
        return self.init_chains(n_chains, generator)

    # ----- files ----------------------------------------------------------------------------
    def settings(self) -> dict[str, Any]:
        """The constructor's settings, as plain JSON (saved with the model)."""
        return {"kind": "layered-boltzmann-machine", "sizes": list(self.sizes),
                "dtype": str(self.dtype).removeprefix("torch."), "convention": "{0,1}"}

    def save(self, path: str | os.PathLike) -> None:
        """Weights, biases and sizes to a ``.npz`` file, atomically (no pickle)."""
        arrays = {f"weight_{l}": w for l, w in enumerate(self.weights)}
        arrays.update({f"bias_{l}": b for l, b in enumerate(self.biases)})
        save_npz_atomic(path, arrays, self.settings())

    @classmethod
    def load(cls, path: str | os.PathLike, device: torch.device | str | None = None
             ) -> LayeredBoltzmannMachine:
        """A machine saved by [`save`][]."""
        data = load_npz(path)
        settings = settings_of(data)
        if settings.get("kind") != "layered-boltzmann-machine":
            raise FileFormatError(f"{path}: not a layered Boltzmann machine file")
        sizes = tuple(int(n) for n in settings["sizes"])
        dtype = _DTYPES.get(settings.get("dtype", ""))
        if dtype is None:
            raise FileFormatError(f"{path}: unknown dtype {settings.get('dtype')!r}")
        model = cls(sizes, weight_scale=0.0, dtype=dtype, device=device)
        with torch.no_grad():
            for name, params, shapes in (
                    ("weight", model.weights, list(zip(sizes[:-1], sizes[1:], strict=True))),
                    ("bias", model.biases, [(n,) for n in sizes])):
                for l, (p, shape) in enumerate(zip(params, shapes, strict=True)):
                    key = f"{name}_{l}"
                    if key not in data or tuple(data[key].shape) != shape:
                        raise FileFormatError(f"{path}: {key} missing or not of shape {shape}")
                    require_real(key, data[key], path)
                    p.copy_(torch.as_tensor(data[key], dtype=dtype))
        return model
