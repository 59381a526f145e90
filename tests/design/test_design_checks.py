"""Every level of both cells passes every check; a substitution that breaks safeness is caught
and the error names the step and the library subnet; a busy resource place is a guard whose
contacts are reported, not failed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.design import RefinementError, check_design, refine
from plcnet.design.checks import check_net, guard_places
from plcnet.net.analysis import analyse
from plcnet.net.formats import load_net, save_net

ROOT = Path(__file__).resolve().parents[2]
CELLS = ROOT / "tests" / "data" / "cells"
# One busy robot carries the part CV1 -> MC1 -> MC2 -> CV2: three runs of operations share R.
TWO_MC_BUSY = CELLS / "two_mc_busy.yaml"
TWO_MC_FREE = CELLS / "two_mc.yaml"
FIRST_CONTACT = ["1", "2", "3", "1", "4", "5", "2"]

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


@pytest.fixture(scope="module")
def two_mc_busy():
    return refine(load_cell(TWO_MC_BUSY))


def test_a_busy_robot_shared_by_three_runs_passes_with_its_contacts_reported(two_mc_busy):
    assert guard_places(two_mc_busy.cell) == {"9": "R busy"}
    checks = {c.level: c for c in check_design(two_mc_busy)}
    for c in checks.values():
        assert c.passed and c.report.safe and c.problem() == "", c.level
    # The second part's loading marked R busy before the first part's unloading could start:
    # transition 6 waits, as a busy place is meant to make it.
    for level in ("conceptual", "local system"):
        check = checks[level]
        assert dict(check.guards) == {"9": "R busy"}
        (contact,) = check.contacts
        assert (contact.place, contact.transition, list(contact.path)) == ("9", "6", FIRST_CONTACT)
        assert contact.count >= 1
    # The detailed net keeps place 9 (a guard there too); R's idle place already orders the runs.
    assert dict(checks["detailed"].guards) == {"9": "R busy"} and checks["detailed"].contacts == ()
    # Machines' local nets and the task net have no busy place.
    assert checks["local R"].guards == () and checks["task"].guards == ()


def test_a_contact_on_a_place_that_is_no_guard_still_fails(two_mc_busy):
    unguarded = check_net("conceptual", two_mc_busy.conceptual)
    assert not unguarded.passed and unguarded.contacts == ()
    after = " ".join(FIRST_CONTACT)
    assert unguarded.problem() == f"not safe: firing '6' puts a second token into '9' after {after}"
    # Another cell's busy place, or a free place, does not make 9 a guard.
    other = check_net("conceptual", two_mc_busy.conceptual, guards={"10": "MC1 free", "42": "X busy"})
    assert dict(other.guards) == {"10": "MC1 free"}
    assert not other.report.safe and other.report.unsafe.place == "9"


def test_the_same_cell_with_a_free_robot_has_no_guards_and_no_contacts():
    design = refine(load_cell(TWO_MC_FREE))
    assert guard_places(design.cell) == {}
    for c in check_design(design):
        assert c.passed and c.guards == () and c.contacts == (), c.level


def test_the_paper_cell_is_unchanged_by_its_busy_robot_being_a_guard(paper):
    checks = {c.level: c for c in check_design(paper)}
    conceptual = checks["conceptual"]
    assert dict(conceptual.guards) == {"7": "R busy"}
    table1 = load_net(ROOT / "cells" / "paper" / "table1.yaml")
    assert {t.name: (t.input_places, t.output_places) for t in paper.conceptual.transitions} == {
        t.name: (t.input_places, t.output_places) for t in table1.transitions
    }
    plain = analyse(table1)  # no guards
    assert conceptual.report.states == plain.states == 12 and conceptual.report.edges == plain.edges
    assert all(c.passed and c.contacts == () for c in checks.values())


def test_plcnet_check_cell_text_shows_the_contacts_per_level(capsys):
    assert main(["check", str(TWO_MC_BUSY)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[-1] == "result: PASS"
    contact = [i for i, line in enumerate(lines) if "contacts on guard places" in line]
    assert [lines[i - 1].split(":")[0].strip() for i in contact] == ["conceptual", "local system"]
    line = lines[contact[0]].strip()
    assert line.startswith("contacts on guard places: 9 (R busy) - blocked by design (")
    assert line.endswith(f"the first after {' '.join(FIRST_CONTACT)}, firing 6)")
    assert "NO" not in out and "not safe" not in out


def test_plcnet_check_cell_json_has_contacts_per_level_and_every_contract_field(capsys):
    assert main(["check", str(TWO_MC_BUSY), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for field in ("places", "transitions", "states", "edges", "safe", "deadlocks", "live", "reversible"):
        assert field in out
    assert out["safe"] is True and out["passed"] is True and out["deadlocks"] == 0
    levels = {lvl["level"]: lvl for lvl in out["levels"]}
    for lvl in levels.values():
        assert {"net", "places", "states", "safe", "passed", "problem", "contacts", "guards"} <= set(lvl)
    (contact,) = levels["conceptual"]["contacts"]
    assert contact["place"] == "9" and contact["label"] == "R busy"
    assert contact["transition"] == "6" and contact["path"] == FIRST_CONTACT and contact["count"] >= 1
    assert levels["conceptual"]["guards"] == {"9": "R busy"}
    assert levels["local system"]["contacts"] == levels["conceptual"]["contacts"]
    assert levels["detailed"]["contacts"] == [] and levels["local R"]["contacts"] == []


def test_plcnet_check_of_a_plain_net_file_has_no_guards(two_mc_busy, tmp_path, capsys):
    path = tmp_path / "conceptual.yaml"
    save_net(two_mc_busy.conceptual, path)
    assert main(["check", str(path), "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["safe"] is False and out["contacts"] == []
    assert out["unsafe"] == {"path": FIRST_CONTACT, "transition": "6", "place": "9"}


def test_check_help_names_nets_and_cells(capsys):
    with pytest.raises(SystemExit):
        main(["check", "--help"])
    out = capsys.readouterr().out
    assert "NET_OR_CELL" in out and "cell file" in out


def test_a_pause_keeps_the_owner_conserved_while_the_part_waits(capsys):
    """One robot transfers the part twice in a row (S12 → S32 → S52): the conceptual net pauses at
    S32 (the robot is free meanwhile) and MC1's resource, still taken, counts its waiting place."""
    design = refine(load_cell(CELLS / "two_transfers.yaml"))
    checks = {c.level: c for c in check_design(design)}
    conceptual = checks["conceptual"]
    groups = {c.label: dict(c.weights) for c in conceptual.conservation}
    waiting = [p.name for p in design.conceptual.places if p.label.startswith("workpiece at S32 between")]
    assert waiting == ["12"] and groups["MC1 free"]["12"] == 1 and "12" not in groups["R free"]
    assert all(c.passed for c in checks.values()), {k: c.problem() for k, c in checks.items()}
    assert main(["check", str(CELLS / "two_transfers.yaml")]) == 0


@pytest.mark.parametrize("command", [["run", "--clock", "sim", "--no-record"], ["dbc"],
                                     ["emulate", "--clock", "sim", "--duration", "0.1", "--no-record"]])
def test_a_cell_whose_design_fails_is_one_line_and_exit_1_for_every_command(cell_dir, capsys, command):
    (cell_dir / "library" / "pick.yaml").write_text(UNSAFE_PICK, encoding="utf-8")
    cell_file = cell_dir / "robot_cell.yaml"
    cell_file.write_text((ROOT / "cells" / "robot_cell.yaml").read_text(encoding="utf-8"), encoding="utf-8")
    assert main([command[0], str(cell_file), *command[1:]]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"plcnet {command[0]}: {cell_file}: step 2: substituting place 'load.picking'")
