"""`plcnet design`, `plcnet check CELL`, `plcnet graph CELL --level`."""

from __future__ import annotations

import json
from pathlib import Path

import yaml

from plcnet.cli import main
from plcnet.net.formats import load_net

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "cells" / "robot_cell.yaml"
TWO = ROOT / "cells" / "two_robot_cell.yaml"


def test_design_writes_every_level_as_loadable_nets(tmp_path, capsys, paper):
    assert main(["design", str(PAPER), "-o", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["global_transitions"]["G2"] == ["system", "CV1", "R", "MC"]
    assert out["global_transitions"]["G9"] == ["R", "MC"]
    assert out["via"]["G8"] == "direct" and out["via"]["G1"] == "coordinator"
    for name in ("task", "conceptual", "detailed"):
        assert load_net(tmp_path / f"{name}.yaml") == getattr(paper, name)
    for who, net in paper.local.items():
        assert load_net(tmp_path / "local" / f"{who}.yaml") == net
    table = yaml.safe_load((tmp_path / "coordinator.yaml").read_text(encoding="utf-8"))
    assert table["global_transitions"]["G7"]["participants"] == ["CV1", "R", "MC"]
    assert table["global_transitions"]["G7"]["parts"] == {"CV1": "G7", "R": "G7", "MC": "G7"}
    assert table["global_transitions"]["G3"]["parts"]["system"] == "3"


def test_written_nets_check_and_fire(tmp_path, capsys):
    assert main(["design", str(TWO), "-o", str(tmp_path)]) == 0
    capsys.readouterr()
    assert main(["check", str(tmp_path / "local" / "R2.yaml"), "--json", "--no-invariants"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["safe"] and report["live"] and report["reversible"]
    assert main(["fire", str(tmp_path / "conceptual.yaml"), "1", "2", "3"]) == 0


def test_check_cell_reports_every_level(capsys):
    assert main(["check", str(PAPER), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["passed"] and out["safe"] and out["live"] and out["reversible"] and out["deadlocks"] == 0
    assert {lvl["level"] for lvl in out["levels"]} >= {"task", "conceptual", "detailed", "local R"}
    assert out["global_transitions"]["G5"] == ["system", "R", "CV2"]
    assert main(["check", str(TWO)]) == 0
    assert capsys.readouterr().out.strip().endswith("result: PASS")


def test_graph_marks_global_transitions(tmp_path):
    for level in ("conceptual", "detailed", "local"):
        out = tmp_path / f"{level}.svg"
        assert main(["graph", str(PAPER), "--level", level, "-o", str(out)]) == 0
        svg = out.read_text(encoding="utf-8")
        assert svg.startswith("<") and "G2" in svg and "G6" in svg
        if level != "conceptual":
            assert "G9" in svg


def test_unsafe_library_makes_design_and_check_exit_1(cell_dir, capsys):
    (cell_dir / "library" / "release.yaml").write_text(
        (cell_dir / "library" / "release.yaml").read_text(encoding="utf-8").replace(
            "  begin: {out: [releasing]}", "  begin: {out: [releasing, also]}\n"
            "  twice: {in: [also], out: [releasing]}").replace(
            "transitions:", "  also: {role: actor}\ntransitions:"),
        encoding="utf-8",
    )
    cell = cell_dir / "robot_cell.yaml"
    cell.write_text(PAPER.read_text(encoding="utf-8"), encoding="utf-8")
    assert main(["design", str(cell), "-o", str(cell_dir / "out")]) == 1
    err = capsys.readouterr().err
    assert "step 3" in err and "'release'" in err and "not safe" in err
    assert main(["check", str(cell)]) == 1
    assert "FAIL" in capsys.readouterr().out
