"""Checkpoint files (torch_ising.runs.checkpoints): round trip, refusals naming the file, settings
comparison, generator state."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torch_ising.runs.checkpoints import (
    GENERATOR_KEY,
    Checkpoint,
    CheckpointKind,
    check_same_settings,
    differing_settings,
    generator_array,
    load_checkpoint,
    restore_generator,
    save_checkpoint,
)
from torch_ising._utils.io import FileFormatError, load_npz, save_npz_atomic, settings_of

KIND = CheckpointKind("format", "test checkpoint v1", "a test checkpoint")
OTHER = CheckpointKind("format", "other checkpoint v1", "another checkpoint")
SETTINGS = {"seed": 3, "steps": 7, "label": "x", "every": 5}


def _arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(11)
    return {"h": rng.normal(size=(3, 5)), "J": rng.normal(size=(3, 5, 5)),
            "step": np.int64(13), "counts": np.arange(7, dtype=np.int32)}


def _saved(tmp_path, **kw):
    path = tmp_path / "ckpt.npz"
    save_checkpoint(path, _arrays(), kind=KIND, settings=SETTINGS, **kw)
    return path


def test_round_trip_keeps_every_array_bit_for_bit_and_the_settings(tmp_path):
    path = _saved(tmp_path)
    ckpt = load_checkpoint(path, kind=KIND, required=("h", "J", "step"),
                           shapes={"h": (3, 5), "J": (3, 5, 5)})
    assert isinstance(ckpt, Checkpoint) and ckpt.path == path
    assert sorted(ckpt.arrays) == sorted(_arrays())          # settings_json not among them
    for key, value in _arrays().items():
        assert ckpt.arrays[key].dtype == value.dtype
        assert ckpt.arrays[key].tobytes() == np.asarray(value).tobytes(), key
    assert ckpt.settings == SETTINGS                          # the tag taken out
    assert ckpt.integer("step") == 13
    # The file keeps the caller's layout: settings_json with the tag under the caller's key.
    assert settings_of(load_npz(path)) == {**SETTINGS, "format": "test checkpoint v1"}


def test_tensors_are_saved_from_any_device_as_plain_arrays(tmp_path):
    path = tmp_path / "t.npz"
    save_checkpoint(path, {"x": torch.arange(11, dtype=torch.float32)}, kind=KIND, settings={})
    assert load_checkpoint(path, kind=KIND).arrays["x"].dtype == np.float32


def test_the_tag_key_may_not_be_a_setting(tmp_path):
    with pytest.raises(ValueError, match="'format'"):
        save_checkpoint(tmp_path / "x.npz", {}, kind=KIND, settings={"format": "mine"})
    assert not (tmp_path / "x.npz").exists()


def test_foreign_kind_is_refused_naming_the_file_and_what_it_is(tmp_path):
    path = _saved(tmp_path)
    with pytest.raises(FileFormatError, match="not another checkpoint") as info:
        load_checkpoint(path, kind=OTHER)
    assert str(path) in str(info.value) and "'test checkpoint v1'" in str(info.value)
    untagged = tmp_path / "plain.npz"
    save_npz_atomic(untagged, {"h": np.zeros(3)}, settings={"seed": 1})
    with pytest.raises(FileFormatError, match="no 'format' recorded"):
        load_checkpoint(untagged, kind=KIND)
    listed = tmp_path / "list.npz"
    np.savez(listed, settings_json=np.asarray("[1, 2]"))
    with pytest.raises(FileFormatError, match="not a JSON object"):
        load_checkpoint(listed, kind=KIND)


@pytest.mark.parametrize("content, message", [
    (b"garbage, not an npz", "not a readable"),
    (None, "no such file"),
])
def test_corrupt_or_missing_file_is_a_file_format_error(tmp_path, content, message):
    path = tmp_path / "bad.npz"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(FileFormatError, match=message) as info:
        load_checkpoint(path, kind=KIND)
    assert str(path) in str(info.value)


def test_bad_settings_json_names_the_file(tmp_path):
    path = tmp_path / "bad-json.npz"
    np.savez(path, h=np.zeros(3), settings_json=np.asarray("{not json"))
    with pytest.raises(FileFormatError, match="not valid JSON") as info:
        load_checkpoint(path, kind=KIND)
    assert str(info.value).startswith(str(path))


def test_missing_key_is_refused(tmp_path):
    path = _saved(tmp_path)
    with pytest.raises(FileFormatError, match=r"missing array\(s\) \['state'\]") as info:
        load_checkpoint(path, kind=KIND, required=("h", "state"))
    assert str(path) in str(info.value)


def test_wrong_shape_is_refused_and_absent_optional_arrays_are_skipped(tmp_path):
    path = _saved(tmp_path)
    with pytest.raises(FileFormatError, match=r"J has shape \(3, 5, 5\), expected \(3, 7, 7\)"):
        load_checkpoint(path, kind=KIND, shapes={"h": (3, 5), "J": (3, 7, 7)})
    ckpt = load_checkpoint(path, kind=KIND, shapes={"means": (3, 5)})  # absent: not checked
    with pytest.raises(FileFormatError, match=r"expected \(2, 5\) for acrobot$") as info:
        ckpt.check_shapes({"h": (2, 5)}, context="for acrobot")
    assert str(path) in str(info.value)


def test_complex_arrays_are_refused(tmp_path):
    path = tmp_path / "c.npz"
    save_npz_atomic(path, {"h": np.zeros(5, complex)}, settings={"format": KIND.value})
    with pytest.raises(FileFormatError, match="h must hold real numbers"):
        load_checkpoint(path, kind=KIND)


@pytest.mark.parametrize("value", [np.float64(13), np.arange(3)])
def test_counters_must_be_integer_scalars(tmp_path, value):
    path = tmp_path / "n.npz"
    save_checkpoint(path, {"step": value}, kind=KIND, settings={})
    with pytest.raises(FileFormatError, match="step must be an integer scalar"):
        load_checkpoint(path, kind=KIND).integer("step")


def test_differing_settings_message_lists_each_key(tmp_path):
    now = {**SETTINGS, "seed": 5, "steps": 11, "added": True}
    with pytest.raises(ValueError) as info:
        check_same_settings(tmp_path / "c.npz", {**SETTINGS, "dropped": 2}, now)
    msg = str(info.value)
    assert msg.startswith(f"{tmp_path / 'c.npz'} was written with other settings (")
    for said in ("seed: checkpoint 3 vs now 5", "steps: checkpoint 7 vs now 11",
                 "added: checkpoint (not recorded) vs now True",
                 "dropped: checkpoint 2 vs now (not recorded)"):
        assert said in msg, msg
    assert "label" not in msg and "every" not in msg
    assert differing_settings({**SETTINGS, "dropped": 2}, now) == ["seed", "steps", "added",
                                                                   "dropped"]


def test_free_keys_may_differ_and_the_wording_is_the_callers(tmp_path):
    check_same_settings("f.npz", {**SETTINGS, "every": 2}, SETTINGS, free=("every",))
    check_same_settings("f.npz", SETTINGS, {**SETTINGS, "every": 2, "new": 1},
                        free={"every", "new"})
    with pytest.raises(ValueError, match=r"^f\.npz comes from another run \(seed: file 3 vs "
                                         r"now 4\); start over$"):
        check_same_settings("f.npz", SETTINGS, {**SETTINGS, "seed": 4, "every": 1},
                            free=("every",), stored_as="file",
                            problem="comes from another run", fix="start over")


def test_a_recorded_null_differs_from_a_missing_setting():
    assert differing_settings({"a": None}, {}) == ["a"]
    assert differing_settings({"a": None}, {"a": None}) == []


def test_generator_restore_gives_the_identical_next_draws(tmp_path):
    gen = torch.Generator().manual_seed(17)
    torch.rand(29, generator=gen)                 # somewhere in the middle of a stream
    path = _saved(tmp_path, generator=gen)
    expected = torch.rand(31, generator=gen)
    ckpt = load_checkpoint(path, kind=KIND, required=(GENERATOR_KEY,))
    assert ckpt.arrays[GENERATOR_KEY].dtype == np.uint8 and ckpt.arrays[GENERATOR_KEY].ndim == 1
    restored = ckpt.generator("cpu")
    assert torch.equal(torch.rand(31, generator=restored), expected)
    again = restore_generator(path, generator_array(restored), None)  # device None: CPU
    assert torch.equal(torch.rand(3, generator=again), torch.rand(3, generator=restored))


@pytest.mark.parametrize("change, message", [
    (lambda a: a.astype(np.int64), r"1-D uint8 array .* got int64"),
    (lambda a: a.reshape(1, -1), r"1-D uint8 array .* shape \(1, "),
    (lambda a: a[:101], "cannot be restored on cpu"),
])
def test_corrupt_generator_array_is_refused_naming_the_file(tmp_path, change, message):
    state = generator_array(torch.Generator().manual_seed(2))
    with pytest.raises(FileFormatError, match=message) as info:
        restore_generator(tmp_path / "g.npz", change(state), "cpu")
    assert str(info.value).startswith(str(tmp_path / "g.npz"))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_a_cpu_state_cannot_be_restored_on_cuda(tmp_path):
    state = generator_array(torch.Generator().manual_seed(2))
    with pytest.raises(FileFormatError, match="cannot be restored on cuda"):
        restore_generator(tmp_path / "g.npz", state, "cuda")
