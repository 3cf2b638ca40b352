"""Recording, drawing and animating agents (torch_ising.agents.rollout)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.model.params import IsingParams
from torch_ising.lattice.reference import ReferenceCorrelations
from torch_ising.agents.rollout import render_frames, rollout, save_animation

REF = ReferenceCorrelations.from_array(np.linspace(0.46, 0.72, 101))


def _agents(env: str, n_hidden: int = 3, n_agents: int = 5) -> EmbodiedAgents:
    gen = torch.Generator().manual_seed(17)
    agents = EmbodiedAgents.new(env, n_hidden, n_agents, gen, reference=REF)
    agents.params = IsingParams.random(n_agents, agents.topology, gen, coupling_scale=2.0)
    return agents


@pytest.mark.parametrize("env, dim", [("mountain-car", 2), ("acrobot", 4)])
def test_rollout_records_shapes_and_heights(env, dim):
    agents = _agents(env)
    r = rollout(agents, 13, generator=torch.Generator().manual_seed(1), record_every=2)
    assert r.env_states.shape == (6, 5, dim) and r.positions is r.env_states
    assert r.heights.shape == (6, 5) and r.unit_states.shape == (6, 5, 9)
    assert r.sweeps.tolist() == [2, 4, 6, 8, 10, 12]
    assert torch.equal(r.heights[3], agents.embodiment.height(r.env_states[3]))
    assert bool(((r.unit_states == 1) | (r.unit_states == -1)).all())
    # The body moves (a frozen environment would be a wiring bug).
    assert float((r.env_states[-1] - r.env_states[0]).abs().max()) > 0


def test_recording_interval_does_not_change_the_trajectory():
    agents = _agents("mountain-car")
    every1 = rollout(agents, 12, generator=torch.Generator().manual_seed(4))
    every3 = rollout(agents, 12, generator=torch.Generator().manual_seed(4), record_every=3)
    assert torch.equal(every1.env_states[2::3], every3.env_states)
    assert torch.equal(every1.unit_states[2::3], every3.unit_states)
    again = rollout(agents, 12, generator=torch.Generator().manual_seed(4))
    assert torch.equal(every1.env_states, again.env_states)


def test_rollout_starts_from_given_states():
    agents = _agents("mountain-car", n_agents=2)
    start = torch.tensor([[-0.3, 0.01], [0.2, -0.02]], dtype=torch.float64)
    r = rollout(agents, 1, generator=torch.Generator().manual_seed(0), env_state=start)
    # One sweep is one env step: x moves by roughly v, never by more than the max speed.
    assert float((r.env_states[0, :, 0] - start[:, 0]).abs().max()) <= 0.045 + 1e-12
    with pytest.raises(ValueError, match="n_sweeps"):
        rollout(agents, 0)


@pytest.mark.parametrize("env", ["mountain-car", "acrobot"])
def test_frames_and_gif(tmp_path, env):
    r = rollout(_agents(env), 40, generator=torch.Generator().manual_seed(2), record_every=10)
    frames = render_frames(r, agent_index=1, every=2)
    assert len(frames) == 2
    assert all(f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3 for f in frames)
    assert not np.array_equal(frames[0], frames[1])      # the body moved between frames
    small = render_frames(r, agent_index=1, every=3, width=120, height=90)
    assert small[0].shape == (90, 120, 3)
    path = save_animation(frames, tmp_path / "agent.gif", fps=5)
    from PIL import Image
    with Image.open(path) as gif:
        assert gif.n_frames == 2 and gif.size == (frames[0].shape[1], frames[0].shape[0])
    with pytest.raises(ValueError, match="agent_index"):
        render_frames(r, agent_index=5)
