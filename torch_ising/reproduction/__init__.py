"""The reproduction of the paper as a list of stages (``torch-ising reproduce``).

- [`presets`][torch_ising.reproduction.presets]: [`Preset`][] (sizes, sweeps, environments)
  and the shipped ``smoke``, ``quick`` and ``paper`` presets.
- [`pipeline`][torch_ising.reproduction.pipeline]: the stage declarations and [`reproduce`][],
  which walks them through the cache [`torch_ising.runs.stage_cache.Stages`][].
- [`stages`][torch_ising.reproduction.stages] and
  [`figure_stages`][torch_ising.reproduction.figure_stages]: what each stage does, through the
  library.

The report's text is [`torch_ising.reproduction.claims`][].
"""

from torch_ising.reproduction.pipeline import Run, Stage, StageFailed, reproduce, stage_list
from torch_ising.reproduction.presets import BEHAVIOUR_BETAS, PRESETS, Preset

__all__ = ["reproduce", "stage_list", "Stage", "Run", "StageFailed", "Preset", "PRESETS",
           "BEHAVIOUR_BETAS"]
