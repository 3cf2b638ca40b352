"""``torch-ising reproduce --preset smoke``: runs end to end, writes the report, uses its cache."""

from __future__ import annotations

import json

import pytest

from torch_ising.cli import main


def _last_run(log_text: str) -> list[str]:
    lines = log_text.strip().splitlines()
    start = max(i for i, line in enumerate(lines) if " run start " in line)
    return [line.split(" ", 1)[1] for line in lines[start + 1:] if " stage " in line]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_smoke_preset_runs_and_reruns_from_cache(tmp_path):
    out = tmp_path / "smoke"
    assert main(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"]) == 0
    report = (out / "report.md").read_text()
    assert "| Fig. |" in report and "Methods" in report
    results = json.loads((out / "results.json").read_text())
    assert results["preset"]["name"] == "smoke"
    assert 0.0 <= results["stages"]["task-difficulty"]["acrobot"]["rate"] <= 1.0
    for stem in ("fig4_hidden_entropy", "fig5_sensor_entropy", "fig6_zipf", "fig7_behaviour",
                 "fig8_height_susceptibility"):
        for ext in ("png", "pdf"):
            f = out / "figures" / f"{stem}.{ext}"
            assert f.is_file() and f.stat().st_size > 1000, f
        assert f"](figures/{stem}.png)" in report  # inline, relative link
    first = _last_run((out / "stage-log.txt").read_text())
    assert first and all(" ran " in line for line in first)

    assert main(["reproduce", "--preset", "smoke", "--out", str(out), "--quiet"]) == 0
    second = _last_run((out / "stage-log.txt").read_text())
    assert len(second) == len(first)
    assert all(line.endswith("cached") for line in second), second
    assert (out / "report.md").read_text() == report


def test_bad_arguments(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["reproduce", "--preset", "smoke", "--out", str(f), "--quiet"]) == 2
    assert main(["reproduce", "--preset", "smoke", "--out", str(tmp_path / "o"),
                 "--reference-data", str(tmp_path / "missing"), "--quiet"]) == 2
    with pytest.raises(SystemExit):
        main(["reproduce", "--preset", "huge", "--out", str(tmp_path)])
