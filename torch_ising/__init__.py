"""torch-ising: batched Boltzmann-machine (Ising) controllers that adapt to criticality.

A PyTorch reproduction of Aguilera & Bedia (2018), "Adaptation to criticality through
organizational invariance in embodied agents". The core pieces:

- [`torch_ising.model.topology`][]: unit groups and coupling masks (embodied, fully connected,
  lattice, bipartite, or your own).
- [`torch_ising.model.params`][]: batched fields and couplings, [`IsingParams`][].
- [`torch_ising.sampler.core`][]: the one sampler core every stage uses ([`Chains`][],
  [`run`][], [`Sampler`][]), with [`torch_ising.sampler.recorders`][] (what to measure, as data)
  and [`torch_ising.sampler.registry`][] (who runs it).
- [`torch_ising.sampler.rules.glauber`][]: the sequential Glauber sweep (the eager reference
backend).
- [`torch_ising.model.exact`][]: exact enumeration, the oracle for small networks.
- [`torch_ising.sampler.rules.embodied`][]: a controller and its environment in one sweep.
"""

from torch_ising.model.energy import energy, local_fields
from torch_ising.model.exact import ExactStatistics, all_states, exact_statistics
from torch_ising.sampler.rules.glauber import (
    GlauberChain,
    glauber_sweep,
    random_state,
    run_sweeps,
)
from torch_ising.model.params import IsingParams
from torch_ising.sampler.recorders import (
    Behaviour,
    EnergyMoments,
    Moments,
    Recording,
    StateCounts,
)
from torch_ising.sampler.core import Chains, Sampler, run
from torch_ising.sampler.statistics import SweepStatistics
from torch_ising.model.topology import (
    Topology,
    bipartite,
    embodied,
    fully_connected,
    square_lattice,
)

__version__ = "0.2.0"

__all__ = [
    "IsingParams", "Topology", "bipartite", "embodied", "fully_connected", "square_lattice",
    "energy", "local_fields", "glauber_sweep", "run_sweeps", "random_state", "GlauberChain",
    "SweepStatistics", "exact_statistics", "ExactStatistics", "all_states",
    "Chains", "run", "Sampler", "Recording", "Moments", "EnergyMoments", "Behaviour",
    "StateCounts",
]
