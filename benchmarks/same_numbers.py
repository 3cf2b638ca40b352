"""Same numbers before and after a refactoring: every stage's sampling at fixed seeds, digested.

Runs ``torch-ising reproduce --preset quick`` (every stage: P(c), isolated learning and heat
capacities, embodied training, beta sweeps, Zipf counts, behaviour, task difficulty) and
``torch-ising train`` for every built-in body, then samples through the public core with every
rule and backend at fixed seeds, and prints one line per array: its file, key, shape and the
sha256 of its bytes. Timings, paths and dates are not digested (they differ from run to run).
Run it on two commits and compare the outputs with ``diff``; identical lines mean the
refactoring changed no number::

    python benchmarks/same_numbers.py --out /tmp/before > before.txt
    (change the code)
    python benchmarks/same_numbers.py --out /tmp/after > after.txt
    diff before.txt after.txt && echo identical

It runs for 2-3 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

# keys whose values are run-specific (times, paths, versions), not numbers of the science
SKIP_KEYS = ("settings_json", "manifest", "time", "seconds", "elapsed", "path", "commit",
             "version", "date", "host", "machine")


def _digest(a: np.ndarray) -> str:
    a = np.ascontiguousarray(a)
    if a.dtype.kind in "OUS":
        return hashlib.sha256(repr(a.tolist()).encode()).hexdigest()[:16]
    return hashlib.sha256(a.tobytes()).hexdigest()[:16]


def _skip(key: str) -> bool:
    return any(s in key.lower() for s in SKIP_KEYS)


def digest_folder(root: Path) -> list[str]:
    lines = []
    for path in sorted(root.rglob("*.npz")):
        if "checkpoints" in path.parts or "shards" in path.parts:
            continue
        with np.load(path, allow_pickle=False) as z:
            for key in sorted(z.files):
                if _skip(key):
                    continue
                a = z[key]
                lines.append(f"{path.relative_to(root)} {key} {a.dtype} {a.shape} {_digest(a)}")
    results = root / "results.json"
    if results.exists():
        lines += _json_lines("results.json", json.loads(results.read_text()))
    return lines


def _json_lines(prefix: str, value) -> list[str]:
    if isinstance(value, dict):
        out = []
        for k in sorted(value):
            if not _skip(str(k)):
                out += _json_lines(f"{prefix}/{k}", value[k])
        return out
    if isinstance(value, list) and value and all(isinstance(v, (int, float)) for v in value):
        return [f"{prefix} {_digest(np.asarray(value, dtype=np.float64))}"]
    if isinstance(value, list):
        out = []
        for i, v in enumerate(value):
            out += _json_lines(f"{prefix}[{i}]", v)
        return out
    if isinstance(value, float):
        return [f"{prefix} {value!r}"]
    if isinstance(value, (int, bool)) or value is None:
        return [f"{prefix} {value!r}"]
    return []  # strings: prose, paths


def cli(*args: str) -> None:
    exe = Path(sys.executable).with_name("torch-ising")
    subprocess.run([str(exe), *args, "--quiet"], check=True, stdout=subprocess.DEVNULL)


def api_lines() -> list[str]:
    """Sampling through the public core: every rule and backend at fixed seeds."""
    import torch
    import torch_ising as ti
    lines = []

    def add(name, t):
        lines.append(f"api {name} {tuple(t.shape)} {_digest(t.detach().cpu().numpy())}")

    g = torch.Generator().manual_seed(11)
    params = ti.IsingParams.random(6, ti.fully_connected(9), g, coupling_scale=0.7)
    for backend in ("torch", "numba", "numba-lanes"):
        gen = torch.Generator().manual_seed(3)
        chains = ti.Chains.start(params, gen)
        rec = ti.Recording.of((ti.Moments(), ti.EnergyMoments()), 6, 9)
        try:
            out = ti.run(chains, params, 1.0, 300, recording=rec, backend=backend)
        except ValueError as e:  # a backend this build does not register
            lines.append(f"api {backend} unavailable {e}")
            continue
        add(f"{backend}/spins", out.spins)
        add(f"{backend}/means", rec.statistics.means)
        add(f"{backend}/heat_capacity", rec.statistics.heat_capacity(1.0))
    # block Gibbs on a bipartite model
    bip = ti.IsingParams.random(4, ti.bipartite(5, 7), g, coupling_scale=0.5)
    gen = torch.Generator().manual_seed(5)
    chains = ti.Chains.start(bip, gen)
    rec = ti.Recording.of((ti.Moments(),), 4, 12)
    try:
        out = ti.run(chains, bip, 1.0, 300, recording=rec, rule="block-gibbs")
    except TypeError:  # before rules were named: block Gibbs was a backend
        out = ti.run(chains, bip, 1.0, 300, recording=rec, backend="block-gibbs")
    add("block-gibbs/spins", out.spins)
    add("block-gibbs/means", rec.statistics.means)
    # embodied chains of every built-in body, eager and compiled, with state counts
    try:
        from torch_ising.agents.embodied.embodied import make_embodiment
    except ImportError:
        from torch_ising.agents.embodied import make_embodiment
    import torch_ising.envs.cartpole  # noqa: F401  (registers CartPole where that is not default)
    for env in ("mountain-car", "acrobot", "cartpole"):
        emb = make_embodiment(env, n_hidden=3)
        topo = ti.embodied(3, 4, 2)
        p = ti.IsingParams.random(4, topo, g, coupling_scale=0.4)
        for backend in ("torch", "numba"):
            gen = torch.Generator().manual_seed(7)
            chains = ti.Chains.start(p, gen, emb)
            rec = ti.Recording.of((ti.Moments(), ti.Behaviour(),
                                   ti.StateCounts({"hidden": tuple(range(4, 7))})), 4, p.n_units)
            out = ti.run(chains, p, 1.0, 200, embodiment=emb, recording=rec, backend=backend)
            add(f"{env}/{backend}/spins", out.spins)
            add(f"{env}/{backend}/env", out.env_state)
            add(f"{env}/{backend}/means", rec.statistics.means)
            counts = rec.counts()["hidden"]
            add(f"{env}/{backend}/counts", counts if hasattr(counts, "shape") else
                torch.as_tensor(np.asarray(counts)))
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="a scratch folder (emptied first)")
    args = ap.parse_args()
    out = Path(args.out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    os.environ.setdefault("TQDM_DISABLE", "1")
    cli("reproduce", "--preset", "quick", "--out", str(out / "quick"))
    for env in ("mountain-car", "acrobot"):
        cli("train", "--env", env, "--hidden", "2", "4", "--agents", "2", "--trials", "10",
            "--sweeps", "200", "--seed", "4", "--out", str(out / f"train-{env}"))
    for line in digest_folder(out) + api_lines():
        print(line)


if __name__ == "__main__":
    main()
