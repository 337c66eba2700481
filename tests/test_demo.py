"""The main job at its quick size: every step runs and the report holds both tables."""

from __future__ import annotations

import json

from ecnn.cli import main


def test_quick_demo_prints_both_tables_and_writes_the_report(tmp_path, capsys):
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "Accuracy on test objects" in printed and "Panda grasp trials" in printed
    assert "| oracle |" in printed and "| total |" in printed
    report = (tmp_path / "report.md").read_text()
    for heading in ("## Grasp classification accuracy", "## Panda grasp trials", "## Figures"):
        assert heading in report
    assert "<table>" in (tmp_path / "report.html").read_text()
    for figure in ("accuracy.png", "gates.png"):
        assert (tmp_path / figure).stat().st_size > 5_000
    result = json.loads((tmp_path / "demo.json").read_text())
    rows = result["evaluation"]["rows"]
    for name in (
        "ggcnn",
        "ggcnn-rgb",
        "gqcnn",
        "grconvnet",
        "average",
        "constant",
        "image",
        "grasp-image",
        "calibrated",
        "stacking",
        "oracle",
    ):
        assert name in rows
    assert sum(result["timings_s"].values()) < 180, result["timings_s"]
