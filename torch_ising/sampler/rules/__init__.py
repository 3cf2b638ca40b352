"""The Markov rules, each in its readable eager form, registered in
[`torch_ising.sampler.registry.RULES`][]:

- ``"glauber"`` ([`glauber`][]): sequential heat-bath updates in a fresh random order per
  sweep; isolated networks, optionally with an input field and clamped units.
- ``"embodied"`` ([`embodied`][]): the same updates with one extra slot per sweep at which
  the environment steps and the sensor inputs are recomputed.
- ``"block-gibbs"`` ([`block_gibbs`][]): colour classes of mutually uncoupled units updated
  at once (two classes for an RBM); the same equilibrium as ``"glauber"``, another chain.

A new rule is a module here with its sweep function, one [`
register_rule`][torch_ising.sampler.registry.
register_rule] line below, and an implementation in a backend (the eager one:
[`torch_ising.sampler.backends.eager`][]).
"""

from __future__ import annotations

from torch_ising.sampler.registry import Rule, register_rule
from torch_ising.sampler.rules.block_gibbs import block_gibbs_sweep
from torch_ising.sampler.rules.embodied import embodied_sweep
from torch_ising.sampler.rules.glauber import glauber_sweep

register_rule(Rule("glauber", embodied=False, sweep=glauber_sweep,
                   summary="sequential heat-bath updates in a random order per sweep"),
              replace=True)
register_rule(Rule("embodied", embodied=True, sweep=embodied_sweep,
                   summary="Glauber updates with the environment's step as one more slot"),
              replace=True)
register_rule(Rule("block-gibbs", embodied=False, sweep=block_gibbs_sweep,
                   summary="colour classes of uncoupled units updated at once"),
              replace=True)
