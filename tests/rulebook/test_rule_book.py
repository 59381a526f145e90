"""The rule book: every rule refuses its example at the user's line, the same way for every command.

Each example is one of the shipped cells with one edit that breaks one rule. What the tests ask
of the one loader: exit 2, one line, the user's file and the line of the mistake (never a library
file as the place), the rule's name; and `check`, `design`, `run`, `emulate` and `dbc` all say
exactly the same line, because they load a cell the same way.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from plcnet.cli import main
from plcnet.rulebook import RULES

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "cells" / "library"
COMMANDS = (("check",), ("design", "-o", "{tmp}/design"), ("run", "--clock", "sim", "--no-record"),
            ("emulate", "--clock", "sim", "--duration", "0.1", "--no-record"), ("dbc",))


@dataclass(frozen=True)
class Example:
    rule: str
    base: str  # a shipped cell
    edits: tuple[tuple[str, str], ...]  # (old text, new text), each must be found
    line: str  # the line of the mistake, as text that starts it (stripped)
    says: str  # a phrase of the message


def _positions(n: int) -> str:
    return "".join(f"  P{i}: extra position {i}\n" for i in range(n))


EXAMPLES = (
    Example("machine-name", "robot_cell.yaml", (("CV2", "CV-2"),), "CV-2:", "a DBC name"),
    Example("machine-name", "robot_cell.yaml", (("CV2", "SYS"),), "SYS:", "system controller"),
    Example("heartbeat", "robot_cell.yaml", (("heartbeat_ms: 100", "heartbeat_ms: 0"),),
            "system:", "heartbeat_ms 0"),
    Example("home-position", "robot_cell.yaml", (("home: S11", "home: S12"),), "home: S12",
            "is a workplace (of CV1)"),
    Example("home-position", "robot_cell.yaml", (("node: 5\n", "node: 5\n    home: S42\n"),),
            "home: S42", "only a robot has a home"),
    Example("workplace-owner", "robot_cell.yaml",
            (("workplaces:\n", "workplaces:\n  S33: {machine: MC, approach: S31}\n"),), "MC:",
            "owns 2 (S33, S32)"),
    Example("workplace-owner", "robot_cell.yaml",
            (("workplaces:\n", "workplaces:\n  S19: {machine: R, approach: S11}\n"),), "machine: R",
            "belongs to robot 'R'"),
    Example("timing-key", "robot_cell.yaml", (("{carry_s: 1.0}", "{carry_ms: 2000}"),), "carry_ms",
            "unknown timing 'carry_ms'"),
    Example("fault-plan", "robot_cell.yaml",
            (("resource: busy\n", "resource: busy\n    faults: {drop: 2}\n"),), "drop", "drop: 2"),
    Example("entry-exit", "robot_cell.yaml",
            (("subtask: carry_in, from: in", "subtask: carry_out, from: in"),),
            "- {name: carry_in", "must carry_in"),
    Example("owner-role", "robot_cell.yaml",
            (("from: in, to: S12, machines: [CV1]}", "from: in, to: S12, machines: [CV2]}"),),
            "- {name: carry_in", "owner of 'S12', which is CV1, not CV2"),
    Example("approach-needed", "robot_cell.yaml",
            (("S12: {machine: CV1, approach: S11, label: take-up position on CV1}",
              "S12: {machine: CV1, label: take-up position on CV1}"),),
            "- {name: load", "must enter workplace 'S12'"),
    Example("role-kind", "two_robot_cell.yaml", (("taker: R2}", "taker: CV2}"),), "- name: hand_over",
            "role 'taker' of 'handover' needs a robot, and CV2 is a conveyor"),
    Example("operation-param", "two_robot_cell.yaml", (("giver_at: H1", "giver_at: A_FENSE"),),
            "params: {giver_at: A_FENSE", "'A_FENSE' is no robot position"),
    Example("operation-param", "two_robot_cell.yaml", (("giver_at: H1", "giver_at: S12"),),
            "params: {giver_at: S12", "'S12' is a workplace"),
    Example("operation-param", "two_robot_cell.yaml", (("taker_at: H2", "taker_at: S42"),),
            "params: {giver_at: H1", "do not meet"),
    Example("operation-param", "two_robot_cell.yaml", (("{program: 7}", "{progam: 7}"),),
            "params: {progam: 7}", "has no parameter 'progam'"),
    Example("operation-param", "two_robot_cell.yaml", (("{program: 7}", "{program: seven}"),),
            "params: {program: seven}", "not a whole number"),
    Example("command-range", "two_robot_cell.yaml", (("{program: 7}", "{program: 4711}"),),
            "params: {program: 4711}", 'Expected signal "Program" value smaller than or equal to 255'),
    Example("bus-layout", "robot_cell.yaml", (("positions:\n", "positions:\n" + _positions(260)),),
            "P0:", "too few for"),
)


def write_example(example: Example, folder: Path) -> tuple[Path, int]:
    """The edited cell in `folder` (library: the shipped one) and the 1-based line of the mistake."""
    text = (ROOT / "cells" / example.base).read_text(encoding="utf-8")
    for old, new in example.edits:
        assert old in text, old
        text = text.replace(old, new)
    text = text.replace("\nmachines:", f"\nlibrary: {LIBRARY}\nmachines:", 1)
    path = folder / example.base
    path.write_text(text, encoding="utf-8")
    lines = [i for i, line in enumerate(text.splitlines(), 1) if line.strip().startswith(example.line)]
    if not lines:  # the mistake's key is inside its line, not at its start
        lines = [i for i, line in enumerate(text.splitlines(), 1) if example.line in line]
    assert lines, example.line
    return path, lines[0]


def refusal(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    code = main(list(argv))
    _, err = capsys.readouterr()
    return code, err


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: f"{e.rule}:{e.says[:24]}")
def test_every_command_refuses_the_example_at_the_users_line(
    example: Example, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path, line = write_example(example, tmp_path)
    said = set()
    for command in COMMANDS:
        argv = [command[0], str(path), *(a.format(tmp=tmp_path) for a in command[1:])]
        code, err = refusal(capsys, *argv)
        assert code == 2, (argv, err)
        assert err.count("\n") == 1, err
        message = err.split(": ", 1)[1].strip()
        said.add(message)
        assert message.startswith(f"{path}:{line}:"), (argv, err)
        assert example.says in message and message.endswith(f"[rule {example.rule}]"), message
        assert "Traceback" not in err
    assert len(said) == 1  # one loader: every command says the same line
    assert not (tmp_path / "design").exists()


def test_every_rule_has_an_example_and_is_in_the_docs() -> None:
    assert {e.rule for e in EXAMPLES} == {r.id for r in RULES}
    docs = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    table = docs.split("## The rule book", 1)[1]
    for rule in RULES:  # the docs' table is the rule book's, row for row
        row = f"| `{rule.id}` | {rule.says} | {rule.checked} | {rule.prevents} |"
        assert re.search(rf"^{re.escape(row)}$", table, re.MULTILINE), rule.id


def test_the_shipped_cells_follow_every_rule(capsys: pytest.CaptureFixture[str]) -> None:
    for cell in sorted((ROOT / "cells").glob("*.yaml")):
        code, err = refusal(capsys, "dbc", str(cell))
        assert code == 0, err
