"""The generated coordinator table and the local nets (paper §4)."""

from __future__ import annotations

import re

from plcnet.design import COORDINATOR, DIRECT, SYSTEM
from plcnet.net.model import GateKind

PAPER_G = {
    "G1": ("system", "CV1"),
    "G2": ("system", "CV1", "R", "MC"),
    "G3": ("system", "R", "MC"),
    "G4": ("system", "R", "MC", "CV2"),
    "G5": ("system", "R", "CV2"),
    "G6": ("system", "CV2"),
    "G7": ("CV1", "R", "MC"),
    "G8": ("R", "MC"),
    "G9": ("R", "MC"),
}


def test_paper_cell_has_the_papers_global_transitions(paper):
    assert {g.gid: g.participants for g in paper.globals} == PAPER_G


def test_conceptual_globals_are_the_conceptual_transitions_in_order(paper):
    for k in range(1, 7):
        g = paper.global_transition(f"G{k}")
        assert g.part(SYSTEM) == str(k)
        assert g.label == paper.conceptual.transition(str(k)).label
    assert paper.global_transition("G2").label == "end of carrying in / start of loading"


def test_detailed_synchronizations_come_from_the_library_roles(paper):
    g7, g8, g9 = (paper.global_transition(g) for g in ("G7", "G8", "G9"))
    assert (g7.detailed, g7.label) == ("load.picked", "end of picking / start of placing")
    assert (g8.detailed, g8.label) == ("load.placed", "end of placing / start of clamping")
    assert (g9.detailed, g9.label) == ("unload.picked", "end of picking / start of placing")
    # CV1 leaves loading at the end of picking, MC leaves unloading at the end of picking.
    assert "CV1" not in paper.global_transition("G3").participants
    assert "MC" not in paper.global_transition("G5").participants


def test_via_rule(paper):
    via = {g.gid: g.via for g in paper.globals}
    assert all(via[f"G{k}"] == COORDINATOR for k in range(1, 8))
    assert via["G8"] == via["G9"] == DIRECT


def test_global_parts_exist_in_each_participants_local_net(paper, two_robots):
    for design in (paper, two_robots):
        assert set(design.local) == {SYSTEM, *design.cell.machine_names}
        for g in design.globals:
            for who, name in g.parts:
                assert name in design.local[who].transition_index, (g.gid, who, name)
        local_counts: dict[str, int] = {}
        for who, net in design.local.items():
            if who == SYSTEM:
                continue
            for t in net.transitions:
                local_counts[t.name] = local_counts.get(t.name, 0) + 1
        gids = {g.gid for g in design.globals}
        assert all(count == 1 or name in gids for name, count in local_counts.items())


def test_machine_nets_name_global_parts_by_gid(paper):
    names = set(paper.local["R"].transition_index)
    assert {"G2", "G3", "G4", "G5", "G7", "G8", "G9"} <= names
    assert "G1" not in names and "G6" not in names


def test_commands_sit_on_places_of_the_machine_that_executes_them(paper, two_robots):
    for design in (paper, two_robots):
        seen = 0
        for who, net in design.local.items():
            for place in net.places:
                for command in place.commands:
                    assert command.machine == who
                    seen += 1
        assert seen == sum(len(p.commands) for p in design.detailed.places) > 0


def test_commands_use_the_device_vocabulary(paper):
    codes = {c.code for p in paper.detailed.places for c in p.commands}
    assert codes == {"carry_in", "carry_out", "move", "approach", "retreat", "grip", "release", "home",
                     "clamp", "unclamp", "process"}
    targets = {c.param_dict["target"] for p in paper.detailed.places for c in p.commands
               if c.code in ("move", "approach")}
    assert targets == {"S11", "S12", "S31", "S32", "S42", "S41"}


def test_every_command_completes_by_an_external_done_gate(paper):
    net = paper.detailed
    for place in net.places:
        if not place.commands:
            continue
        machine = place.commands[0].machine
        after = [t for t in net.transitions if place.name in t.input_places]
        assert after
        for t in after:
            assert any(g.signal == f"{machine}.done" and g.kind is GateKind.EXTERNAL_PERMISSIVE
                       for g in t.gates), (place.name, t.name)


def test_gate_signals_are_machine_dot_signal(paper, two_robots):
    for design in (paper, two_robots):
        for net in design.local.values():
            for signal in net.signals:
                machine, _, status = signal.partition(".")
                assert machine in design.cell.machine_names
                assert re.fullmatch(r"[a-z_]+(S\d+|H\d+)?", status), signal


def test_interlocks_are_internal_gates_read_by_the_entering_machine(paper):
    robot = paper.local["R"]
    gates = {(g.signal, g.kind) for t in robot.transitions for g in t.gates}
    assert ("CV1.part_present", GateKind.INTERNAL_PERMISSIVE) in gates
    assert ("MC.vice_open", GateKind.INTERNAL_PERMISSIVE) in gates
    assert ("CV2.part_present", GateKind.INTERNAL_INHIBITIVE) in gates
    assert ("R.at_S31", GateKind.INTERNAL_PERMISSIVE) in gates


def test_robot_waits_for_requests_through_conflicting_transitions(paper):
    robot = paper.local["R"]
    (rule,) = robot.arbitration
    assert rule.transitions == ("G4", "G2")
    assert robot.initial_marking == {"R.idle"}


def test_second_cell_synchronizes_both_robots(two_robots):
    table = {g.gid: (g.participants, g.via, g.detailed) for g in two_robots.globals}
    assert table["G4"][0] == ("system", "R1", "R2", "MC", "CV2")
    assert table["G5"][0] == ("system", "R2", "CV2")  # the giver leaves the handover early
    robots_only = [g for g in two_robots.globals if g.participants == ("R1", "R2")]
    assert [g.detailed for g in robots_only] == ["hand_over.meet", "hand_over.taken", "hand_over.released"]
    assert all(g.via == DIRECT for g in robots_only)
    gids = [g.gid for g in two_robots.globals]
    assert gids == [f"G{i}" for i in range(1, len(gids) + 1)]


def test_role_variants_follow_the_bound_machines_commands(paper):
    owners = paper.owners
    load_target = sorted(p for p, o in owners.items() if p.startswith("load.") and o == "MC")
    assert load_target == ["load.ready", "load.receiving", "load.securing"]
    unload_target = [p for p, o in owners.items() if p.startswith("unload.") and o == "CV2"]
    assert unload_target == ["unload.waiting"]
    assert owners["load.holding"] == "CV1" and owners["unload.opening"] == "MC"
    commands = {p.name: p.commands for p in paper.detailed.places}
    assert [c.code for c in commands["load.securing"]] == ["clamp"]
    assert [c.code for c in commands["unload.opening"]] == ["unclamp"]
    assert commands["load.holding"] == ()
