"""The rules themselves: what each says, where it is checked, and the run-time fault it prevents.

Every rule the emulated plant or the bus enforces that follows from the cell file alone is here,
checked when the cell is loaded; each error names its rule (`[rule home-position]`), and
docs/design.md ("The rule book") is this table for readers. Rules that depend on the run (a
command in the wrong state, a timeout) stay run-time faults.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Rule:
    id: str
    says: str
    checked: str  # the module that checks it
    prevents: str  # the run-time fault it would otherwise be


RULES: tuple[Rule, ...] = (
    Rule(
        "machine-name",
        "a machine's name is a DBC identifier (letters, digits, `_`), not `SYS` or `system`, and "
        "not another machine's name followed by `_DEV`",
        "plcnet.rulebook.cell_rules",
        "clashing frame or node names in the generated DBC; a controller `--node` cannot name",
    ),
    Rule(
        "heartbeat",
        "`system.heartbeat_ms` is above 0 and at most 65535 (the DBC cycle time carries it)",
        "plcnet.rulebook.cell_rules",
        "a heartbeat task that cannot be scheduled, a DBC that cannot be generated",
    ),
    Rule(
        "home-position",
        "only a robot has a `home`, and it is a robot position (under `positions:`), never a workplace",
        "plcnet.rulebook.cell_rules",
        "the robot starts inside a workplace: its owner refuses to run (`robot_in_workspace`)",
    ),
    Rule(
        "workplace-owner",
        "a workplace belongs to a conveyor or a machining center, and each of them owns exactly one",
        "plcnet.rulebook.cell_rules",
        "an emulated machine with no workplace (or two) to sense; a robot owning a workplace",
    ),
    Rule(
        "timing-key",
        "every timing key is one the machine's kind has (conveyor: carry_s; robot: move_s, "
        "approach_s, retreat_s, grip_s, release_s; machining center: clamp_s, unclamp_s, process_s)",
        "plcnet.rulebook.cell_rules (from plcnet.devices.vocabulary)",
        "`run` refusing a cell that `check` passed (`unknown timing`)",
    ),
    Rule(
        "fault-plan",
        "`faults:` is a fault plan the machine's kind understands (plcnet.devices.faults)",
        "plcnet.rulebook.cell_rules (from plcnet.devices.faults)",
        "the emulator refusing to start",
    ),
    Rule(
        "entry-exit",
        "the operation from the entry carries the workpiece in (its subtask commands `carry_in`), "
        "the one to the exit carries it out (`carry_out`), and no other operation does either",
        "plcnet.rulebook.library_rules",
        "a workpiece made out of nothing or lost in the middle of the cell; a belt refusing "
        "`carry_in` (`no_part`) or `carry_out` (`bad_target`)",
    ),
    Rule(
        "owner-role",
        "a role the subtask binds to the owner of `from` or `to` (`infer: {owner: ...}`) is played by "
        "that workplace's owner, also when named under `roles:`",
        "plcnet.rulebook.library_rules",
        "a machine asked to hold, clamp or carry a workpiece that is at another machine's workplace",
    ),
    Rule(
        "approach-needed",
        "a workplace a robot enters (the `from` or `to` of an operation a robot takes part in) names "
        "its `approach` position",
        "plcnet.rulebook.library_rules",
        "a robot with no position to enter the workplace from (`wrong_position`)",
    ),
    Rule(
        "role-kind",
        "each role of a subtask is played by a machine whose kind has every command and status "
        "signal the role's places use, through every refinement ('role taker needs a robot')",
        "plcnet.rulebook.library_rules (from plcnet.design.needs)",
        "a command the firmware does not have (`unknown_code`), a gate on a signal nobody reports",
    ),
    Rule(
        "operation-param",
        "an operation's params are parameters its subtask takes, each of its declared type (a robot "
        "position, a workplace with an approach, a whole number); a handover's two poses meet "
        "(`meets:`); every command's parameters are of the types machine_kinds.yaml gives",
        "plcnet.design.params",
        "a robot refusing a `move` or `approach` target (`bad_target`); a taker gripping air "
        "(`no_part`); a misspelled parameter silently ignored",
    ),
    Rule(
        "command-range",
        "every command a net sends fits the DBC signals that carry it (ranges and named values: "
        "`program` 0..255 in MC_Command.Program)",
        "plcnet.rulebook.bus_rules",
        "a frame that cannot be encoded in the middle of a run",
    ),
    Rule(
        "bus-layout",
        "the cell's DBC can be generated: node ids, names and position codes fit their signals",
        "plcnet.rulebook.bus_rules",
        "a controller that cannot open its bus",
    ),
)


def rule(rule_id: str) -> Rule:
    for candidate in RULES:
        if candidate.id == rule_id:
            return candidate
    raise KeyError(rule_id)
