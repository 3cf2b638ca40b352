"""The output folder of the authors' data conversion (torch_ising.authors.output): what it may
hold, atomic writes, the README and the summary; end to end in test_authors_data.py."""

from __future__ import annotations

import numpy as np
import pytest

from torch_ising.authors.archive import AuthorsDataError
from torch_ising.authors.output import (
    README_NAME,
    ConversionSummary,
    prepare_out,
    readme_text,
    write_output,
)


def _plan():
    return {"isolated-networks/n05-net0.npz": {"h": np.arange(5.0), "J": np.eye(5)},
            "lattice-correlations/run-a.npy": {"": np.linspace(0, 0.5, 3)},
            README_NAME: "# readme\n"}


def test_written_files_are_recognised_on_a_rerun(tmp_path):
    plan, summary = _plan(), ConversionSummary("src", "folder", tmp_path)
    todo = prepare_out(tmp_path, plan, False, summary)
    assert todo == list(plan)
    for rel in todo:
        write_output(tmp_path, rel, plan[rel])
    np.testing.assert_array_equal(np.load(tmp_path / "lattice-correlations/run-a.npy"),
                                  plan["lattice-correlations/run-a.npy"][""])
    again = ConversionSummary("src", "folder", tmp_path)
    assert prepare_out(tmp_path, plan, False, again) == [] and again.unchanged == 3


def test_other_data_is_refused_unless_overwrite_and_a_users_files_are_kept(tmp_path):
    plan = _plan()
    (tmp_path / "isolated-networks").mkdir()
    np.savez(tmp_path / "isolated-networks/n05-net0.npz", h=np.zeros(5), J=np.eye(5))
    np.savez(tmp_path / "isolated-networks/n07-net3.npz", h=np.zeros(7))   # an older conversion's
    (tmp_path / "mine.txt").write_text("a user's own file")
    with pytest.raises(AuthorsDataError, match="n05-net0.npz: holds different data.*mine.txt: "
                                               "not part of this conversion.*--overwrite"):
        prepare_out(tmp_path, plan, False, ConversionSummary("src", "folder", tmp_path))
    summary = ConversionSummary("src", "folder", tmp_path)
    todo = prepare_out(tmp_path, plan, True, summary)
    assert "isolated-networks/n05-net0.npz" in todo
    assert summary.removed == ["isolated-networks/n07-net3.npz"]
    assert (tmp_path / "mine.txt").is_file() and any("left untouched" in n for n in summary.notes)


def test_readme_and_summary_describe_the_sizes(tmp_path):
    summary = ConversionSummary("src.zip", "zip", tmp_path,
                                counts={"mountain-car": 6},
                                sizes={"mountain-car": {1: [0, 1], 2: [0, 1], 3: [0, 1]}})
    assert "N_h = 1-3 (3 sizes), 2 agents each" in readme_text(summary)
    text = summary.format()
    assert "mountain-car/" in text and "none found" in text
    assert summary.export_line in text and str(tmp_path) in summary.export_line
