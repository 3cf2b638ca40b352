"""Training Boltzmann machines with hidden units from data: CD-k, PCD and PT-PCD steps, and
[`fit`][] on top of them.

A step estimates the log-likelihood gradient as data statistics minus model statistics:

- *positive phase*: the minibatch v with its hidden means (an RBM: p(h | v), exact; a layered
  machine: the mean-field states of its hidden layers);
- *negative phase*: k block-Gibbs steps of chains -- started at the data (CD-k), persistent
  between steps (PCD), or persistent at a ladder of betas that swap states
  ([`TemperedChains`][torch_ising.learning.parallel_tempering.TemperedChains], PT-PCD).

The gradient is written into the parameters' ``.grad`` (minus the log-likelihood gradient,
plus ``weight_decay * W`` on the weights) and any ``torch.optim`` optimizer takes the step
(momentum, Adam, learning-rate schedules: the optimizer's business). Everything runs under
``no_grad`` with no per-minibatch validation: [`fit`][] checks the data, model and settings
once. With plain SGD (learning rate eta, no momentum), PCD-1 and ``n_chains = batch_size`` the
update is scikit-learn's ``BernoulliRBM`` update exactly (its chains also start at zero).

Models: [`RBM`][torch_ising.machines.rbm.RBM] and
[`LayeredBoltzmannMachine`][torch_ising.machines.layered.LayeredBoltzmannMachine] (any module with
``positive_phase``, ``negative_phase``, ``accumulate_gradient``, ``weight_parameters``,
``init_chains_for_fit``).
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import Any, Union, cast
from collections.abc import Callable, Iterator

import numpy as np
import torch
from tqdm.auto import tqdm

from torch_ising._utils.validation import check_seed
from torch_ising.learning.parallel_tempering import TemperedChains, default_betas
from torch_ising.machines.rbm import RBM, bernoulli, check_positive_int

__all__ = ["cd_step", "pcd_step", "fit", "FitResult", "check_data", "minibatches",
           "METHODS"]

METHODS = ("cd", "pcd", "pt")
Chains = Union[list, TemperedChains]  # noqa: UP007  (a runtime alias: py3.10 has no list | Class)
OptimizerFactory = Callable[[list], torch.optim.Optimizer]


def _add_weight_decay(model: Any, weight_decay: float) -> None:
    if weight_decay:
        for w in model.weight_parameters():
            w.grad.add_(w, alpha=weight_decay)


def _update(model: Any, positive: Any, negative: Any, optimizer: Any,
            weight_decay: float) -> None:
    if isinstance(optimizer, _PlainSGD):
        optimizer.apply(model, positive, negative, weight_decay)
        return
    model.accumulate_gradient(positive, negative)
    _add_weight_decay(model, weight_decay)
    optimizer.step()


def _cd(model: Any, batch: torch.Tensor, optimizer: Any, k: int,
        generator: torch.Generator | None, weight_decay: float) -> None:
    positive = model.positive_phase(batch)
    start = [batch] + [bernoulli(x, generator=generator) for x in positive[1:]]
    _, negative = model.negative_phase(start, k, generator)
    _update(model, positive, negative, optimizer, weight_decay)


def _pcd(model: Any, batch: torch.Tensor, chains: Chains, optimizer: Any, k: int,
         generator: torch.Generator | None, weight_decay: float) -> Chains:
    positive = model.positive_phase(batch)
    if isinstance(chains, TemperedChains):
        negative = chains.advance(model, k, generator)
    else:
        chains, negative = model.negative_phase(chains, k, generator)
    _update(model, positive, negative, optimizer, weight_decay)
    return chains


@torch.no_grad()
def cd_step(model: Any, batch: torch.Tensor, optimizer: torch.optim.Optimizer, *, k: int = 1,
            generator: torch.Generator | None = None, weight_decay: float = 0.0) -> None:
    """One CD-k step on a minibatch (S, n_visible): chains start at the data (hidden units
    drawn from the positive phase's means), k Gibbs steps, gradient, optimizer step."""
    _cd(model, batch, optimizer, k, generator, weight_decay)


@torch.no_grad()
def pcd_step(model: Any, batch: torch.Tensor, chains: Chains, optimizer: torch.optim.Optimizer, *,
             k: int = 1, generator: torch.Generator | None = None,
             weight_decay: float = 0.0) -> Chains:
    """One PCD-k step: persistent ``chains`` advance k Gibbs steps (a
    [`TemperedChains`][] also exchanges replicas), gradient, optimizer step; returns the
    chains to pass to the next step (plain chains: a new list; tempered: the same object)."""
    return _pcd(model, batch, chains, optimizer, k, generator, weight_decay)


class _PlainSGD:
    """fit's default update when there is no momentum: the model's in-place
    ``sgd_update`` (the same numbers as torch.optim.SGD, without its per-step overhead)."""

    def __init__(self, learning_rate: float) -> None:
        self.learning_rate = learning_rate

    def apply(self, model: Any, positive: Any, negative: Any, weight_decay: float) -> None:
        model.sgd_update(positive, negative, self.learning_rate, weight_decay)


def check_data(data: object, n_visible: int, like: torch.Tensor) -> torch.Tensor:
    """Data (S, n_visible) with entries in [0, 1] (binary, or probabilities) as a tensor of
    ``like``'s dtype and device; a numpy array is accepted."""
    if isinstance(data, np.ndarray):
        data = torch.from_numpy(data)
    if not isinstance(data, torch.Tensor):
        raise TypeError(f"data must be a tensor or numpy array, got {type(data).__name__}")
    if data.ndim != 2 or data.shape[1] != n_visible or data.shape[0] < 1:
        raise ValueError(f"data must have shape (S, {n_visible}) with S >= 1, got "
                         f"{tuple(data.shape)}")
    data = data.to(dtype=like.dtype, device=like.device)
    if not bool(torch.isfinite(data).all()) or bool((data < 0).any()) \
            or bool((data > 1).any()):
        raise ValueError("data entries must lie in [0, 1] ({0,1} states or probabilities; "
                         "convert +-1 spins with (s + 1) / 2)")
    return data


def minibatches(data: torch.Tensor, batch_size: int, generator: torch.Generator | None,
                shuffle: bool = True) -> Iterator[torch.Tensor]:
    """Views of consecutive rows of ``data`` (shuffled once per call, one gather), each of
    ``batch_size`` rows but possibly the last."""
    if shuffle:
        data = data[torch.randperm(data.shape[0], generator=generator, device=data.device)]
    for start in range(0, data.shape[0], batch_size):
        yield data[start:start + batch_size]


@dataclass
class FitResult:
    """What [`fit`][] returns.

    Attributes:
        model: the trained model (the one passed in, trained in place).
        chains: the persistent chains at the end (PCD: [v, h, ...]; PT: the
            [`TemperedChains`][]; CD: None).
        history: per epoch, the callback's return values (empty without a callback).
        seconds: wall time of the training loop (validation and set-up excluded).
    """

    model: object
    chains: Chains | None
    history: list = field(default_factory=list)
    seconds: float = 0.0


@contextlib.contextmanager
def _threads(num_threads: int | None) -> Iterator[None]:
    if num_threads is None:
        yield
        return
    check_positive_int("num_threads", num_threads)
    before = torch.get_num_threads()
    torch.set_num_threads(num_threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def fit(model: Any, data: torch.Tensor | np.ndarray, *, epochs: int = 10, batch_size: int = 20,
        learning_rate: float = 0.1, method: str = "pcd", k: int = 1,
        n_chains: int | None = None, optimizer: torch.optim.Optimizer | OptimizerFactory |
        None = None, momentum: float = 0.0, weight_decay: float = 0.0, seed: int = 0,
        shuffle: bool = True, betas: torch.Tensor | None = None,
        callback: Callable[[int, object, Chains | None], object] | None = None,
        progress: bool = False, num_threads: int | None = None) -> FitResult:
    """Train ``model`` on ``data`` by CD-k, PCD-k or PT-PCD with minibatches.

    Args:
        model: an [`RBM`][torch_ising.machines.rbm.RBM] or a
            [`LayeredBoltzmannMachine`][torch_ising.machines.layered.LayeredBoltzmannMachine],
            trained in place.
        data: (S, n_visible) entries in [0, 1].
        epochs: passes over the data.
        batch_size: rows per step.
        learning_rate: of the default optimizer, ``torch.optim.SGD``.
        momentum: of the default optimizer (with momentum 0 an RBM is stepped in place by
            ``RBM.sgd_update``: the same numbers without the optimizer's per-step overhead).
        method: "cd", "pcd" or "pt" (parallel tempering; ``betas`` default: 10 betas from 1
            down to 0.5, evenly spaced).
        k: Gibbs steps per step.
        n_chains: persistent chains (default: ``batch_size``, as scikit-learn).
        optimizer: a ``torch.optim.Optimizer`` over the model's parameters, or a callable
            params -> optimizer; None: SGD(learning_rate, momentum).
        weight_decay: L2 penalty on the weights only (biases are not decayed).
        seed: seeds the generator of every draw (shuffles, chains).
        shuffle: reshuffle the rows every epoch.
        callback: called after each epoch as callback(epoch, model, chains); its return
            values are collected in [`FitResult.history`][].
        progress: a tqdm bar over epochs.
        num_threads: torch CPU threads during the fit (restored afterwards); None: leave
            them (small models run fastest on 1 thread).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    check_positive_int("epochs", epochs, minimum=0)
    check_positive_int("batch_size", batch_size)
    check_positive_int("k", k)
    seed = check_seed(seed)
    n_chains = batch_size if n_chains is None else check_positive_int("n_chains", n_chains)
    for name, value in (("learning_rate", learning_rate), ("momentum", momentum),
                        ("weight_decay", weight_decay)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not value >= 0 or math.isinf(value):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    if not all(hasattr(model, a) for a in ("positive_phase", "negative_phase",
                                           "accumulate_gradient", "init_chains_for_fit")):
        raise TypeError(f"model must be an RBM or a LayeredBoltzmannMachine, got "
                        f"{type(model).__name__}")
    if method == "pt" and not isinstance(model, RBM):
        raise ValueError("method='pt' (parallel tempering) is implemented for RBMs")
    like = next(model.parameters())
    n_visible = model.layer_sizes()[0]
    data = check_data(data, n_visible, like)
    params = list(model.parameters())
    if optimizer is None and momentum == 0 and hasattr(model, "sgd_update"):
        optimizer = cast(Any, _PlainSGD(learning_rate))  # not an Optimizer: no per-step cost
    elif optimizer is None:
        optimizer = torch.optim.SGD(params, lr=learning_rate, momentum=momentum)
    elif not isinstance(optimizer, torch.optim.Optimizer):
        optimizer = optimizer(params)
        if not isinstance(optimizer, torch.optim.Optimizer):
            raise TypeError("optimizer must be a torch.optim.Optimizer or a callable "
                            "returning one")
    generator = torch.Generator(device=like.device).manual_seed(seed)
    chains: Chains | None = None
    if method == "pcd":
        chains = model.init_chains_for_fit(n_chains, generator)
    elif method == "pt":
        ladder = default_betas(10, 0.5, like.dtype, like.device) if betas is None else betas
        chains = TemperedChains(model, n_chains, ladder, generator)
    history = []
    start = time.perf_counter()
    # one no_grad for the whole loop, the undecorated steps inside: nothing is checked or
    # set up per minibatch
    with _threads(num_threads), torch.no_grad():
        for epoch in tqdm(range(epochs), disable=not progress, desc="epochs"):
            for batch in minibatches(data, batch_size, generator, shuffle):
                if method == "cd":
                    _cd(model, batch, optimizer, k, generator, weight_decay)
                else:
                    assert chains is not None  # made above for "pcd" and "pt"
                    chains = _pcd(model, batch, chains, optimizer, k, generator,
                                  weight_decay)
            if callback is not None:
                history.append(callback(epoch, model, chains))
    return FitResult(model, chains, history, time.perf_counter() - start)
