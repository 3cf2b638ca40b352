"""What a caller may pass as a body: a registered name, an [`EnvSpec`][], or an
[`Embodiment`][torch_ising.sampler.rules.embodied.Embodiment]; all become one EnvSpec.

[`resolve_body`][] is the one entry the trainer (``TrainingConfig(env=...)``) and the agents
(``EmbodiedAgents.new/load(env=...)``) use, so every body takes the same path: its numbers of
sensor and motor units, its sensor coding and motor decoding come from the spec, never from
constants. An EnvSpec need not be registered to train; registering it
(``torch_ising.envs.register_env``) is what lets agent files of that body be loaded by name.

[`spec_from_embodiment`][] wraps an Embodiment (five batched callables with fixed sensor and
motor units) as a spec with one preset, ``"default"``: the sensor count is
``len(embodiment.sensor_units)``, the motor count ``len(embodiment.motor_units)``; the units
themselves are rebuilt for each controller size (sensors first, motors last, as
``topology.embodied``), so the embodiment's own indices only say how many there are.
"""

from __future__ import annotations

import re
import types
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from torch_ising.envs.registry import EnvSpec, get_env, normalize_name

from torch_ising.sampler.rules.embodied import Embodiment
from torch_ising.model.topology import Topology, embodied
import hashlib

if TYPE_CHECKING:
    from torch_ising.model.topology import Topology

__all__ = ["resolve_body", "spec_from_embodiment", "EmbodimentParams", "unregistered_message",
           "controller_topology", "topology_label"]


@dataclass(frozen=True)
class EmbodimentParams:
    """The (empty) constants of a body made from an Embodiment: its callables hold them."""

    @classmethod
    def default(cls) -> EmbodimentParams:
        """The one preset: an embodiment's constants live in its callables, not here."""
        return cls()


def spec_from_embodiment(embodiment: Embodiment, name: str | None = None) -> EnvSpec:
    """An [`EnvSpec`][] of ``embodiment`` (not registered; see the module docstring).

    ``name`` (default: the embodiment's ``name``, normalized) labels agent files. The state
    width D is read from one ``reset`` of 2 rows (a fixed seed, so it draws nothing from the
    caller's generators).
    """
    if not isinstance(embodiment, Embodiment):
        raise TypeError(f"expected an Embodiment, got {type(embodiment).__name__}")
    # a label such as "My Pendulum" becomes "my-pendulum" (spec names are words joined by -)
    key = re.sub(r"[^a-z0-9]+", "-", normalize_name(name if name is not None
                                                     else embodiment.name)).strip("-")
    probe = embodiment.reset(2, torch.Generator().manual_seed(0), torch.float64)
    if probe.ndim != 2 or probe.shape[0] != 2:
        raise ValueError(f"embodiment {key!r}: reset(2, ...) must return (2, D), got "
                         f"{tuple(probe.shape)}")
    emb = embodiment
    module = types.ModuleType(f"embodiment_{key.replace('-', '_')}")
    module.STATE_DIM = int(probe.shape[1])
    module.EMBODIMENT = emb  # make_embodiment rewires this one (keeping its kernel)
    module.reset = lambda params, batch_size, generator=None, dtype=torch.float64, \
        device=None: emb.reset(batch_size, generator, dtype)
    module.step = lambda state, action, params, *, check=True: emb.step(state, action)
    module.observation = lambda state, params: state.clone()
    module.height = lambda state, params: emb.height(state)
    module.sense = lambda state, params: emb.sense(state)
    module.act = emb.act
    # sensor_speed / sensor_range are required of every module; ``sense`` overrides them here
    module.sensor_speed = lambda state, params: state[:, 0]
    module.sensor_range = lambda params: 1.0
    module.goal_reached = (lambda state, params: emb.goal_reached(state)) \
        if emb.goal_reached is not None else \
        (lambda state, params: torch.zeros(state.shape[0], dtype=torch.bool,
                                           device=state.device))
    module.state_bounds = lambda params: (np.full(module.STATE_DIM, -np.inf),
                                          np.full(module.STATE_DIM, np.inf))
    return EnvSpec(name=key, module=module, params_type=EmbodimentParams,
                   presets={"default": EmbodimentParams.default}, default_preset="default",
                   n_sensors=len(emb.sensor_units), n_motors=len(emb.motor_units),
                   title=emb.name)


def resolve_body(env: Any) -> EnvSpec:
    """The spec of ``env``: a registered name (any spelling), an EnvSpec (as it is) or an
    Embodiment ([`spec_from_embodiment`][])."""
    if isinstance(env, EnvSpec):
        return env
    if isinstance(env, Embodiment):
        return spec_from_embodiment(env)
    if isinstance(env, str):
        return get_env(env)
    raise TypeError(f"env must be a registered body's name, an EnvSpec or an Embodiment, got "
                    f"{type(env).__name__}")


def unregistered_message(name: str) -> str:
    """How to make agent files of body ``name`` loadable (it is not registered)."""
    return (f"body {name!r} is not registered: install the package whose "
            f"'torch_ising.envs' entry point provides it, import the module that registers "
            f"it, or register it with "
            f"`torch_ising.envs.register_env(EnvSpec(name={name!r}, module=..., "
            f"params_type=..., presets={{...}}))`, or pass the body as "
            f"`EmbodiedAgents.load(files, env=<EnvSpec or Embodiment>)`")


def controller_topology(spec: EnvSpec, n_hidden: int, topology: Any = None) -> Topology:
    """The controller of ``spec``'s body with ``n_hidden`` hidden units.

    ``topology``: None (``topology.embodied``, the paper's), a factory
    ``(n_hidden, n_sensors, n_motors) -> Topology`` (e.g. ``topology.layered``) or a
    Topology. The result must have groups ``sensors`` and ``motors`` with the body's counts
    (the sensor and motor units the embodiment is wired to) and ``hidden`` of ``n_hidden``
    units; anything else is refused here, before it could train the wrong wiring.
    """
    if topology is None:
        topo = embodied(n_hidden, spec.n_sensors, spec.n_motors)
    elif isinstance(topology, Topology):
        topo = topology
    elif callable(topology):
        topo = topology(n_hidden, spec.n_sensors, spec.n_motors)
        if not isinstance(topo, Topology):
            raise TypeError(f"the topology factory returned a {type(topo).__name__}, not a "
                            f"Topology")
    else:
        raise TypeError(f"topology must be None, a Topology or a factory (n_hidden, n_sensors, "
                        f"n_motors) -> Topology, got {type(topology).__name__}")
    for group, count in (("sensors", spec.n_sensors), ("motors", spec.n_motors),
                         ("hidden", n_hidden)):
        units = topo.groups.get(group)
        if units is None or len(units) != count:
            raise ValueError(f"the controller of {spec.name!r} needs a group {group!r} of "
                             f"{count} units; the topology has "
                             f"{'none' if units is None else len(units)} (groups: "
                             f"{sorted(topo.groups)})")
    return topo


def topology_label(topology: Any) -> str | None:
    """How a run's settings name its topology: None for the default (so the settings of
    default runs are those of earlier versions), ``module.qualname`` of a factory, or
    ``mask:<sha1 of the mask>`` of a fixed Topology."""

    if topology is None:
        return None
    if isinstance(topology, Topology):
        mask = topology.coupling_mask.numpy().astype(np.uint8)
        return f"mask:{hashlib.sha1(mask.tobytes() + str(mask.shape).encode()).hexdigest()[:16]}"
    return f"{getattr(topology, '__module__', '?')}.{getattr(topology, '__qualname__', topology)}"
