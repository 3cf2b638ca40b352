import numpy as np
import pytest

from torch_ising.io import FileFormatError, load_npz, save_npz_atomic, settings_of


def test_round_trip_with_settings(tmp_path):
    path = save_npz_atomic(tmp_path / "sub" / "a.npz", {"x": np.arange(5), "names": np.array(["a", "b"])},
                           settings={"seed": 3, "sizes": [4, 8]})
    data = load_npz(path, required=("x",))
    assert data["x"].tolist() == [0, 1, 2, 3, 4]
    assert settings_of(data) == {"seed": 3, "sizes": [4, 8]}
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]  # no temporary left behind


def test_refuses_object_arrays_and_reports_corrupt_files(tmp_path):
    with pytest.raises(TypeError, match="object"):
        save_npz_atomic(tmp_path / "b.npz", {"x": np.array([{}], dtype=object)})
    assert not (tmp_path / "b.npz").exists()
    bad = tmp_path / "c.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(FileFormatError, match="not a readable"):
        load_npz(bad)
    with pytest.raises(FileFormatError, match="no such file"):
        load_npz(tmp_path / "missing.npz")
    save_npz_atomic(tmp_path / "d.npz", {"x": np.zeros(2)})
    with pytest.raises(FileFormatError, match="missing array"):
        load_npz(tmp_path / "d.npz", required=("h", "J"))


def test_pickled_content_is_never_loaded(tmp_path):
    path = tmp_path / "p.npz"
    np.savez(path, x=np.array([{"a": 1}], dtype=object))
    with pytest.raises(FileFormatError):
        load_npz(path)


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    from torch_ising.io import atomic_write, write_text_atomic
    path = write_text_atomic(tmp_path / "r.md", "old")
    with pytest.raises(RuntimeError):
        with atomic_write(path, "w") as fh:
            fh.write("half of the new")
            raise RuntimeError("interrupted")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.md"]
