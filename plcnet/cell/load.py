"""Reading and validating a cell file; every mistake is one line naming the file and the line."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from plcnet.cell.model import (
    BusTiming,
    Cell,
    Machine,
    MachineKind,
    Operation,
    ResourcePolarity,
    ResourceRule,
    SystemNode,
    Workplace,
)
from plcnet.errors import InputError
from plcnet.net.model import Arbitration
from plcnet.yamldoc import Node, parse, read_text

_TOP = {
    "name", "label", "system", "machines", "workplaces", "positions", "task", "arbitration",
    "library", "seed", "bus",
}
_MAX_BITRATE = 1_000_000  # classic CAN
_MAX_DATA_BITRATE = 8_000_000  # CAN FD's data phase (ISO 11898-2 SIC transceivers)
LONGEST_TIMING_S = 86_400.0  # no motion, process or carry of a cell takes a day
_MACHINE = {"kind", "node", "scan_ms", "timings", "home", "resource", "faults", "label"}
_TASK = {"entry", "exit", "operations"}
_OPERATION = {"name", "subtask", "from", "to", "at", "machines", "roles", "params", "label"}
_MAX_NODE_ID = 127  # CANopen-style 7-bit node ids


def is_cell_file(path: str | Path) -> bool:
    """A YAML file whose top level has `machines:` is a cell file, not a net file."""
    path = Path(path)
    if path.suffix.lower() not in (".yaml", ".yml"):
        return False
    try:
        root = parse(read_text(path), str(path))
    except InputError:
        return False
    return root.is_mapping and any(key == "machines" for key, _ in root.items())


def load_cell(path: str | Path) -> Cell:
    return parse_cell(read_text(path), str(path))


def parse_cell(text: str, file: str) -> Cell:
    root = parse(text, file)
    if root.is_mapping and "transitions" in dict(root.items()) and "machines" not in dict(root.items()):
        raise root.error("this is a net file, not a cell file (a cell has 'machines' and a 'task')")
    top = root.mapping(_TOP)
    for key in ("name", "machines", "task"):
        if key not in top:
            raise root.error(f"a cell needs {key!r}")
    names: dict[str, Node] = {}

    def claim(name: str, node: Node) -> None:
        if name in names:
            raise node.error(f"duplicate name {name!r} (already used at line {names[name].where})")
        names[name] = node

    system = _system(top["system"]) if "system" in top else SystemNode()
    machines = [_machine(name, node) for name, node in top["machines"].items()]
    if not machines:
        raise top["machines"].error("a cell needs at least one machine")
    machine_nodes = dict(top["machines"].items())
    node_ids: dict[int, str] = {system.node: "system"}
    for machine in machines:
        claim(machine.name, machine_nodes[machine.name])
        if machine.node in node_ids:
            raise machine_nodes[machine.name].error(
                f"machine {machine.name!r}: node id {machine.node} already used by "
                f"{node_ids[machine.node]}"
            )
        node_ids[machine.node] = machine.name
    machine_names = {m.name for m in machines}

    positions: list[tuple[str, str]] = []
    meets: dict[str, tuple[str, Node]] = {}
    if "positions" in top:
        for name, node in top["positions"].items():
            claim(name, node)
            label, partner = _position(name, node)
            positions.append((name, label))
            if partner is not None:
                meets[name] = partner
    position_names = {name for name, _ in positions}
    meeting_points = _meeting_points([name for name, _ in positions], meets)

    workplaces: list[Workplace] = []
    if "workplaces" in top:
        for name, node in top["workplaces"].items():
            claim(name, node)
            fields = node.mapping({"machine", "approach", "label"})
            if "machine" not in fields:
                raise node.error(f"workplace {name!r} needs 'machine'")
            owner = fields["machine"].text()
            if owner not in machine_names:
                raise fields["machine"].error(f"workplace {name!r}: unknown machine {owner!r}")
            approach = fields["approach"].text() if "approach" in fields else None
            if approach is not None and approach not in position_names:
                raise fields["approach"].error(f"workplace {name!r}: unknown position {approach!r}")
            label = fields["label"].text() if "label" in fields else ""
            workplaces.append(Workplace(name, owner, approach, label))

    for machine in machines:
        if machine.home is not None and machine.home not in position_names | {
            w.name for w in workplaces
        }:
            raise machine_nodes[machine.name].error(
                f"machine {machine.name!r}: unknown home position {machine.home!r}"
            )

    task = top["task"].mapping(_TASK)
    entry = task["entry"].text() if "entry" in task else "entry"
    exit_ = task["exit"].text() if "exit" in task else "exit"
    if "operations" not in task:
        raise top["task"].error("the task needs 'operations'")
    states = {w.name for w in workplaces} | {entry, exit_}
    operations = [
        _operation(node, machine_names, states) for node in task["operations"].sequence()
    ]
    op_nodes = task["operations"].sequence()
    if not op_nodes:
        raise task["operations"].error("the task has no operations")
    for operation, node in zip(operations, op_nodes, strict=True):
        claim(operation.name, node)
    _check_flow(operations, op_nodes, entry, exit_)

    rules = _rules(top["arbitration"], machine_names, operations) if "arbitration" in top else []
    return Cell(
        name=top["name"].text(),
        machines=tuple(machines),
        workplaces=tuple(workplaces),
        positions=tuple(positions),
        operations=tuple(operations),
        entry=entry,
        exit=exit_,
        arbitration=tuple(rules),
        system=system,
        bus=_bus(top["bus"]) if "bus" in top else BusTiming(),
        library=top["library"].text() if "library" in top else None,
        seed=top["seed"].integer() if "seed" in top else 0,
        label=top["label"].text() if "label" in top else "",
        file=file,
        meeting_points=meeting_points,
    )


def _position(name: str, node: Node) -> tuple[str, tuple[str, Node] | None]:
    """A position entry: its label, or `{label: ..., meets: OTHER}` (the partner and its node)."""
    if not node.is_mapping:
        return ("" if node.value() is None else node.text()), None
    fields = node.mapping({"label", "meets"})
    label = fields["label"].text() if "label" in fields else ""
    if "meets" not in fields:
        return label, None
    return label, (fields["meets"].text(), fields["meets"])


def _meeting_points(
    names: list[str], meets: dict[str, tuple[str, Node]]
) -> tuple[tuple[str, str], ...]:
    """The symmetric `meets` relation as pairs, file order; each position meets at most one other."""
    partner: dict[str, str] = {}
    for name in names:
        if name not in meets:
            continue
        other, node = meets[name]
        if other == name:
            raise node.error(f"position {name!r} meets itself")
        if other not in names:
            raise node.error(f"position {name!r} meets {other!r}, which is not a robot position")
        if other in meets and meets[other][0] != name:
            raise node.error(
                f"position {name!r} meets {other!r}, but {other!r} meets {meets[other][0]!r}"
            )
        for one, two in ((name, other), (other, name)):
            if partner.get(one, two) != two:
                raise node.error(
                    f"position {name!r} meets {other!r}, but {one!r} already meets {partner[one]!r}"
                )
            partner[one] = two
    pairs: list[tuple[str, str]] = []
    for name in names:
        if name in partner and (partner[name], name) not in pairs:
            pairs.append((name, partner[name]))
    return tuple(pairs)


def _system(node: Node) -> SystemNode:
    fields = node.mapping({"node", "scan_ms", "heartbeat_ms"})
    system = SystemNode(
        node=fields["node"].integer() if "node" in fields else 1,
        scan_ms=fields["scan_ms"].number() if "scan_ms" in fields else 10.0,
        heartbeat_ms=fields["heartbeat_ms"].number() if "heartbeat_ms" in fields else 100.0,
    )
    _check_node_id(system.node, node, "system")
    _check_cycle(system.scan_ms, node, "system")
    return system


def parse_bus(text: str, file: str) -> BusTiming:
    """The `bus:` of a cell file's text alone, by the same rules (the default without one): what a
    recording's attached cell file says of its bus, without loading the rest of the cell."""
    root = parse(text, file)
    top = dict(root.items()) if root.is_mapping else {}
    return _bus(top["bus"]) if "bus" in top else BusTiming()


def _bus(node: Node) -> BusTiming:
    fields = node.mapping({"bitrate", "data_bitrate"})
    bitrate = BusTiming.bitrate
    if "bitrate" in fields:
        bitrate = fields["bitrate"].integer()
        if not 0 <= bitrate <= _MAX_BITRATE:
            raise fields["bitrate"].error(
                f"bus: bitrate {bitrate} outside 0..{_MAX_BITRATE} bit/s (0: ideal wire)")
    if "data_bitrate" not in fields:
        return BusTiming(bitrate)
    where = fields["data_bitrate"]
    data_bitrate = where.integer()
    if bitrate == 0:
        raise where.error("bus: data_bitrate needs a bitrate (an ideal wire, bitrate 0, has no phases)")
    if not bitrate <= data_bitrate <= _MAX_DATA_BITRATE:
        raise where.error(f"bus: data_bitrate {data_bitrate} outside {bitrate}..{_MAX_DATA_BITRATE} "
                          f"bit/s (CAN FD's data phase: at least the bitrate)")
    return BusTiming(bitrate, data_bitrate)


def _check_node_id(node_id: int, node: Node, who: str) -> None:
    if not 1 <= node_id <= _MAX_NODE_ID:
        raise node.error(f"{who}: node id {node_id} outside 1..{_MAX_NODE_ID}")


def _check_cycle(scan_ms: float, node: Node, who: str) -> None:
    if not 0 < scan_ms <= 1000:
        raise node.error(f"{who}: scan_ms {scan_ms} outside (0, 1000]")


def _machine(name: str, node: Node) -> Machine:
    fields = node.mapping(_MACHINE)
    for key in ("kind", "node"):
        if key not in fields:
            raise node.error(f"machine {name!r} needs {key!r}")
    kind_text = fields["kind"].text()
    try:
        kind = MachineKind(kind_text)
    except ValueError:
        choices = ", ".join(k.value for k in MachineKind)
        raise fields["kind"].error(f"machine {name!r}: unknown kind {kind_text!r} ({choices})") from None
    node_id = fields["node"].integer()
    _check_node_id(node_id, fields["node"], f"machine {name!r}")
    scan_ms = fields["scan_ms"].number() if "scan_ms" in fields else 10.0
    _check_cycle(scan_ms, fields.get("scan_ms", node), f"machine {name!r}")
    timings: list[tuple[str, float]] = []
    if "timings" in fields:
        for key, value in fields["timings"].items():
            seconds = value.number()
            if seconds < 0:
                raise value.error(f"machine {name!r}: negative timing {key!r}")
            if seconds > LONGEST_TIMING_S:  # a slip of the exponent: the cell would never finish
                raise value.error(f"machine {name!r}: timing {key!r} of {seconds:g} s is longer than a day "
                                  f"({LONGEST_TIMING_S:g} s)")
            timings.append((key, seconds))
    resource = ResourcePolarity.FREE
    if "resource" in fields:
        try:
            resource = ResourcePolarity(fields["resource"].text())
        except ValueError:
            raise fields["resource"].error("resource must be 'free' or 'busy'") from None
    faults: tuple[tuple[str, Any], ...] = ()
    if "faults" in fields:
        raw = fields["faults"].value()
        if not isinstance(raw, dict):
            raise fields["faults"].error(f"machine {name!r}: faults must be a mapping")
        faults = tuple(sorted((str(k), _freeze(v)) for k, v in raw.items()))
    return Machine(
        name=name,
        kind=kind,
        node=node_id,
        scan_ms=scan_ms,
        timings=tuple(timings),
        home=fields["home"].text() if "home" in fields else None,
        resource=resource,
        faults=faults,
        label=fields["label"].text() if "label" in fields else "",
        where=node.key_where,
    )


def _freeze(value: Any) -> Any:
    if isinstance(value, dict):
        return tuple(sorted((str(k), _freeze(v)) for k, v in value.items()))
    if isinstance(value, list):
        return tuple(_freeze(v) for v in value)
    return value


def _operation(node: Node, machine_names: set[str], states: set[str]) -> Operation:
    fields = node.mapping(_OPERATION)
    for key in ("name", "subtask"):
        if key not in fields:
            raise node.error(f"an operation needs {key!r}")
    name = fields["name"].text()
    if "at" in fields:
        if "from" in fields or "to" in fields:
            raise fields["at"].error(f"operation {name!r}: 'at' excludes 'from' and 'to'")
        source = target = fields["at"].text()
        where = fields["at"]
    else:
        for key in ("from", "to"):
            if key not in fields:
                raise node.error(f"operation {name!r} needs 'from' and 'to' (or 'at')")
        source, target = fields["from"].text(), fields["to"].text()
        where = fields["to"]
    for state in (source, target):
        if state not in states:
            raise where.error(f"operation {name!r}: unknown position {state!r}")
    if "machines" not in fields or not fields["machines"].sequence():
        raise node.error(f"operation {name!r} uses no machine")
    machines = []
    for item in fields["machines"].sequence():
        machine = item.text()
        if machine not in machine_names:
            raise item.error(f"operation {name!r}: unknown machine {machine!r}")
        if machine in machines:
            raise item.error(f"operation {name!r}: machine {machine!r} listed twice")
        machines.append(machine)
    roles: list[tuple[str, str]] = []
    if "roles" in fields:
        for role, value in fields["roles"].items():
            machine = value.text()
            if machine not in machines:
                raise value.error(
                    f"operation {name!r}: role {role!r} names {machine!r}, not one of its machines"
                )
            roles.append((role, machine))
    params: tuple[tuple[str, Any], ...] = ()
    param_where: tuple[tuple[str, str], ...] = ()
    if "params" in fields:
        raw = fields["params"].value()
        if not isinstance(raw, dict):
            raise fields["params"].error(f"operation {name!r}: params must be a mapping")
        params = tuple(sorted((str(k), _freeze(v)) for k, v in raw.items()))
        param_where = tuple((key, value.where) for key, value in fields["params"].items())
    return Operation(
        name=name,
        subtask=fields["subtask"].text(),
        source=source,
        target=target,
        machines=tuple(machines),
        roles=tuple(roles),
        params=params,
        label=fields["label"].text() if "label" in fields else "",
        where=node.where,
        param_where=param_where,
    )


def _check_flow(operations: list[Operation], nodes: list[Node], entry: str, exit_: str) -> None:
    """The operations must walk the workpiece from entry to exit, never back to a state it left.

    The only intended return is exit → entry (the next workpiece); any other revisit is a cycle.
    """
    if not operations:
        raise InputError("the task has no operations")
    position = entry
    visited = {entry}
    for operation, node in zip(operations, nodes, strict=True):
        if operation.source != position:
            raise node.error(
                f"operation {operation.name!r} starts at {operation.source!r}, but the workpiece "
                f"is at {position!r}"
            )
        if operation.target != operation.source:
            if operation.target in visited:
                raise node.error(
                    f"operation {operation.name!r} returns the workpiece to {operation.target!r}: "
                    "a cycle in the positional states"
                )
            visited.add(operation.target)
        position = operation.target
    if position != exit_:
        raise nodes[-1].error(f"the task ends at {position!r}, not at the exit {exit_!r}")


def _rules(node: Node, machines: set[str], operations: list[Operation]) -> list[ResourceRule]:
    op_names = {op.name for op in operations}
    rules: list[ResourceRule] = []
    for machine, rule_node in node.items():
        if machine not in machines:
            raise rule_node.error(f"arbitration for unknown machine {machine!r}")
        fields = rule_node.mapping({"rule", "operations"})
        rule_text = fields["rule"].text() if "rule" in fields else "order"
        try:
            rule = Arbitration(rule_text)
        except ValueError:
            choices = ", ".join(a.value for a in Arbitration)
            raise fields["rule"].error(f"unknown arbitration rule {rule_text!r} ({choices})") from None
        names = []
        for item in fields["operations"].sequence() if "operations" in fields else []:
            if item.text() not in op_names:
                raise item.error(f"arbitration for {machine!r}: unknown operation {item.text()!r}")
            names.append(item.text())
        using = [op.name for op in operations if machine in op.machines]
        if not names:
            names = using
        for name in names:
            if name not in using:
                raise rule_node.error(f"arbitration for {machine!r}: {name!r} does not use it")
        rules.append(ResourceRule(machine, rule, tuple(names)))
    return rules
