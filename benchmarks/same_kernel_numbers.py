"""Same numbers from every compiled backend's kernel for the built-in bodies, digested.

``same_numbers.py`` samples the embodied chains on ``"numba"`` through ``run``; this adds
the kernel sessions of ``"numba"``, ``"numba-lanes"`` and ``"numba-cuda"`` (under numba's
CUDA simulator, which this script switches on before numba is imported, so no GPU is needed),
with state counts and heights recorded inside the kernels, for Mountain Car and the Acrobot at
fixed seeds (N = 9 and N = 37, the kernels' two field-update forms). One line per array: body,
backend, N, what, shape, sha256. Run it on two trees and ``diff`` the outputs::

    PYTHONPATH=/old/tree python benchmarks/same_kernel_numbers.py > before.txt
    PYTHONPATH=$PWD python benchmarks/same_kernel_numbers.py > after.txt
    diff before.txt after.txt && echo identical
"""

from __future__ import annotations

import hashlib
import os

os.environ["NUMBA_ENABLE_CUDASIM"] = "1"  # before numba is imported
os.environ.setdefault("TQDM_DISABLE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

import torch_ising as ti  # noqa: E402

try:
    from torch_ising.agents.embodied import make_embodiment
except ImportError:  # before the package layout
    from torch_ising.agents import make_embodiment


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]


def main() -> None:
    for env in ("mountain-car", "acrobot"):
        for n_hidden in (3, 31):
            emb = make_embodiment(env, n_hidden=n_hidden)
            topo = ti.embodied(n_hidden, 4, 2)
            g = torch.Generator().manual_seed(23)
            p = ti.IsingParams.random(6, topo, g, coupling_scale=0.6)
            for backend in ("numba", "numba-lanes", "numba-cuda"):
                gen = torch.Generator().manual_seed(9)
                chains = ti.Chains.start(p, gen, emb)
                rec = ti.Recording.of((ti.Behaviour(), ti.StateCounts(
                    {"motors": tuple(emb.motor_units), "hidden": tuple(range(4, 7))})),
                    6, p.n_units)
                sampler = ti.Sampler(p, 1.0, embodiment=emb, backend=backend).start(chains)
                sampler.sweep(150, rec, warmup=20)
                out = sampler.chains
                tag = f"{env} {backend} N={p.n_units} path={sampler.path}"
                counts = rec.counts()  # folds the kernel's sums into the recording
                rows = [("spins", out.spins), ("env", out.env_state), ("field", out.field),
                        ("mean_height", rec.behaviour.mean_height),
                        ("max_height", rec.behaviour.max_height)]
                rows += [(f"counts/{k}", torch.as_tensor(np.asarray(counts[k])))
                         for k in sorted(counts)]
                for what, t in rows:
                    a = t.detach().cpu().numpy()
                    print(f"{tag} {what} {tuple(a.shape)} {_digest(a)}", flush=True)


if __name__ == "__main__":
    main()
