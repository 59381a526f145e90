"""The conceptual net: the paper's Table 1, derived resource places, labels, arbitration."""

from __future__ import annotations

from pathlib import Path

from plcnet.cell import parse_cell
from plcnet.design.conceptual import conceptual_draft, machine_runs
from plcnet.net.formats import load_net
from plcnet.net.formats.table1 import parse_connection
from plcnet.net.model import Arbitration

ROOT = Path(__file__).resolve().parents[2]
PAPER_CELL = ROOT / "cells" / "robot_cell.yaml"


def table(net):
    """Transition -> (input places, output places), as a Table 1 entry says."""
    return {t.name: (frozenset(t.input_places), frozenset(t.output_places)) for t in net.transitions}


def entries(**rows: str):
    return {name.lstrip("t"): tuple(map(frozenset, parse_connection(text))) for name, text in rows.items()}


def test_paper_cell_gives_table_1_exactly(paper):
    shipped = load_net(ROOT / "cells" / "paper" / "table1.yaml")
    assert [p.name for p in paper.conceptual.places] == [str(i) for i in range(1, 10)]
    assert [t.name for t in paper.conceptual.transitions] == [str(i) for i in range(1, 7)]
    assert table(paper.conceptual) == table(shipped)
    assert paper.conceptual.initial_marking == shipped.initial_marking == {"6", "8", "9"}
    assert table(paper.conceptual) == entries(
        t1="1,-6", t2="2,-1,7,-8", t3="-2,3,6,-7", t4="-3,4,7,-9", t5="-4,5,-7,8", t6="-5,9"
    )


def test_conceptual_labels_describe_subtasks_resources_and_events(paper):
    labels = {p.name: p.label for p in paper.conceptual.places}
    assert labels["2"] == "loading"
    assert labels["6"] == "CV1 free"
    assert labels["7"] == "R busy"
    assert paper.conceptual.transition("2").label == "end of carrying in / start of loading"
    assert paper.conceptual.transition("1").label == "start of carrying in"
    assert paper.conceptual.transition("6").label == "end of carrying out"


def test_shared_robot_gets_the_cells_priority_rule(paper):
    (rule,) = paper.conceptual.arbitration
    assert rule.rule is Arbitration.PRIORITY
    assert rule.transitions == ("4", "2")  # unloading before loading, as the cell file says
    assert paper.conceptual.transition("4").priority > paper.conceptual.transition("2").priority


CELL = """
name: runs
machines:
  A: {kind: conveyor, node: 2}
  B: {kind: robot, node: 3}
  C: {kind: machining_center, node: 4}
workplaces:
  W1: {machine: A}
  W2: {machine: C}
task:
  entry: in
  exit: out
  operations:
    - {name: o1, subtask: carry_in, from: in, to: W1, machines: [A]}
    - {name: o2, subtask: transfer, from: W1, to: W2, machines: [A, B, C]}
    - {name: o3, subtask: process, at: W2, machines: [C]}
    - {name: o4, subtask: carry_out, from: W2, to: out, machines: [C]}
"""


def test_resource_runs_are_derived_from_consecutive_use():
    cell = parse_cell(CELL, "runs.yaml")
    assert [(r.first, r.last) for r in machine_runs(cell, "A")] == [(0, 1)]
    assert [(r.first, r.last) for r in machine_runs(cell, "B")] == [(1, 1)]
    assert [(r.first, r.last) for r in machine_runs(cell, "C")] == [(1, 3)]


def test_a_machine_in_two_separate_runs_is_taken_and_given_back_twice():
    text = PAPER_CELL.read_text(encoding="utf-8")
    cell = parse_cell(text.replace("resource: busy", "resource: free"), str(PAPER_CELL))
    net = conceptual_draft(cell).to_net()
    # R free (place 7): taken at the starts of loading and unloading, given back at their ends.
    assert table(net) == entries(
        t1="1,-6", t2="2,-1,-7,-8", t3="-2,3,6,7", t4="-3,4,-7,-9", t5="-4,5,7,8", t6="-5,9"
    )
    assert "7" in net.initial_marking
