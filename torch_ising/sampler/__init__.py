"""The one sampler core: chains, :func:`run` and :class:`Sampler`, what to record, and who runs it.

- :mod:`.core`: :class:`~torch_ising.sampler.core.Chains`, :func:`~torch_ising.sampler.core.run`,
  :class:`~torch_ising.sampler.core.Sampler`;
- :mod:`.recorders`: what a run measures, as data; :mod:`.statistics` and :mod:`.histograms`:
  the accumulators;
- :mod:`.registry`: Markov rules and backends as registered data;
- :mod:`.rules`: each rule in its readable eager form; :mod:`.backends`: the implementations.

Importing this package fills the rule and backend tables.
"""

from torch_ising.sampler.core import Chains, Sampler, run

__all__ = ["Chains", "run", "Sampler"]
