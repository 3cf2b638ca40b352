"""scripts/publish_results.py: a finished run's report, results and PNGs copied with their
paths; PDF links dropped; unfinished, foreign or oversized runs refused."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "publish_results.py"


def _module():
    spec = importlib.util.spec_from_file_location("publish_results", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _run(folder: Path) -> Path:
    (folder / "figures").mkdir(parents=True)
    (folder / "figures" / "fig4.png").write_bytes(b"\x89PNG" + bytes(range(7)))
    (folder / "figures" / "fig4.pdf").write_bytes(b"%PDF")
    (folder / "figures" / "unused.png").write_bytes(b"\x89PNG")
    (folder / "report.md").write_text("# title\n\n![Fig. 4](figures/fig4.png)\n\n"
                                      "[PDF](figures/fig4.pdf)\n\n| a | b |\n")
    (folder / "results.json").write_text(json.dumps({
        "preset": {"name": "quick"}, "stage_seconds": {"lattice": 1.0},
        "verdicts": [{"figure": "2A", "claim": "C/N peaks near 1", "verdict": "ours: partly",
                      "criterion": "..."},
                     {"figure": "6", "claim": "slope | -1", "verdict": "ours: reproduced",
                      "criterion": "..."}]}))
    (folder / "stage-log.txt").write_text("2026-12-17T19:10:37 run start preset=quick\n")
    (folder / "arrays").mkdir()
    (folder / "arrays" / "figures.npz").write_bytes(b"PK\x03\x04")
    return folder


def test_publishes_the_report_with_its_figures(tmp_path: Path, capsys) -> None:
    mod = _module()
    run = _run(tmp_path / "run")
    dest = tmp_path / "docs" / "paper-results"
    (dest / "figures").mkdir(parents=True)
    (dest / "figures" / "stale.png").write_bytes(b"old")
    assert mod.main([str(run), str(dest)]) == 0
    text = (dest / "report.md").read_text()
    assert "![Fig. 4](figures/fig4.png)" in text and "[PDF](" not in text
    assert "| a | b |" in text and "publish_results.py" in text
    assert (dest / "figures" / "fig4.png").read_bytes() == (run / "figures" / "fig4.png"
                                                            ).read_bytes()
    assert not (dest / "figures" / "unused.png").exists()  # only what the report shows
    assert not (dest / "figures" / "stale.png").exists()
    assert not list(dest.rglob("*.pdf")) and (dest / "stage-log.txt").is_file()
    assert json.loads((dest / "results.json").read_text())["preset"]["name"] == "quick"
    # the compact arrays travel with the report (the rebuild reads them), and no path of
    # this machine lands in the copy
    assert (dest / "arrays" / "figures.npz").read_bytes() == b"PK\x03\x04"
    assert str(tmp_path) not in text
    # the verdicts, printed for the README's headline (a "|" in a claim cannot split a cell)
    printed = capsys.readouterr().out
    assert "| Fig. | Claim | Verdict |" in printed
    assert "| 2A | C/N peaks near 1 | ours: partly |" in printed
    assert "| 6 | slope / -1 | ours: reproduced |" in printed


def test_refuses_unfinished_foreign_and_oversized_runs(tmp_path: Path, monkeypatch,
                                                       capsys) -> None:
    mod = _module()
    run = _run(tmp_path / "run")
    (run / "report.md").rename(run / "report.txt")
    assert mod.main([str(run), str(tmp_path / "d")]) == 2
    assert "has the run finished" in capsys.readouterr().err
    (run / "report.txt").rename(run / "report.md")
    (run / "results.json").write_text(json.dumps({"something": "else"}))
    with pytest.raises(ValueError, match="not the results of torch-ising reproduce"):
        mod.publish(run, tmp_path / "d")
    (run / "results.json").write_text(json.dumps({"preset": {}, "stage_seconds": {}}))
    (run / "figures" / "fig4.png").unlink()
    with pytest.raises(FileNotFoundError, match="figures that are missing"):
        mod.publish(run, tmp_path / "d")
    (run / "figures" / "fig4.png").write_bytes(b"x" * 100)
    monkeypatch.setattr(mod, "MAX_BYTES", 50)
    with pytest.raises(ValueError, match="a repository should keep"):
        mod.publish(run, tmp_path / "d")
    assert not (tmp_path / "d").exists()
