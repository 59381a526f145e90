"""`plcnet fire`: the paper's Table 2 sequence, JSON output, and the exit codes of the contract."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from plcnet.cli import main

PAPER_NET = str(Path(__file__).resolve().parents[2] / "cells" / "paper" / "table1.yaml")
SEQUENCE = ["1", "2", "3", "1", "4", "5", "2", "6"]
# The markings Table 1's connections give under the axioms (derived in tests/net/test_engine.py).
MARKINGS = [
    ["1", "8", "9"],
    ["2", "7", "9"],
    ["3", "6", "9"],
    ["1", "3", "9"],
    ["1", "4", "7"],
    ["1", "5", "8"],
    ["2", "5", "7"],
    ["2", "7", "9"],
]
TABLE2_OPERATIONS = [{"1"}, {"2"}, {"3"}, {"1", "3"}, {"1", "4"}, {"1", "5"}, {"2", "5"}, {"2"}]


def test_text_output_is_a_table2_firing_sequence(capsys: pytest.CaptureFixture[str]):
    assert main(["fire", PAPER_NET, *SEQUENCE]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["time", "fired", "places", "with", "token"]
    assert lines[1].split() == ["0", "-", "6,8,9"]
    rows = [line.split() for line in lines[2:]]
    assert [row[0] for row in rows] == [str(step) for step in range(1, 9)]
    assert [row[1] for row in rows] == SEQUENCE
    markings = [row[2].split(",") for row in rows]
    assert markings == MARKINGS
    operations = [{p for p in marking if int(p) <= 5} for marking in markings]
    assert operations == TABLE2_OPERATIONS


def test_json_output(capsys: pytest.CaptureFixture[str]):
    assert main(["fire", PAPER_NET, *SEQUENCE, "--json"]) == 0
    steps = json.loads(capsys.readouterr().out)
    assert steps == [{"fired": t, "marking": m} for t, m in zip(SEQUENCE, MARKINGS, strict=True)]


def test_a_step_that_is_not_enabled_exits_1_naming_it(capsys: pytest.CaptureFixture[str]):
    assert main(["fire", PAPER_NET, "1", "2", "4"]) == 1
    captured = capsys.readouterr()
    (line,) = captured.err.strip().splitlines()
    assert "step 3" in line and "transition 4" in line and "{2,7,9}" in line
    assert "input place '3' is empty" in line
    assert len(captured.out.splitlines()) == 4  # header, initial marking, the two steps that fired


def test_json_keeps_the_steps_before_the_failure(capsys: pytest.CaptureFixture[str]):
    assert main(["fire", PAPER_NET, "1", "1", "--json"]) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out) == [{"fired": "1", "marking": MARKINGS[0]}]
    assert "step 2" in captured.err and "{1,8,9}" in captured.err


def test_unknown_transition_exits_2_before_firing(capsys: pytest.CaptureFixture[str]):
    assert main(["fire", PAPER_NET, "1", "99"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    (line,) = captured.err.strip().splitlines()
    assert PAPER_NET in line and "step 2" in line and "'99'" in line


def test_missing_net_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]):
    missing = str(tmp_path / "none.yaml")
    assert main(["fire", missing, "1"]) == 2
    assert missing in capsys.readouterr().err
