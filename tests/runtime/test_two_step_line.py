"""The third example cell: a lathe, a mid-air handover, a milling center with two programs in a
row, two robots each serving two runs of operations; on the simulated clock, recorded, replayed."""

from __future__ import annotations

import json
from pathlib import Path

from runtime_cells import ROOT

from plcnet.cli import main
from plcnet.control.plan import SYSTEM, Via
from plcnet.testing.hil import (
    HilCell,
    firing_sequence_problem,
    global_firing_problems,
    path_problems,
    route_problems,
)

LINE = ROOT / "cells" / "two_step_line.yaml"
LINE_PATH = ("S12", "R1", "S32", "R1", "R2", "S52", "R2", "S41", "out")


def test_every_workpiece_goes_through_both_machines_with_its_programs(hil_cell, tmp_path: Path) -> None:
    cell: HilCell = hil_cell(LINE, record=tmp_path / "line.mcap")
    assert cell.run_until(lambda: cell.holding() or cell.run.workpieces_out >= 6, timeout=300.0)
    assert cell.settle()
    assert cell.faults() == [] and cell.holds() == []
    assert route_problems(cell.plant) == []
    assert path_problems(cell.plant, LINE_PATH) == []
    programs = [(s.operation, s.machines, s.program) for s in cell.plant.retired[1].route if s.program]
    assert programs == [("turn", ("MC1",), 11), ("rough", ("MC2",), 21), ("finish", ("MC2",), 22)]
    assert global_firing_problems(cell.log, cell.plan, within=0.0) == []
    assert firing_sequence_problem(cell.conceptual_sequence(), cell.plan.controller(SYSTEM).net) is None
    handover = [g for g in cell.plan.globals if g.via is Via.DIRECT and set(g.machines) == {"R1", "R2"}]
    assert len(handover) == 2  # meeting, both holding (the release joins MC2: through the coordinator)
    cell.close()
    assert main(["replay", str(tmp_path / "line.mcap"), "--verify"]) == 0


def test_the_line_is_in_the_readme_with_its_coordinator_table(capsys) -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "cells/two_step_line.yaml" in readme
    assert main(["check", str(LINE), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for gid, participants in report["global_transitions"].items():
        assert f"| {gid} | {', '.join(participants)} | {report['via'][gid]} |" in readme, gid
