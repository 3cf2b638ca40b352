"""Shard functions by registered id (torch_ising.runs.shards.shard_function): the id, never the
function's import path, is what a shard records and digests, so moving a function keeps
finished shards valid; every built-in id resolves; unknown or taken ids are clear errors."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from torch_ising.runs import shards as shards_mod
from torch_ising.runs.shards import (
    Shard,
    resolve_shard_function,
    run_shard,
    shard_function,
    shard_functions,
)

BUILT_IN = {
    "train-agents": ("torch_ising.experiments.agent_training", "train_shard"),
    "learn-networks": ("torch_ising.experiments.isolated_learning", "learn_shard"),
    "heat-capacity": ("torch_ising.experiments.heat_capacity", "heat_capacity_shard"),
    "beta-sweep": ("torch_ising.reproduction.sharded", "sweep_shard"),
    "zipf-counts": ("torch_ising.reproduction.sharded", "zipf_shard"),
    "draws": ("torch_ising.runs.shards", "draw_shard"),
}


@pytest.fixture()
def clean_functions(monkeypatch):
    monkeypatch.setattr(shards_mod, "_FUNCTIONS", dict(shards_mod._FUNCTIONS))


@pytest.mark.parametrize("shard_id", sorted(BUILT_IN))
def test_every_built_in_id_resolves_to_its_function(shard_id):
    import importlib

    module, name = BUILT_IN[shard_id]
    fn = getattr(importlib.import_module(module), name)
    assert resolve_shard_function(shard_id) is fn
    assert shard_functions()[shard_id] == f"{module}:{name}"


def test_the_digest_hashes_the_id_not_the_import_path():
    import torch_ising.experiments.agent_training  # noqa: F401  (registers "train-agents")

    shard = Shard("train-acrobot", "nh02-a0-1", 7, "train-agents",
                  {"n_hidden": 2, "count": 2, "training": {"env": "acrobot"},
                   "reference": np.linspace(0.4, 0.7, 5)})
    hashed = b"".join(shard.digest_parts())
    for path in (b"torch_ising", b"agent_training", b"train_shard", b":"):
        assert path not in hashed.split(b"\n", 1)[0]  # the function's line: the id only
    assert b"torch_ising" not in hashed and b"train_shard" not in hashed
    assert hashed.startswith(b"train-agents\n7\n")
    assert shard.digest == hashlib.sha256(hashed).hexdigest()


def test_the_digest_is_pinned():
    # A fixed shard's digest, written out: a change in what the digest covers (a module path
    # creeping back in, another encoding) fails here instead of invalidating users' caches.
    shard = Shard("test-stage", "k0", 12345, "draws", {"n": 5, "delay": 0.0})
    expected = hashlib.sha256(b"draws\n12345\n\ndelay=" + json.dumps(0.0).encode()
                              + b"\nn=" + json.dumps(5).encode()).hexdigest()
    assert shard.digest == expected == \
        "f0873d6edbe9b1e7be3342dff8fc45e6374bc20bff5c4871b6fbf694d12bd86a"


def test_moving_a_function_keeps_the_digest_and_the_resolution(monkeypatch):
    from torch_ising.experiments import agent_training

    shard = Shard("train-acrobot", "nh01-a0-0", 3, "train-agents", {"count": 1})
    before = shard.digest
    fn = agent_training.train_shard
    # as if the function had moved to another module under another name
    monkeypatch.setattr(fn, "__module__", "torch_ising.somewhere.else_entirely")
    monkeypatch.setattr(fn, "__qualname__", "renamed_train_shard")
    moved = Shard("train-acrobot", "nh01-a0-0", 3, "train-agents", {"count": 1})
    assert moved.digest == before == shard.digest
    assert resolve_shard_function("train-agents") is fn
    assert shard_functions()["train-agents"] == \
        "torch_ising.somewhere.else_entirely:renamed_train_shard"


def test_unknown_ids_and_import_paths_are_refused():
    with pytest.raises(ValueError, match=r"unknown shard function 'no-such-fn'; registered: "
                                         r"\[.*'draws'.*\].*@shard_function\('no-such-fn'\)"):
        Shard("s", "k", 0, "no-such-fn")
    with pytest.raises(ValueError, match="unknown shard function 'no-such-fn'"):
        resolve_shard_function("no-such-fn")
    with pytest.raises(ValueError, match="give the id of a registered shard function .*not an "
                                         "import path"):
        Shard("s", "k", 0, "torch_ising.experiments.agent_training:train_shard")


def test_registration_refuses_bad_and_taken_ids(clean_functions):
    with pytest.raises(ValueError, match="use lower case words joined by '-'"):
        shard_function("Train_Agents")
    with pytest.raises(ValueError, match="already registered to torch_ising.runs.shards:"
                                         "draw_shard"):
        @shard_function("draws")
        def another(*, seed):
            return {}

    @shard_function("test-constant")
    def constant(*, seed, value):
        return {"value": np.full(2, value), "seed": np.int64(seed)}

    assert shard_function("test-constant")(constant) is constant  # itself again: fine
    out = run_shard(Shard("s", "k", 9, "test-constant", {"value": 1.5}))
    np.testing.assert_array_equal(out["value"], [1.5, 1.5])
    assert int(out["seed"]) == 9
