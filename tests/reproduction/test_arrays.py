"""torch_ising.reproduction.arrays: the arrays a run keeps, its preset read back, provenance."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest

from torch_ising._utils.io import save_npz_atomic
from torch_ising._utils.validation import InputError
from torch_ising.reproduction.arrays import (SCHEMA_VERSION, arrays_folder, git_commit,
                                             load_arrays, preset_from_dict, provenance,
                                             read_report_inputs, save_arrays,
                                             write_report_inputs)
from torch_ising.reproduction.presets import PRESETS


def test_arrays_round_trip_with_nested_keys_and_refuse_another_schema(tmp_path):
    arrays = {"curves/ours/acrobot/2/betas": np.geomspace(0.1, 10, 5),
              "zipf/ours/acrobot/2/0/rank": np.arange(1, 4)}
    path = save_arrays(tmp_path / "a.npz", arrays, {"labels": ["x", "y"]})
    back, meta = load_arrays(path)
    assert set(back) == set(arrays) and meta == {"labels": ["x", "y"]}
    key = "zipf/ours/acrobot/2/0/rank"
    assert np.array_equal(back[key], arrays[key])
    save_npz_atomic(tmp_path / "old.npz", arrays, {"schema_version": SCHEMA_VERSION - 1})
    with pytest.raises(InputError, match="schema"):
        load_arrays(tmp_path / "old.npz")


def test_presets_read_back_from_json_equal_the_originals():
    for p in PRESETS.values():
        assert preset_from_dict(json.loads(json.dumps(asdict(p)))) == p
    with pytest.raises(InputError, match="unknown fields"):
        preset_from_dict({**asdict(PRESETS["smoke"]), "colour": 1})


def test_report_inputs_are_found_from_the_run_or_the_arrays_folder(tmp_path):
    inputs = {"preset": asdict(PRESETS["smoke"]), "whos": ["ours"], "stages": {"b": 1, "a": 2},
              "stage_seconds": {"b": 1.0, "a": 2.0}}
    write_report_inputs(tmp_path, inputs)
    assert arrays_folder(tmp_path) == arrays_folder(tmp_path / "arrays") == tmp_path / "arrays"
    back = read_report_inputs(tmp_path / "arrays")
    assert list(back["stage_seconds"]) == ["b", "a"]  # the running order is kept
    assert back["schema_version"] == SCHEMA_VERSION
    (tmp_path / "nothing-here").mkdir()
    with pytest.raises(InputError, match="no report-inputs.json"):
        arrays_folder(tmp_path / "nothing-here")


def test_provenance_names_no_absolute_path(tmp_path):
    ref = tmp_path / "shared" / "reference-data"
    ref.mkdir(parents=True)
    run = tmp_path / "runs" / "r1"
    run.mkdir(parents=True)
    prov = provenance(PRESETS["smoke"], ref, run)
    assert prov["reference_data"] == "../../shared/reference-data"
    assert prov["preset"] == "smoke" and prov["seed"] == 0
    assert provenance(PRESETS["smoke"], None, run)["reference_data"] is None
    assert git_commit(tmp_path) is None  # not a git checkout
