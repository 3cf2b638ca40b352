"""gymnasium ids of the registered bodies; [`register_envs`][] runs when ``envs`` is imported.

Each [`EnvSpec`][torch_ising.envs.registry.EnvSpec] lists its ids (``gym_ids``). The built-ins:

==================================  ==========================  =================
id                                  preset                      max_episode_steps
==================================  ==========================  =================
``torch_ising/MountainCarPaper-v0``     ``mountain_car_paper``      50_000
``torch_ising/MountainCarClassic-v0``   ``mountain_car_classic``    200 (as gymnasium)
``torch_ising/AcrobotPaper-v0``         ``acrobot_paper``           50_000
``torch_ising/AcrobotClassic-v0``       ``acrobot_classic``         500 (as Acrobot-v1)
==================================  ==========================  =================

The paper's presets never terminate; they truncate after 50_000 steps because the experiments
reset the environment every 5 * 10^4 sweeps, one env step per sweep
([protocol: embodied agents][embodied-agents]).
"""

from __future__ import annotations

import gymnasium

from torch_ising.envs.registry import RegistryView, registered_specs

__all__ = ["ENV_IDS", "PAPER_EPISODE_STEPS", "register_envs"]

PAPER_EPISODE_STEPS = 50_000

#: gymnasium id -> (preset name, max_episode_steps), from every registered spec's ``gym_ids``
ENV_IDS = RegistryView(lambda: _ids(registered_specs()), "ENV_IDS")


def _ids(specs) -> dict[str, tuple[str, int]]:
    return {gym_id: (f"{s.snake_name}_{p}", steps) for s in specs
            for p, (gym_id, steps) in s.gym_ids.items()}


def register_envs(*, entry_points: bool = True) -> list[str]:
    """Register every id in ``ENV_IDS`` not yet registered (safe to call twice); returns the
    ids registered by this call. ``entry_points=False`` (what importing ``torch_ising.envs``
    does, so that the import loads no other package): only the bodies registered so far;
    call it again to add the gymnasium ids of installed entry points' bodies."""
    added = []
    for env_id, (preset_name, max_steps) in _ids(registered_specs(
            entry_points=entry_points)).items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="torch_ising.envs.gym_adapters:TorchEnv",
            vector_entry_point="torch_ising.envs.gym_adapters:TorchVectorEnv",
            max_episode_steps=max_steps,
            kwargs={"env": preset_name},
        )
        added.append(env_id)
    return added
