"""Command-line plumbing shared by the per-figure scripts of the embodied agents (Figs. 4-8).

Each script in ``scripts/`` stays one readable file for one figure; what they all need (where
our agents and the authors' are, which sizes exist, the beta-sweep options and cache) lives
here once.

Every registered body that has agents is drawn (the built-ins, installed packages' entry-point
bodies); ``--env A B ...`` picks bodies, by name or as ``package.module:NAME`` (a body defined
in a module, registered for the run). Our agents are found as
``--agents DIR/<env>/nhNN-agentK.npz`` (``torch-ising train --out DIR/<env>``); the authors'
when ``--reference-data PATH`` is given or ../shared/reference-data exists
(``EmbodiedAgents.from_authors``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torch_ising._utils.bounds import cli_flag
from torch_ising.analysis.beta_sweep import SweepConfig, curves, run_beta_sweeps
from torch_ising.analysis.agent_runs import load_agents
from torch_ising.authors.networks import reference_data_dir
from torch_ising.commands.env_args import ENV_HELP, add_env_argument
from torch_ising.envs.registry import RegisteredNames

__all__ = ["ENVS", "AgentSource", "figure_parser", "add_beta_sweep_arguments", "agent_sources",
           "selected_envs", "swept_curves"]

#: the registered bodies, in registration order (a live view of the env registry)
ENVS = RegisteredNames()


@dataclass(frozen=True)
class AgentSource:
    """Where one set of agents lives: ``who`` is "ours" or "authors"."""

    who: str
    root: Path

    @property
    def authors(self) -> bool:
        return self.who == "authors"

    @property
    def title(self) -> str:
        """Suffix for figure titles."""
        return " (ours)" if self.who == "ours" else " (authors' agents)"

    def stem(self, base: str) -> str:
        """File stem of a figure: ``base`` for ours, ``base_authors`` for the authors'."""
        return base if self.who == "ours" else base + "_authors"

    def has(self, env: str, n_hidden: int) -> bool:
        """Whether agents of this size exist for ``env``."""
        return any((self.root / env).glob(f"nh{n_hidden:02d}-agent*.npz"))

    def load(self, env: str, n_hidden: int) -> Any:
        """The [`EmbodiedAgents`][torch_ising.agents.embodied.EmbodiedAgents] of one size."""
        return load_agents(self.root if self.authors else self.root / env, env, n_hidden,
                           self.authors)


def figure_parser(doc: str | None) -> argparse.ArgumentParser:
    """A parser with the options every figure script takes: --agents, --reference-data, --out,
    --env."""
    p = argparse.ArgumentParser(description=doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_env_argument(p, nargs="+", default=None,
                     help=f"bodies to draw (default: every registered body that has agents): "
                          f"each {ENV_HELP}")
    p.add_argument("--agents", type=Path, default=Path("runs/agents"), help="our agents' root")
    p.add_argument("--reference-data", type=Path, default=None, help="the authors' data folder")
    p.add_argument("--out", type=Path, default=Path("figures"))
    return p


def _smoothing(text: str) -> float | str:
    return text if text == "auto" else float(text)


def add_beta_sweep_arguments(p: argparse.ArgumentParser, sizes: list[int]) -> None:
    """Options of a beta sweep (paper defaults: 101 betas, 10^6 sweeps, reset every 5*10^4)."""
    p.add_argument("--sizes", nargs="+", **cli_flag("hidden", default=sizes, help="N_h"))
    p.add_argument("--betas", **cli_flag("betas", default=101, help="betas (default 101)"))
    p.add_argument("--sweeps", **cli_flag("sweeps", default=10 ** 6,
                                          help="sweeps per beta (default 10^6)"))
    p.add_argument("--reset-every", **cli_flag("reset-every", default=5 * 10 ** 4,
                                               help="sweeps between resets (default 5 x 10^4)"))
    p.add_argument("--smoothing", type=_smoothing, default="auto",
                   help="splrep s: a number (the paper's is 1) or auto (noise-scaled per curve)")
    p.add_argument("--cache", type=Path, default=Path("runs/beta-sweeps"),
                   help="beta sweeps are cached here and shared by Figs. 4, 5 and 8")


def selected_envs(args: argparse.Namespace) -> list[str]:
    """The bodies a figure covers: ``--env``'s, else every registered one (in registration
    order; a figure draws those that have agents)."""
    chosen = getattr(args, "env", None)
    return list(dict.fromkeys(chosen)) if chosen else list(ENVS)


def agent_sources(args: argparse.Namespace) -> list[AgentSource]:
    """Ours, then the authors' when their data folder is given or found."""
    sources = [AgentSource("ours", args.agents)]
    ref = args.reference_data or reference_data_dir()
    if ref is not None:
        sources.append(AgentSource("authors", Path(ref)))
    return sources


def swept_curves(source: AgentSource, args: argparse.Namespace, group: str
                 ) -> dict[str, dict[int, dict]]:
    """env -> N_h -> [`torch_ising.analysis.beta_sweep.curves`][] of ``group``, sweeping (or reading
    the cache of) every size of ``args.sizes`` that exists."""
    config = SweepConfig(n_betas=args.betas, sweeps=args.sweeps, reset_every=args.reset_every)
    data: dict[str, dict[int, dict]] = {}
    for env in selected_envs(args):
        sizes = [nh for nh in args.sizes if source.has(env, nh)]
        if not sizes:
            continue
        results = run_beta_sweeps(lambda nh, env=env: source.load(env, nh), sizes, config,
                                  args.cache / source.who / env, label=source.who,
                                  progress=True, log=print)
        data[env] = {nh: curves(r, group, args.smoothing) for nh, r in results.items()}
    return data
