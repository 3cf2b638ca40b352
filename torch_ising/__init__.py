"""torch-ising: batched Boltzmann-machine (Ising) controllers that adapt to criticality.

A PyTorch reproduction of Aguilera & Bedia (2018), "Adaptation to criticality through
organizational invariance in embodied agents", and a library for Boltzmann machines beyond it.
The package tree is its architecture, bottom to top (each layer imports only those below):

- [`torch_ising.model`][]: unit groups and coupling masks ([`Topology`][]), batched fields
  and couplings ([`IsingParams`][]), energies, exact enumeration.
- [`torch_ising.sampler`][]: the one sampler core every stage uses ([`Chains`][],
  [`run`][], [`Sampler`][]), recorders (what to measure, as data), Markov rules and the
  backends that implement them.
- [`torch_ising.machines`][]: Boltzmann machines as ``torch.nn.Module`` s.
- [`torch_ising.envs`][]: bodies (physics only) and their registry.
- [`torch_ising.learning`][], [`torch_ising.lattice`][], [`torch_ising.agents`][]:
  learning rules, the critical lattice's reference correlations, embodied agents.
- [`torch_ising.analysis`][]: estimators and figures; [`torch_ising.experiments`][] and
  [`torch_ising.reproduction`][]: the guarded runs and the paper's pipeline;
  [`torch_ising.commands`][]: the command line.
"""

from torch_ising._utils.version import __version__
from torch_ising.agents.training import train_embodied
from torch_ising.agents.training_config import TrainingConfig
from torch_ising.machines.boltzmann_machine import BoltzmannMachine
from torch_ising.model.energy import energy, local_fields
from torch_ising.model.exact import ExactStatistics, all_states, exact_statistics
from torch_ising.model.params import IsingParams
from torch_ising.model.topology import (
    Topology,
    bipartite,
    embodied,
    fully_connected,
    square_lattice,
)
from torch_ising.sampler.core import Chains, Sampler, run
from torch_ising.sampler.recorders import Behaviour, EnergyMoments, Moments, Recording, StateCounts


__all__ = [
    "__version__",
    "Topology", "bipartite", "embodied", "fully_connected", "square_lattice", "IsingParams",
    "energy", "local_fields", "exact_statistics", "ExactStatistics", "all_states",
    "Chains", "run", "Sampler", "Recording", "Moments", "EnergyMoments", "Behaviour",
    "StateCounts", "BoltzmannMachine", "TrainingConfig", "train_embodied",
]
