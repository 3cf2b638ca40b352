"""RBMs on binarized digits: seconds per epoch and model quality, scikit-learn / plain torch /
torch-ising, side by side in one run.

Data: scikit-learn's 8x8 digits (1797 images, shipped with it), pixel >= 8 of 16 -> 1, so 64
visible units; a fixed 80/20 train/test split (seed 0). Algorithm for every row: PCD-1 with
persistent hidden chains (as many as the batch), hidden means in both phases, plain SGD with
learning rate 0.1, weights N(0, 0.01^2), biases 0, chains starting at 0 (scikit-learn's
``BernoulliRBM``). Settings:
  (a) 64 hidden units, batch 20 (20 persistent chains);
  (b) 256 hidden units, batch 256.
Rows: ``sklearn`` (``BernoulliRBM.fit``, float64), ``plain torch`` (the same algorithm in a
dozen lines of torch, written below, float32) and ``torch-ising`` (``torch_ising.learning.data
.fit`` on ``torch_ising.machines.rbm.RBM``, float32). Each is timed over ``--epochs`` epochs,
best of ``--repeats`` fits; every library runs on one thread (torch.set_num_threads(1),
threadpoolctl for numpy's BLAS), since these matrices are far too small to gain from more.

Quality (the fits of the first repeat): AIS test log-likelihood (nats per image, +- the AIS
stderr of log Z), exact pseudo-log-likelihood on the test set (every unit; scikit-learn's
``score_samples`` is an unbiased one-unit estimate of the same number), and the samples' mean
Hamming distance to the nearest training digit (100 chains, 1000 Gibbs steps from random
states, binary visible draws). All scores use the same torch-ising functions on each model's
parameters.

``--causes`` adds the experiment on what made an earlier hand loop through the generic
sampler produce noisy samples (plain-torch variants of setting (a), see the printed notes).

    python benchmarks/bench_rbm.py [--quick] [--epochs 20] [--repeats 3] [--causes]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from torch_ising.analysis.likelihood import (ais_log_partition, log_likelihood,
                                             pseudo_log_likelihood)
from torch_ising.learning.data import fit
from torch_ising.machines.rbm import RBM

SETTINGS = {"a": dict(n_hidden=64, batch_size=20), "b": dict(n_hidden=256, batch_size=256)}
LEARNING_RATE = 0.1


def binarized_digits(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(train (1437, 64), test (360, 64)) float64 {0,1} digits."""
    from sklearn.datasets import load_digits
    x = (load_digits().data >= 8).astype(np.float64)
    order = np.random.default_rng(seed).permutation(len(x))
    cut = int(0.8 * len(x))
    return x[order[:cut]], x[order[cut:]]


def plain_torch_pcd(train: torch.Tensor, n_hidden: int, batch_size: int, epochs: int,
                    seed: int, lr: float = LEARNING_RATE, persistent: bool = True,
                    same_noise: bool = False, ising_steps: bool = False
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The reference: PCD-1 as scikit-learn does it, in plain torch. Returns (W, a, b).

    The keyword variants exist for the ``--causes`` experiment only:
    ``persistent=False, same_noise=True``: each step's negative phase is one Gibbs step from
    the same random state with the same random numbers (what ``BoltzmannMachine.sample()``
    without chains or a generator gave: a new seed-0 generator per call);
    ``ising_steps``: SGD steps taken in the +-1 coordinates of ``BoltzmannMachine``
    (dJ = lr/2 d<s t>, dh = lr d<s>, with sampled hidden states in the positive phase), the
    learning-rate number reused as is.
    """
    g = torch.Generator().manual_seed(seed)
    nv = train.shape[1]
    W = 0.01 * torch.randn(nv, n_hidden, generator=g)
    a = torch.zeros(nv)
    b = torch.zeros(n_hidden)
    h_chain = torch.zeros(batch_size, n_hidden)
    for _ in range(epochs):
        for v in train[torch.randperm(len(train), generator=g)].split(batch_size):
            hp = torch.sigmoid(v @ W + b)
            if same_noise:
                g0 = torch.Generator().manual_seed(0)
                h_chain = torch.bernoulli(torch.full((batch_size, n_hidden), 0.5), generator=g0)
                vn = torch.bernoulli(torch.sigmoid(h_chain @ W.T + a), generator=g0)
            else:
                vn = torch.bernoulli(torch.sigmoid(h_chain @ W.T + a), generator=g)
            hn = torch.sigmoid(vn @ W + b)
            if ising_steps:
                hs = torch.bernoulli(hp, generator=g)
                hns = torch.bernoulli(hn, generator=g)
                s_p, t_p, s_n, t_n = 2 * v - 1, 2 * hs - 1, 2 * vn - 1, 2 * hns - 1
                dJ = lr / 2 * (s_p.T @ t_p / len(v) - s_n.T @ t_n / len(vn))
                dhv = lr * (s_p.mean(0) - s_n.mean(0))
                dhh = lr * (t_p.mean(0) - t_n.mean(0))
                # the same step mapped to {0,1} coordinates (rbm module docstring)
                W = W + 4 * dJ
                a = a + 2 * dhv - 2 * dJ.sum(1)
                b = b + 2 * dhh - 2 * dJ.sum(0)
            else:
                W += lr * (v.T @ hp / len(v) - vn.T @ hn / len(vn))
                a += lr * (v.mean(0) - vn.mean(0))
                b += lr * (hp.mean(0) - hn.mean(0))
            if persistent and not same_noise:
                h_chain = torch.bernoulli(hn, generator=g)
    return W, a, b


def _rbm_of(W, a, b) -> RBM:
    W = torch.as_tensor(np.asarray(W), dtype=torch.float64)
    rbm = RBM(W.shape[0], W.shape[1], weight_scale=0.0, dtype=torch.float64)
    with torch.no_grad():
        rbm.weight.copy_(W)
        rbm.visible_bias.copy_(torch.as_tensor(np.asarray(a), dtype=torch.float64))
        rbm.hidden_bias.copy_(torch.as_tensor(np.asarray(b), dtype=torch.float64))
    return rbm


def _time_fits(fns: dict, repeats: int, epochs: int) -> tuple[dict, dict]:
    """Best seconds per epoch of each fit function, and its models (one per repeat). One
    untimed call of each first (one-off costs: imports, first-call set-up of torch.optim
    and of BLAS), then the repeats interleaved, so load from other jobs hits all alike."""
    for fn in fns.values():
        fn(0)
    best = {name: math.inf for name in fns}
    first: dict = {}
    for r in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            out = fn(r)
            best[name] = min(best[name], (time.perf_counter() - t0) / epochs)
            first.setdefault(name, []).append(out)
    return best, first


def _nearest_distance(samples: torch.Tensor, train: torch.Tensor) -> float:
    """Mean over samples of the Hamming distance to the nearest training digit."""
    d = torch.cdist(samples.double(), train.double(), p=1)
    return float(d.min(1).values.mean())


def _scores(rbm: RBM, train: torch.Tensor, test: torch.Tensor, n_betas: int, seed: int
            ) -> tuple[float, float, float, float]:
    """(AIS test log-likelihood, its AIS stderr, pseudo-log-likelihood, sample distance)."""
    g = torch.Generator().manual_seed(seed)
    est = ais_log_partition(rbm, n_runs=100, n_betas=n_betas, data=train, generator=g)
    ll = log_likelihood(rbm, test, est)
    pll = pseudo_log_likelihood(rbm, test)
    samples = rbm.sample(100, 1000, generator=g)
    return ll.mean, ll.stderr_log_z, pll, _nearest_distance(samples, train)


def quality(rbms: list[RBM], train: torch.Tensor, test: torch.Tensor, n_betas: int
            ) -> tuple[str, str, str]:
    """Each score as mean +- sd over the fits (seeds): the seed-to-seed noise that "within
    noise" refers to; the log-likelihood also gives the mean AIS stderr in brackets."""
    rows = np.array([_scores(r, train, test, n_betas, seed=1) for r in rbms])

    def fmt(col: int) -> str:
        sd = f" +- {rows[:, col].std(ddof=1):.2f}" if len(rows) > 1 else ""
        return f"{rows[:, col].mean():.2f}{sd}"

    return f"{fmt(0)} (AIS +- {rows[:, 1].mean():.2f})", fmt(2), fmt(3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="CI size: 2 epochs, 1 repeat")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--causes", action="store_true",
                    help="also run the noisy-samples experiment (setting (a))")
    args = ap.parse_args()
    epochs, repeats, n_betas = (2, 1, 200) if args.quick else (args.epochs, args.repeats,
                                                               2000)
    from sklearn.neural_network import BernoulliRBM
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    train_np, test_np = binarized_digits()
    train = torch.as_tensor(train_np, dtype=torch.float32)
    test64 = torch.as_tensor(test_np)
    train64 = torch.as_tensor(train_np)
    print(f"binarized digits: {len(train_np)} train, {len(test_np)} test, 64 visible; PCD-1, "
          f"SGD {LEARNING_RATE}, {epochs} epochs, best of {repeats} (interleaved, after one "
          f"untimed fit each); 1 thread each\n")
    times: dict[tuple[str, str], float] = {}
    models: dict[tuple[str, str], RBM] = {}
    with threadpool_limits(1):
        for key, s in SETTINGS.items():
            nh, bs = s["n_hidden"], s["batch_size"]

            def run_sklearn(r, nh=nh, bs=bs):
                m = BernoulliRBM(n_components=nh, learning_rate=LEARNING_RATE, batch_size=bs,
                                 n_iter=epochs, random_state=r)
                m.fit(train_np)
                return _rbm_of(m.components_.T, m.intercept_visible_, m.intercept_hidden_)

            def run_plain(r, nh=nh, bs=bs):
                return _rbm_of(*plain_torch_pcd(train, nh, bs, epochs, seed=r))

            def run_ours(r, nh=nh, bs=bs):
                rbm = RBM(64, nh, generator=torch.Generator().manual_seed(r))
                fit(rbm, train, epochs=epochs, batch_size=bs, learning_rate=LEARNING_RATE,
                    seed=r)
                return rbm.double()

            best, first = _time_fits({"sklearn": run_sklearn, "plain torch": run_plain,
                                      "torch-ising": run_ours}, repeats, epochs)
            for name in best:
                times[key, name], models[key, name] = best[name], first[name]

    print("## Seconds per epoch (lower is better)\n")
    print("| setting | sklearn | plain torch | torch-ising | torch-ising / sklearn | "
          "torch-ising / plain torch |")
    print("|---|---|---|---|---|---|")
    for key, s in SETTINGS.items():
        sk, pt, ours = (times[key, n] for n in ("sklearn", "plain torch", "torch-ising"))
        print(f"| ({key}) {s['n_hidden']} hidden, batch {s['batch_size']} | {sk:.4f} | "
              f"{pt:.4f} | {ours:.4f} | {ours / sk:.2f} | {ours / pt:.2f} |")

    print("\n## Quality (test set; mean +- sd over the "
          f"{repeats} fits (seeds); AIS log Z over 100 runs x {n_betas} betas, base rates of "
          "the training data)\n")
    print("| setting | implementation | test log-likelihood (AIS) | pseudo-log-likelihood | "
          "sample distance to nearest training digit |")
    print("|---|---|---|---|---|")
    for key, s in SETTINGS.items():
        for name in ("sklearn", "plain torch", "torch-ising"):
            ll, pll, dist = quality(models[key, name], train64, test64, n_betas)
            print(f"| ({key}) | {name} | {ll} | {pll} | {dist} |")

    if args.causes:
        print("\n## Why a hand loop gave noisy samples (setting (a), plain-torch variants)\n")
        print("| variant | test log-likelihood (AIS) | pseudo-log-likelihood | "
              "sample distance |")
        print("|---|---|---|---|")
        nh, bs = SETTINGS["a"]["n_hidden"], SETTINGS["a"]["batch_size"]
        variants = {
            "reference PCD-1": {},
            "negative phase from the same seed-0 noise every step": dict(
                persistent=False, same_noise=True),
            "steps in +-1 coordinates, same lr number": dict(ising_steps=True),
            "steps in +-1 coordinates, lr / 8": dict(ising_steps=True,
                                                     lr=LEARNING_RATE / 8),
        }
        for label, kw in variants.items():
            rbm = _rbm_of(*plain_torch_pcd(train, nh, bs, epochs, seed=0, **kw))
            ll, pll, dist = quality([rbm], train64, test64, n_betas)
            print(f"| {label} | {ll} | {pll} | {dist} |")
        rbm = models["a", "torch-ising"][0]
        samples = rbm.sample(100, 1000, generator=torch.Generator().manual_seed(1))
        d_pm = _nearest_distance(2 * samples - 1, 2 * train64 - 1)
        print(f"| torch-ising samples measured as +-1 spins (L1 = 2 x Hamming) | | | "
              f"{d_pm:.2f} |")
        print("\nSteps taken in the +-1 coordinates (what a loop over BoltzmannMachine does) "
              "are not\nscikit-learn's steps rescaled: dL/dJ = 4 d<vh> - 2 d<v> - 2 d<h> mixes "
              "the fields into the\ncoupling step (a centred gradient). With the same "
              "number they are ~8x too large; with\nlr / 8 they fit the data as well or "
              "better (likelihoods above) yet sample further from\nevery training digit. "
              "torch-ising's RBM steps in {0,1} coordinates, as scikit-learn does.")


if __name__ == "__main__":
    main()
