"""`plcnet check`: the report as text and JSON, exit codes, options, the cell-file hook."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from plcnet.cell import is_cell_file
from plcnet.cli import main

ROOT = Path(__file__).resolve().parents[2]
TABLE1 = ROOT / "cells" / "paper" / "table1.yaml"


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(["check", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_table1_passes_with_json(capsys) -> None:
    code, out, err = run(capsys, str(TABLE1), "--json")
    assert code == 0 and err == ""
    data = json.loads(out)
    assert (data["places"], data["transitions"], data["states"], data["edges"]) == (9, 6, 12, 18)
    assert data["safe"] is True and data["live"] is True and data["reversible"] is True
    assert data["deadlocks"] == 0 and data["complete"] is True
    assert len(data["place_invariants"]) == 5
    assert {"weights": {"3": 1, "7": 1, "8": 1}, "value": 1} in data["place_invariants"]


def test_table1_text_report(capsys) -> None:
    code, out, _ = run(capsys, str(TABLE1))
    assert code == 0
    assert "12 states, 18 edges" in out
    assert "safe: yes" in out and "live: yes" in out and "deadlocks: none" in out
    assert "  3 + 7 + 8 = 1" in out and out.strip().endswith("result: PASS")


def test_table1_text_file_and_failures(capsys, tmp_path: Path) -> None:
    # Table 1 notation; transition 3 also takes from 9 but nobody gives 9 back after 4: stuck.
    net = tmp_path / "stuck.txt"
    net.write_text("1: 2,-1\n2: 1,-2,-3\nmarking: 1,3\n")
    code, out, _ = run(capsys, str(net), "--json")
    data = json.loads(out)
    assert code == 1
    assert data["deadlocks"] == 1 and data["deadlock_path"] == ["1", "2", "1"]
    assert data["live"] is False and data["passed"] is False
    code, out, _ = run(capsys, str(net))
    assert code == 1 and "deadlocks: 1 - one after 1 2 1" in out and "result: FAIL" in out


def test_unsafe_net_text_names_path_transition_and_place(capsys, tmp_path: Path) -> None:
    net = tmp_path / "unsafe.yaml"
    net.write_text('name: u\ntransitions:\n  t1: "b,-a"\n  t2: "b,-c"\n  t3: "a,c,-b"\nmarking: [a, c]\n')
    code, out, _ = run(capsys, str(net))
    assert code == 1
    assert "safe: NO - after t1, firing t2 puts a second token in place b" in out


def test_state_limit_is_not_a_pass(capsys, tmp_path: Path) -> None:
    code, out, _ = run(capsys, str(TABLE1), "--state-limit", "5", "--json")
    data = json.loads(out)
    assert code == 1 and data["complete"] is False and data["states"] == 5
    assert data["live"] is None and data["safe"] is None
    assert any("state limit 5 reached" in note for note in data["notes"])
    code, out, _ = run(capsys, str(TABLE1), "--state-limit", "5")
    assert code == 1 and "INCOMPLETE: state limit 5" in out


def test_no_invariants(capsys) -> None:
    code, out, _ = run(capsys, str(TABLE1), "--json", "--no-invariants")
    data = json.loads(out)
    assert code == 0 and data["place_invariants"] is None and data["transition_invariants"] is None


@pytest.mark.parametrize(
    ("content", "suffix", "message"),
    [
        ('transitions:\n  1: "1,-x y"\n', ".yaml", "malformed"),
        ("<pnml><net", ".pnml", ""),
        (None, ".pnml", "no such file"),
    ],
)
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, content, suffix, message) -> None:
    path = tmp_path / f"bad{suffix}"
    if content is not None:
        path.write_text(content)
    code, out, err = run(capsys, str(path))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and str(path) in err and message in err
    assert "Traceback" not in err


def test_bad_state_limit_is_exit_2(capsys) -> None:
    code, _, err = run(capsys, str(TABLE1), "--state-limit", "0")
    assert code == 2 and "--state-limit" in err


def test_cell_files_are_routed_to_the_design_layer(capsys, tmp_path: Path) -> None:
    cell = tmp_path / "cell.yaml"
    cell.write_text("name: c\nmachines:\n  R: {node: 2}\n")
    broken = tmp_path / "broken.yaml"
    broken.write_text("machines: [\n")
    assert is_cell_file(cell) and not is_cell_file(broken)
    assert not is_cell_file(TABLE1) and not is_cell_file(tmp_path / "missing.yaml")
    code, _, err = run(capsys, str(cell))
    # The cell reader, not the net reader, answers (a net file would need `transitions`).
    assert code == 2 and "transitions" not in err and str(cell) in err


def test_pnml_with_weights(capsys) -> None:
    sample = Path(__file__).parents[1] / "data" / "pnml" / "pnmlframework" / "samplePTnet.pnml"
    if not sample.exists():
        pytest.skip("no PNML corpus")
    code, out, _ = run(capsys, str(sample), "--json")
    data = json.loads(out)
    # 3 tokens in p1, t1 takes 2: {p1:3} -t1-> {p1:1}, then nothing is enabled.
    assert code == 1 and (data["states"], data["edges"], data["deadlocks"]) == (2, 1, 1)
    assert data["safe"] is False and data["unsafe"]["place"] == "p1" and data["bound"] == 3
