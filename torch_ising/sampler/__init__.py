"""The one sampler core: chains, [`run`][] and [`Sampler`][], what to record, and who runs it.

- [`core`][]: [`Chains`][torch_ising.sampler.core.Chains], [`run`][torch_ising.sampler.core.run],
  [`Sampler`][torch_ising.sampler.core.Sampler];
- [`recorders`][]: what a run measures, as data; [`statistics`][] and [`histograms`][]:
  the accumulators;
- [`registry`][]: Markov rules and backends as registered data;
- [`rules`][]: each rule in its readable eager form; [`backends`][]: the implementations.

Importing this package fills the rule and backend tables.
"""

from torch_ising.sampler.core import Chains, Sampler, run

__all__ = ["Chains", "run", "Sampler"]
