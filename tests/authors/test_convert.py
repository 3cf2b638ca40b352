"""``torch-ising authors-data``: a fake tree of the paper's public repository (synthetic arrays,
tiny sizes) converted into the reference-data layout and read back through the loaders."""

from __future__ import annotations

import pickle
import re
import tarfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_ising.agents.embodied import EmbodiedAgents
from torch_ising.authors.networks import (
    authors_lattice_runs,
    load_authors_npz,
    reference_data_dir,
)
from torch_ising.authors.convert import convert_authors_repository
from torch_ising.authors.archive import AuthorsDataError
from torch_ising.cli import main
from torch_ising._utils.io import TEMP_TAG
from torch_ising.model.topology import embodied

HIDDEN = (1, 2)          # N_h of the fake agents (N = N_h + 6)
AGENTS = (0, 1)          # their indices K
NETWORKS = (4, 5)        # sizes N of the fake isolated networks
SITES = 16               # a 4x4 lattice: 120 correlation values instead of 79,800
ENV_FOLDERS = {"mountain-car": "Mountain-Car", "acrobot": "Acrobot"}


def agent_name(n_hidden: int, k: int) -> str:
    return (f"network-size_{n_hidden + 6}-sensors_4-motors_2-T_5000-Iterations_1000-"
            f"ind_{k}.npz")


def network_name(n: int, k: int) -> str:
    return f"mode_MonteCarlo-size_{n}-ind_{k}.npz"


def fake_agent(n_hidden: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Arrays with the structure of the authors' agent files (random values)."""
    n = n_hidden + 6
    allowed = embodied(n_hidden).coupling_mask.numpy()
    J = np.triu(rng.normal(size=(n, n)), 1) * allowed
    h = rng.normal(size=n)
    h[:4] = 0.0
    cint = -np.sort(-rng.uniform(-0.1, 0.8, size=(n, n - 1)), axis=1)
    return {"J": J, "h": h, "m1": np.zeros(n), "Cint": cint}


def fake_network(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {"h": rng.normal(size=n), "J": np.triu(rng.normal(size=(n, n)), 1)}


class Unpicklable:
    """Unpickling this writes a marker file, so a test can see whether anything unpickled."""

    marker: Path | None = None

    def __reduce__(self):
        return (Path.touch, (Unpicklable.marker,))


def build_repo(root: Path, seed: int = 0) -> dict:
    """A small tree of the repository's layout; returns the arrays it holds."""
    rng = np.random.default_rng(seed)
    truth: dict = {"agents": {}, "networks": {}}
    for env, folder in ENV_FOLDERS.items():
        files = root / folder / "files"
        files.mkdir(parents=True)
        for nh in HIDDEN:
            for k in AGENTS:
                arrays = fake_agent(nh, rng)
                np.savez(files / agent_name(nh, k), **arrays)
                truth["agents"][env, nh, k] = arrays
        # Another experiment of theirs (6 sensors): skipped and reported, not converted.
        np.savez(files / agent_name(1, 0).replace("sensors_4", "sensors_6"),
                 **fake_agent(1, rng))
    (root / "Network" / "files").mkdir(parents=True)
    for n in NETWORKS:
        for k in AGENTS:
            arrays = fake_network(n, rng)
            np.savez(root / "Network" / "files" / network_name(n, k), **arrays)
            truth["networks"][n, k] = arrays
    run_a = rng.uniform(-0.2, 0.9, size=SITES * (SITES - 1) // 2)
    run_b = rng.uniform(-0.2, 0.9, size=run_a.size)
    for folder, values in (("Network", run_a), ("Acrobot", run_a), ("Mountain-Car", run_b)):
        np.save(root / folder / f"correlations-ising2D-size{SITES}.npy", values)
    truth["run-a"], truth["run-b"] = run_a, run_b
    # The repository's pickled parameters file, and unrelated files.
    np.savez(root / "Network" / "parameters.npz",
             settings=np.array([{"beta": 1.0}], dtype=object))
    (root / "README.md").write_text("the authors' code\n")
    (root / "Network" / "learn.py").write_text("print('hello')\n")
    (root / ".git").mkdir()
    (root / ".git" / "HEAD").write_text("ref: refs/heads/master\n")
    return truth


def make_zip(folder: Path, archive: Path) -> Path:
    # GitHub's downloads wrap the repository in one top folder.
    with zipfile.ZipFile(archive, "w") as zf:
        for p in sorted(folder.rglob("*")):
            zf.write(p, "repo-master/" + p.relative_to(folder).as_posix())
    return archive


def make_tar(folder: Path, archive: Path) -> Path:
    with tarfile.open(archive, "w:gz") as tf:
        tf.add(folder, arcname="repo-master")
    return archive


@pytest.fixture
def repo(tmp_path) -> tuple[Path, dict]:
    root = tmp_path / "repo"
    return root, build_repo(root)


def layout_arrays(out: Path) -> dict[str, dict[str, np.ndarray]]:
    """Every data file of a converted folder: relative path -> {key: array}."""
    found = {}
    for p in sorted(out.rglob("*.np[yz]")):
        rel = p.relative_to(out).as_posix()
        if p.suffix == ".npy":
            found[rel] = {"": np.load(p, allow_pickle=False)}
        else:
            with np.load(p, allow_pickle=False) as d:
                found[rel] = {k: d[k] for k in d.files}
    return found


# ----- good trees ---------------------------------------------------------------------------
def test_folder_converts_into_the_layout_the_loaders_read(repo, tmp_path, monkeypatch):
    src, truth = repo
    out = tmp_path / "ref"
    summary = convert_authors_repository(src, out)
    assert summary.counts == {"lattice-correlations": 2, "isolated-networks": 4,
                              "mountain-car": 4, "acrobot": 4}
    assert summary.written == 15 and summary.unchanged == 0      # 14 data files + README
    assert summary.lattice == {"run-a": f"Network/correlations-ising2D-size{SITES}.npy",
                               "run-b": f"Mountain-Car/correlations-ising2D-size{SITES}.npy"}
    assert any("identical" in n and "Acrobot" in n for n in summary.notes)
    skipped = dict(summary.skipped)
    assert "pickle" in skipped["Network/parameters.npz"]
    assert "other settings" in skipped["Mountain-Car/files/" + agent_name(1, 0).replace(
        "sensors_4", "sensors_6")]
    assert summary.other_files == 2          # README.md, learn.py; .git is not looked at
    # The same names, keys, key order and dtypes as the shared reference-data folder.
    arrays = layout_arrays(out)
    assert sorted(arrays) == sorted(
        ["lattice-correlations/run-a.npy", "lattice-correlations/run-b.npy"]
        + [f"isolated-networks/n{n:02d}-net{k}.npz" for n in NETWORKS for k in AGENTS]
        + [f"{env}/nh{nh:02d}-agent{k}.npz" for env in ENV_FOLDERS for nh in HIDDEN
           for k in AGENTS])
    assert list(arrays["acrobot/nh02-agent1.npz"]) == ["h", "J", "m_target", "c_reference"]
    assert list(arrays["isolated-networks/n05-net0.npz"]) == ["h", "J"]
    assert all(a.dtype == np.float64 for f in arrays.values() for a in f.values())
    assert (out / "README.md").is_file()

    for env in ENV_FOLDERS:
        for nh in HIDDEN:
            agents = EmbodiedAgents.from_authors(out, env, n_hidden=nh)
            assert agents.names == [f"nh{nh:02d}-agent{k}" for k in AGENTS]
            for b, k in enumerate(AGENTS):
                t = truth["agents"][env, nh, k]
                J = agents.params.J[b].numpy()
                np.testing.assert_array_equal(np.triu(J, 1), t["J"])
                np.testing.assert_array_equal(J, t["J"] + t["J"].T)
                np.testing.assert_array_equal(agents.params.h[b].numpy(), t["h"])
                np.testing.assert_array_equal(agents.references[b].numpy(), t["Cint"])
                np.testing.assert_array_equal(agents.m_target[b].numpy(), t["m1"])
    for (n, k), t in truth["networks"].items():
        model = load_authors_npz(out / "isolated-networks" / f"n{n:02d}-net{k}.npz")
        assert model.params.n_units == n and model.c_reference is None
        np.testing.assert_array_equal(model.params.h[0].numpy(), t["h"])
        np.testing.assert_array_equal(torch.triu(model.params.J[0], 1).numpy(), t["J"])
    # Found through the environment variable, as the printed export line says.
    monkeypatch.setenv("TORCH_ISING_REFERENCE_DATA", str(out))
    assert reference_data_dir() == out.resolve() or reference_data_dir() == out
    runs = authors_lattice_runs()
    np.testing.assert_array_equal(runs["run-a"], truth["run-a"])
    np.testing.assert_array_equal(runs["run-b"], truth["run-b"])
    assert summary.export_line == f"export TORCH_ISING_REFERENCE_DATA={out.resolve()}"


@pytest.mark.parametrize("make", [make_zip, make_tar], ids=["zip", "tar.gz"])
def test_archives_convert_like_the_folder(repo, tmp_path, make):
    src, _ = repo
    convert_authors_repository(src, tmp_path / "from-folder")
    archive = make(src, tmp_path / ("repo.zip" if make is make_zip else "repo.tar.gz"))
    summary = convert_authors_repository(archive, tmp_path / "from-archive")
    assert summary.kind == ("zip" if make is make_zip else "tar")
    assert "pickle" in dict(summary.skipped)["Network/parameters.npz"]
    a, b = layout_arrays(tmp_path / "from-folder"), layout_arrays(tmp_path / "from-archive")
    assert sorted(a) == sorted(b) and len(a) == 14
    for rel in a:
        assert list(a[rel]) == list(b[rel])
        for key in a[rel]:
            np.testing.assert_array_equal(a[rel][key], b[rel][key])
    assert ((tmp_path / "from-folder" / "README.md").read_text()
            == (tmp_path / "from-archive" / "README.md").read_text())


def test_nothing_is_ever_unpickled(repo, tmp_path):
    src, _ = repo
    Unpicklable.marker = tmp_path / "unpickled"
    # Sanity: the payload does run when unpickled, so the marker would show it.
    pickle.loads(pickle.dumps(Unpicklable()))
    assert Unpicklable.marker.exists()
    Unpicklable.marker.unlink()
    np.savez(src / "Network" / "parameters.npz", p=np.array([Unpicklable()], dtype=object))
    with open(src / "Network" / "files" / "mode_MonteCarlo-size_6-ind_0.npz", "wb") as fh:
        pickle.dump({"h": Unpicklable()}, fh)     # a pickle where a network should be
    with pytest.raises(AuthorsDataError, match=r"mode_MonteCarlo-size_6-ind_0\.npz: needs "
                                               r"pickles"):
        convert_authors_repository(src, tmp_path / "out")
    (src / "Network" / "files" / "mode_MonteCarlo-size_6-ind_0.npz").unlink()
    convert_authors_repository(src, tmp_path / "out")
    assert not Unpicklable.marker.exists()


def test_rerun_is_a_no_op_and_other_data_needs_overwrite(repo, tmp_path, capsys):
    src, truth = repo
    out = tmp_path / "ref"
    convert_authors_repository(src, out)
    again = convert_authors_repository(src, out)
    assert again.written == 0 and again.unchanged == 15
    # An interrupted run: one file missing and a temporary file left behind.
    (out / "acrobot" / "nh01-agent0.npz").unlink()
    # (pid 999999999 runs nowhere: the writer is dead, so the next run may sweep it)
    leftover = out / "acrobot" / f".nh01-agent0.npz{TEMP_TAG}999999999-abcd1234.tmp"
    leftover.write_bytes(b"half")
    resumed = convert_authors_repository(src, out)
    assert resumed.written == 1 and resumed.unchanged == 14
    assert not leftover.exists()
    # Changed source data: refused, naming the file; the old file is untouched.
    changed = dict(truth["networks"][4, 1], h=truth["networks"][4, 1]["h"] + 1.0)
    np.savez(src / "Network" / "files" / network_name(4, 1), **changed)
    before = (out / "isolated-networks" / "n04-net1.npz").read_bytes()
    with pytest.raises(AuthorsDataError, match=r"n04-net1\.npz: holds different data.*"
                                               r"--overwrite"):
        convert_authors_repository(src, out)
    assert (out / "isolated-networks" / "n04-net1.npz").read_bytes() == before
    # A stale file of an older conversion, and a user's own file.
    np.savez(out / "acrobot" / "nh09-agent0.npz", h=np.zeros(15))
    (out / "notes.txt").write_text("mine\n")
    with pytest.raises(AuthorsDataError, match="nh09-agent0.npz: not part of this conversion"):
        convert_authors_repository(src, out)
    summary = convert_authors_repository(src, out, overwrite=True)
    assert summary.written == 1 and summary.removed == ["acrobot/nh09-agent0.npz"]
    assert not (out / "acrobot" / "nh09-agent0.npz").exists()
    assert (out / "notes.txt").read_text() == "mine\n"          # never touched
    np.testing.assert_array_equal(load_authors_npz(out / "isolated-networks" / "n04-net1.npz")
                                  .params.h[0].numpy(), changed["h"])


def test_a_non_empty_foreign_folder_is_refused(repo, tmp_path):
    src, _ = repo
    out = tmp_path / "home"
    out.mkdir()
    (out / "thesis.tex").write_text("x")
    with pytest.raises(AuthorsDataError, match=r"thesis\.tex: not part of this conversion"):
        convert_authors_repository(src, out)
    assert sorted(p.name for p in out.iterdir()) == ["thesis.tex"]
    with pytest.raises(AuthorsDataError, match="is the source itself"):
        convert_authors_repository(src, src)
    with pytest.raises(AuthorsDataError, match="contains the source"):
        convert_authors_repository(src, tmp_path)
    with pytest.raises(FileNotFoundError, match="no such folder or archive"):
        convert_authors_repository(tmp_path / "nowhere", tmp_path / "o")


def test_output_inside_the_clone_is_not_read_back(repo):
    src, _ = repo
    first = convert_authors_repository(src, src / "reference-data")
    second = convert_authors_repository(src, src / "reference-data")
    assert second.written == 0 and second.other_files == first.other_files


# ----- bad trees ----------------------------------------------------------------------------
def _agent(src: Path, env: str = "mountain-car", nh: int = 2, k: int = 1) -> Path:
    return src / ENV_FOLDERS[env] / "files" / agent_name(nh, k)


def _rewrite(path: Path, **changes) -> None:
    with np.load(path) as d:
        arrays = {key: d[key] for key in d.files}
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value(arrays[key].copy())
    np.savez(path, **arrays)


def _set(index, value):
    def change(a):
        a[index] = value
        return a
    return change


BAD_AGENTS = {
    "missing key": (dict(Cint=None), r"missing array\(s\) \['Cint'\]"),
    "wrong shape": (dict(h=lambda a: np.append(a, 0.0)), r"h has shape \(9,\); expected \(8,\)"),
    "NaN": (dict(J=_set((4, 5), np.nan)), r"J holds NaN or inf"),
    "inf in Cint": (dict(Cint=_set((0, 0), np.inf)), r"Cint holds NaN or inf"),
    "lower triangle": (dict(J=_set((5, 4), 0.5)), r"J is not upper-triangular: J\[5, 4\] = 0.5"),
    "sensor-sensor": (dict(J=_set((0, 1), 0.5)), r"forbidden coupling J\[0, 1\].*sensor 0 and "
                                                 r"sensor 1"),
    "sensor-motor": (dict(J=_set((3, 7), -0.2)), r"forbidden coupling J\[3, 7\].*sensor 3 and "
                                                 r"motor 7"),
    "motor-motor": (dict(J=_set((6, 7), 0.1)), r"forbidden coupling J\[6, 7\].*motor 6 and "
                                               r"motor 7"),
    "sensor field": (dict(h=_set(2, 0.3)), r"sensor fields"),
    "unsorted Cint": (dict(Cint=lambda a: a[:, ::-1].copy()), r"Cint row 0 is not sorted"),
    "complex": (dict(h=lambda a: a.astype(complex)), r"h has dtype complex128"),
}


@pytest.mark.parametrize("case", sorted(BAD_AGENTS))
def test_bad_agent_files_are_named_and_nothing_is_written(repo, tmp_path, case):
    src, _ = repo
    changes, message = BAD_AGENTS[case]
    bad = _agent(src)
    _rewrite(bad, **changes)
    out = tmp_path / "out"
    with pytest.raises(AuthorsDataError, match=re.escape(str(bad)) + ": " + message):
        convert_authors_repository(src, out)
    assert not out.exists()


def test_bad_network_and_lattice_files_are_named(repo, tmp_path):
    src, _ = repo
    net = src / "Network" / "files" / network_name(5, 0)
    _rewrite(net, J=_set((0, 0), 1.0))
    lat = src / "Mountain-Car" / f"correlations-ising2D-size{SITES}.npy"
    np.save(lat, np.zeros(7))
    with pytest.raises(AuthorsDataError) as err:
        convert_authors_repository(src, tmp_path / "out")
    text = str(err.value)
    # Every bad file at once, each by name.
    assert "2 file(s) of the source failed" in text
    assert f"{net}: J is not upper-triangular: J[0, 0]" in text
    assert f"{lat}: the array has shape (7,); expected ({SITES * (SITES - 1) // 2},)" in text


@pytest.mark.parametrize("name, message", [
    ("network-size_8-sensors_4-motors_2-ind_0.npz", "malformed file name"),
    ("network-size_08-sensors_4-motors_2-T_5000-Iterations_1000-ind_0.npz",
     "malformed file name"),
    ("network-size_6-sensors_4-motors_2-T_5000-Iterations_1000-ind_0.npz",
     r"an agent needs N >= 7 units"),
])
def test_malformed_agent_names_are_errors(repo, tmp_path, name, message):
    src, truth = repo
    path = src / "Acrobot" / "files" / name
    np.savez(path, **truth["agents"]["acrobot", 2, 0])
    with pytest.raises(AuthorsDataError, match=re.escape(str(path)) + ": " + message):
        convert_authors_repository(src, tmp_path / "out")


def test_a_pickle_in_place_of_an_agent_is_named(repo, tmp_path):
    src, _ = repo
    bad = _agent(src, "acrobot", 1, 0)
    bad.write_bytes(pickle.dumps({"J": [[0.0]]}))
    with pytest.raises(AuthorsDataError, match=re.escape(str(bad)) + ": needs pickles"):
        convert_authors_repository(src, tmp_path / "out")


@pytest.mark.parametrize("content, message", [
    ("npy", r"a single \.npy array, not an \.npz archive"),
    ("truncated", r"not a readable \.npz archive"),
])
def test_unreadable_agent_files_are_named(repo, tmp_path, content, message):
    src, _ = repo
    bad = _agent(src, "acrobot", 2, 0)
    if content == "npy":
        with open(bad, "wb") as fh:
            np.save(fh, np.zeros(3))
    else:
        bad.write_bytes(bad.read_bytes()[:100])
    with pytest.raises(AuthorsDataError, match=re.escape(str(bad)) + ": " + message):
        convert_authors_repository(src, tmp_path / "out")


def test_unrelated_data_files_are_reported_not_converted(repo, tmp_path):
    src, _ = repo
    np.save(src / "Network" / "files" / "energies.npy", np.zeros(3))
    np.savez(src / "Network" / "files" / "mode_Exact-size_4-ind_0.npz", h=np.zeros(4))
    summary = convert_authors_repository(src, tmp_path / "out")
    skipped = dict(summary.skipped)
    assert skipped["Network/files/energies.npy"] == "not part of the reference-data layout"
    assert "Network/files/mode_Exact-size_4-ind_0.npz" in skipped
    assert "Network/files/energies.npy" in summary.format()


def test_not_the_repository(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(AuthorsDataError, match="no Mountain-Car/, Acrobot/ or Network/"):
        convert_authors_repository(tmp_path / "empty", tmp_path / "out")
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(AuthorsDataError, match="neither a folder nor a zip or tar"):
        convert_authors_repository(tmp_path / "file.txt", tmp_path / "out")
    (tmp_path / "broken.zip").write_bytes(b"PK\x03\x04" + b"\0" * 40)
    with pytest.raises(AuthorsDataError):
        convert_authors_repository(tmp_path / "broken.zip", tmp_path / "out")


# ----- the command line ---------------------------------------------------------------------
def test_cli_converts_and_prints_counts_and_the_export_line(repo, tmp_path, capsys):
    src, _ = repo
    out = tmp_path / "ref"
    assert main(["authors-data", "--from", str(src), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert re.search(r"mountain-car/\s+4 files\s+N_h = 1-2 \(2 sizes\), 2 agents each", text)
    assert re.search(r"isolated-networks/\s+4 files\s+N = 4-5", text)
    assert re.search(r"lattice-correlations/\s+2 files", text)
    assert "Network/parameters.npz: holds pickled Python objects" in text
    assert f"export TORCH_ISING_REFERENCE_DATA={out.resolve()}" in text
    assert EmbodiedAgents.from_authors(out, "acrobot", n_hidden=1).params.batch_size == 2


def test_cli_bad_input_exits_2_with_the_file_named(repo, tmp_path, capsys):
    src, _ = repo
    bad = _agent(src)
    _rewrite(bad, J=_set((0, 2), 1.0))
    assert main(["authors-data", "--from", str(src), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("torch-ising authors-data: error: ")
    assert f"{bad}: forbidden coupling J[0, 2]" in err and "Traceback" not in err
    assert main(["authors-data", "--from", str(tmp_path / "nowhere"), "--out",
                 str(tmp_path / "o")]) == 2
    assert "no such folder or archive" in capsys.readouterr().err
    assert main(["authors-data", "--from", "", "--out", str(tmp_path / "o")]) == 2
    assert "--from must not be empty" in capsys.readouterr().err


def test_cli_refuses_other_data_without_overwrite(repo, tmp_path, capsys):
    src, _ = repo
    out = tmp_path / "ref"
    out.mkdir()
    (out / "other.npz").write_bytes(b"x")
    assert main(["authors-data", "--from", str(src), "--out", str(out)]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert main(["authors-data", "--from", str(src), "--out", str(out), "--overwrite"]) == 0
    assert (out / "other.npz").read_bytes() == b"x"
