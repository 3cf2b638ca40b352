"""learn-networks and train as shards: the same files in this process and on Dask workers,
and a client killed mid-run continues from its cached shards (issue 18)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from torch_ising.cli import main
from torch_ising._utils.io import load_npz

pytest.importorskip("distributed")


@pytest.fixture
def reference(tmp_path) -> Path:
    path = tmp_path / "pc.npy"
    np.save(path, np.linspace(0.45, 0.7, 97))
    return path


def _learn(out: Path, reference: Path, *extra: str) -> list[str]:
    return ["learn-networks", "--sizes", "3", "4", "--networks", "3", "--per-shard", "2",
            "--steps", "4", "--sweeps-per-unit", "10", "--seed", "4", "--quiet", "--backend",
            "torch", "--reference", str(reference), "--out", str(out), *extra]


def _files(folder: Path, pattern: str) -> dict[str, dict[str, np.ndarray]]:
    return {p.name: load_npz(p) for p in sorted(folder.glob(pattern))}


def _assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b) and a
    for name in a:
        assert sorted(a[name]) == sorted(b[name]), name
        for key in a[name]:
            np.testing.assert_array_equal(a[name][key], b[name][key], err_msg=f"{name}:{key}")


def _record_shards(monkeypatch, module, name: str, key: str) -> list:
    """Wrap ``module.name`` (a shard function) so each call appends its ``key`` argument to the
    returned list: which shards ran in this process."""
    ran: list = []
    real = getattr(module, name)

    def counted(**kw):
        ran.append(kw[key])
        return real(**kw)

    monkeypatch.setattr(module, name, counted)
    return ran


def _client_dies_after(monkeypatch, cached: int):
    """Make the client raise KeyboardInterrupt (as Ctrl-C) once ``cached`` shards are cached;
    returns the function that makes it live again."""
    from torch_ising.runs.shards import ShardCache

    real_save, saved = ShardCache.save, []

    def dying_save(self, shard, result):
        if len(saved) == cached:
            raise KeyboardInterrupt
        saved.append(shard.key)
        return real_save(self, shard, result)

    monkeypatch.setattr(ShardCache, "save", dying_save)
    return lambda: monkeypatch.setattr(ShardCache, "save", real_save)


def test_learn_networks_in_process_equals_two_workers(tmp_path, reference):
    here, there = tmp_path / "here", tmp_path / "there"
    assert main(_learn(here, reference)) == 0
    assert main(_learn(there, reference, "--workers", "2")) == 0
    a, b = _files(here, "n*-net*.npz"), _files(there, "n*-net*.npz")
    assert sorted(a) == [f"n0{n}-net{k}.npz" for n in (3, 4) for k in range(3)]
    _assert_same(a, b)
    assert not (here / "shards").exists() and not (there / "shards").exists()
    # the shards have their own seeds: networks of one shard differ, and so do shards
    assert not np.array_equal(a["n03-net0.npz"]["J"], a["n03-net1.npz"]["J"])
    assert not np.array_equal(a["n03-net0.npz"]["J"], a["n03-net2.npz"]["J"])


def test_learn_networks_killed_client_continues_from_cached_shards(tmp_path, reference,
                                                                   monkeypatch):
    from torch_ising.experiments import isolated_learning

    full, cut = tmp_path / "full", tmp_path / "cut"
    assert main(_learn(full, reference)) == 0
    live = _client_dies_after(monkeypatch, 1)
    assert main(_learn(cut, reference, "--workers", "2")) == 130
    live()
    assert len(list((cut / "shards" / "learn-networks").glob("*.npz"))) == 1
    ran = _record_shards(monkeypatch, isolated_learning, "learn_shard", "n_units")
    assert main(_learn(cut, reference)) == 0                 # in this process now
    assert len(ran) == 3                                    # 4 shards, one was cached
    _assert_same(_files(full, "n*-net*.npz"), _files(cut, "n*-net*.npz"))


def _train(out: Path, reference: Path, *extra: str) -> list[str]:
    return ["train", "--env", "acrobot", "--hidden", "1", "2", "--agents", "3",
            "--per-shard", "2", "--trials", "3", "--sweeps", "11", "--reset-every", "2",
            "--seed", "5", "--backend", "torch", "--quiet", "--reference", str(reference),
            "--out", str(out), *extra]


def _agents(folder: Path) -> dict[str, dict[str, np.ndarray]]:
    from torch_ising._utils.io import settings_of

    out = {}
    for name, data in _files(folder, "nh*-agent*.npz").items():
        settings = settings_of(data)
        settings.pop("wall_time_s")                      # the one thing that may differ
        data["settings_json"] = np.array(repr(sorted(settings.items())))
        out[name] = data
    return out


def test_train_in_process_equals_two_workers(tmp_path, reference):
    here, there = tmp_path / "here", tmp_path / "there"
    assert main(_train(here, reference)) == 0
    assert main(_train(there, reference, "--workers", "2")) == 0
    a, b = _agents(here), _agents(there)
    assert sorted(a) == [f"nh0{nh}-agent{k}.npz" for nh in (1, 2) for k in range(3)]
    _assert_same(a, b)
    assert not (here / "shards").exists() and not (there / "shards").exists()
    assert (here / "checkpoints" / "nh02-a0-1" / "nh02.npz").is_file()


def test_train_one_shard_per_size_keeps_the_numbers_of_earlier_versions(tmp_path, reference):
    # --per-shard >= --agents: the run in this process is the unsharded one, and workers
    # draw the same numbers (each size seeded size_seed(seed, N) as before)
    here, there = tmp_path / "here", tmp_path / "there"
    args = [a for a in _train(here, reference)]
    args[args.index("--per-shard") + 1] = "3"
    assert main(args) == 0
    assert (here / "checkpoints" / "nh02.npz").is_file()
    args[args.index("--out") + 1] = str(there)
    assert main(args + ["--workers", "2"]) == 0
    _assert_same(_agents(here), _agents(there))


def test_train_killed_client_resumes_from_cached_shards(tmp_path, reference, monkeypatch):
    from torch_ising.experiments import agent_training

    full, cut = tmp_path / "full", tmp_path / "cut"
    assert main(_train(full, reference)) == 0
    live = _client_dies_after(monkeypatch, 2)
    assert main(_train(cut, reference, "--workers", "2")) == 130
    live()
    assert len(list((cut / "shards" / "train-acrobot").glob("*.npz"))) == 2
    assert main(_train(cut, reference)) == 2                 # without --resume: refused
    ran = _record_shards(monkeypatch, agent_training, "train_shard", "n_hidden")
    assert main(_train(cut, reference, "--resume")) == 0     # in this process now
    assert len(ran) == 2                                    # 4 shards, 2 were cached
    _assert_same(_agents(full), _agents(cut))


def test_workers_refuse_a_run_they_cannot_rebuild(tmp_path):
    """Workers rebuild a training run from its settings: a custom learning rule (not in the
    settings but by name) must train in this process, refused before anything is written."""
    import torch

    from torch_ising.experiments.agent_training import train_agents
    from torch_ising.learning.rules import MomentMatching
    from torch_ising.agents.training_config import TrainingConfig

    rule = MomentMatching(torch.zeros(7, dtype=torch.float64),
                          torch.zeros(7, 7, dtype=torch.float64))
    cfg = TrainingConfig("mountain-car", (1,), n_agents=2, trials=1, sweeps=5, rule=rule)
    with pytest.raises(ValueError, match="default controller and learning rule"):
        train_agents(cfg, tmp_path / "out", workers=2)
    assert not (tmp_path / "out").exists()
