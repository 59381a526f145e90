"""Every level of both cells passes every check; a substitution that breaks safeness is caught
and the error names the step and the library subnet."""

from __future__ import annotations

from pathlib import Path

import pytest

from plcnet.cell import load_cell
from plcnet.design import RefinementError, check_design, refine

ROOT = Path(__file__).resolve().parents[2]

UNSAFE_PICK = """
name: pick
label: a pick that can mark the gripping place twice
roles:
  actor: {}
params: [at]
places:
  approaching: {role: actor, refine: approach, with: {target: "{at}"}}
  watching: {role: actor, label: "{actor}: watch the part"}
  gripping: {role: actor, refine: grip}
  retreating: {role: actor, refine: retreat}
transitions:
  begin: {out: [approaching, watching]}
  approached: {in: [approaching], out: [gripping]}
  seen: {in: [watching], out: [gripping]}
  gripped: {in: [gripping], out: [retreating]}
  end: {in: [retreating]}
"""


@pytest.mark.parametrize("which", ["paper", "two_robots"])
def test_every_level_is_safe_live_deadlock_free_reversible_and_conserves_resources(which, request):
    design = request.getfixturevalue(which)
    checks = check_design(design)
    levels = [c.level for c in checks]
    assert levels[:3] == ["task", "conceptual", "detailed"]
    assert {lvl.removeprefix("local ") for lvl in levels[3:]} == set(design.local)
    for c in checks:
        r = c.report
        assert r.complete and r.safe and r.live and r.reversible and r.deadlocks == 0, c.level
        assert c.conservation and all(x.holds for x in c.conservation), c.level
        assert c.passed and c.problem() == ""


def test_every_refinement_step_was_rechecked(paper):
    assert [s.number for s in paper.steps] == [1, 2, 3]
    first = {s.library for s in paper.steps[0].substitutions}
    assert first == {"carry_in", "transfer", "process", "carry_out"}
    assert {s.library for s in paper.steps[2].substitutions} >= {"approach", "grip", "release"}
    for step in paper.steps:
        assert step.check.safe_and_live and step.check.report.states > 1


def test_busy_resource_conservation_is_a_weighted_invariant(paper):
    conceptual = next(c for c in check_design(paper) if c.level == "conceptual")
    busy = next(x for x in conceptual.conservation if x.label == "R busy")
    assert dict(busy.weights) == {"7": 1, "2": -1, "4": -1}
    assert busy.holds


def test_an_unsafe_library_subnet_is_caught_with_its_step(cell_dir):
    (cell_dir / "library" / "pick.yaml").write_text(UNSAFE_PICK, encoding="utf-8")
    cell_file = cell_dir / "robot_cell.yaml"
    cell_file.write_text((ROOT / "cells" / "robot_cell.yaml").read_text(encoding="utf-8"), encoding="utf-8")
    with pytest.raises(RefinementError) as caught:
        refine(load_cell(cell_file))
    error = caught.value
    assert error.step == 2
    assert error.substitution.library == "pick"
    assert error.substitution.place == "load.picking"
    assert not error.check.report.safe
    message = str(error)
    assert message.startswith("step 2: substituting place 'load.picking' (R) by library subnet 'pick'")
    assert "not safe" in message and "pick.yaml" in message


def test_a_subnet_that_cannot_finish_is_caught_as_not_live(cell_dir):
    pick = (cell_dir / "library" / "pick.yaml").read_text(encoding="utf-8")
    # the end of picking also waits for a place nothing ever marks
    broken = pick.replace("  end: {in: [retreating]}", "  end: {in: [retreating, never_marked]}")
    broken = broken.replace("  gripping: {role: actor, refine: grip}",
                            "  gripping: {role: actor, refine: grip}\n  never_marked: {role: actor}")
    assert broken.count("never_marked") == 2
    (cell_dir / "library" / "pick.yaml").write_text(broken, encoding="utf-8")
    cell_file = cell_dir / "robot_cell.yaml"
    cell_file.write_text((ROOT / "cells" / "robot_cell.yaml").read_text(encoding="utf-8"), encoding="utf-8")
    with pytest.raises(RefinementError) as caught:
        refine(load_cell(cell_file))
    assert (caught.value.step, caught.value.substitution.library) == (2, "pick")
    assert caught.value.check.report.safe and not caught.value.check.report.live
    assert "deadlock" in str(caught.value)


def test_every_signal_used_is_documented(paper, two_robots):
    doc = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    for design in (paper, two_robots):
        for net in design.local.values():
            for signal in net.signals:
                status = signal.partition(".")[2]
                documented = status if not status.startswith("at_") else "at_<position>"
                assert f".{documented}`" in doc, signal
