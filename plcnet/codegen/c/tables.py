"""One controller's tables for the C runtime (plan.c, plan_limits.h), read off the Python controller.

The controller is built exactly as a run builds it (`plcnet.control.build`), and every number the
tables hold is taken from it or from the objects it is made of (its net's arbitration, the same
`Arbiter` its engine builds; its protocol sides, its conformance invariants, its timings), so the
generated program decides as the Python controller does: the tables are not a second derivation
of the plan.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from cantools.database.can import Database, Message, Signal

from plcnet.cell.participants import SYSTEM, Via
from plcnet.clock import Scheduler, SimClock
from plcnet.codegen.c.codec import c_string
from plcnet.control.build import build_controller, controller_port
from plcnet.control.machine import MachineController
from plcnet.control.node import ControllerNode
from plcnet.control.plan import CellPlan
from plcnet.control.protocol import CoordinatorSide
from plcnet.control.stepping import StepBus
from plcnet.control.system import SystemController
from plcnet.errors import InputError
from plcnet.fieldbus import RESET_CODE, Function, bus_node, controller_node, message_name, system_message
from plcnet.fieldbus.e2e import COUNTER, CRC
from plcnet.fieldbus.signals import COMPLEMENTS, STATES, command_signals, position_names, snake
from plcnet.net.arbitration import Arbiter
from plcnet.net.model import Net

NOT_FLAGS = frozenset({"State", "Code", "Seq", "Error", "Position", COUNTER, CRC})


def hexfloat(value: float) -> str:
    """The exact C literal of a Python float."""
    return float(value).hex()


@dataclass
class Tables:
    """plan.c and plan_limits.h of one controller."""

    name: str
    source: str
    limits: dict[str, int]  # the sizes its tables need (plan_limits.h holds the cell's largest)
    lateness: tuple[float, float]  # its heartbeat's Lateness signal: scale, offset


class _Names:
    """The controller's signal names, numbered in the order they are first met."""

    def __init__(self) -> None:
        self.index: dict[str, int] = {}

    def __call__(self, name: str) -> int:
        return self.index.setdefault(name, len(self.index))


def _bits(indices: list[int], words: int) -> str:
    w = [0] * words
    for i in indices:
        w[i // 64] |= 1 << (i % 64)
    return "{{" + ", ".join(f"0x{x:016X}u" for x in w) + "}}"


def _raw(signal: Signal, value: Any) -> int:
    if isinstance(value, str):
        return int(signal.conversion.choice_to_number(value))
    return int(signal.conversion.numeric_scaled_to_raw(value))


def command_raw(database: Database, name: str, code: str, params: dict[str, Any]) -> list[int]:
    """The raw signal values of a Command frame of controller `name` (Seq, Counter, CRC 0),
    checked by cantools as the Python endpoint encodes it."""
    message = database.get_message_by_name(message_name(controller_node(name), Function.COMMAND))
    values: dict[str, Any] = {s.name: _default(s) for s in message.signals}
    values.update(command_signals(code, params, 1))
    values[COUNTER] = values[CRC] = 0
    try:
        message.encode(values, strict=True)
    except Exception as exc:
        raise InputError(f"{message.name}: command {code} {params} cannot be encoded: {exc}") from exc
    values["Seq"] = 0
    return [_raw(s, values[s.name]) for s in message.signals]


def _default(signal: Signal) -> Any:
    if signal.initial is not None:
        return signal.initial
    value = signal.conversion.raw_to_scaled(0, decode_choices=False)
    if signal.minimum is not None and value < signal.minimum:
        value = signal.minimum
    if signal.maximum is not None and value > signal.maximum:
        value = signal.maximum
    return value


def _flag_raw(signal: Signal, target: int) -> int:
    """The raw value a Status signal decodes to the integer `target` from (a flag), else -1."""
    conversion = signal.conversion
    scale, offset = conversion.scale, conversion.offset
    if not scale:
        return -1
    raw = (target - offset) / scale
    if raw != math.floor(raw) or raw < 0 or raw >= 1 << signal.length:
        return -1
    raw = int(raw)
    if signal.choices and raw in signal.choices:
        return -1  # it decodes to a name, not a number
    value = conversion.raw_to_scaled(raw, decode_choices=False)
    if isinstance(value, bool) or not isinstance(value, int) or value != target:
        return -1
    return raw


def _choice_of(signal: Signal | None, name: str) -> int:
    if signal is None or not signal.choices:
        return -1
    for value, choice in signal.choices.items():
        if str(choice) == name:
            return int(value)
    return -1


def _status_entry(
    out: list[str], index: int, machine: str, message: Message, message_index: int,
    positions: tuple[str, ...], names: _Names, sizes: list[int],
) -> str:
    """A plc_status initializer for one machine's Status (and the arrays it points to)."""
    by_name = {s.name: s for s in message.signals}
    order = [s.name for s in message.signals]
    decoded = message.decode(bytes(message.length), decode_choices=False)  # the dict's key order
    keys = [k for k in decoded if k not in (COUNTER, CRC)]
    state = by_name.get("State")
    state_raw = [_choice_of(state, s) for s in STATES]
    state_name = [names(f"{machine}.{s}") for s in STATES]
    flags = []
    flag_signals = 0
    for key in keys:
        if key in NOT_FLAGS:
            continue
        signal = by_name[key]
        raw0, raw1 = _flag_raw(signal, 0), _flag_raw(signal, 1)
        if raw0 < 0 and raw1 < 0:
            continue
        flag = names(f"{machine}.{snake(key)}")
        complement = names(f"{machine}.{COMPLEMENTS[key]}") if key in COMPLEMENTS else -1
        flags.append(f"{{{order.index(key)}, {raw0}, {raw1}, {flag}, {complement}}}")
        flag_signals += 1 if complement < 0 else 2
    at, extra = [], []
    position = by_name.get("Position")
    if position is not None:
        for place in positions:
            at.append(f"{{{_choice_of(position, place)}, {names(f'{machine}.at_{place}')}}}")
        for value, choice in sorted((position.choices or {}).items()):
            if str(choice) not in positions and str(choice) != "none":
                extra.append(f"{{{int(value)}, {names(f'{machine}.at_{choice}')}}}")
        for value in _unnamed_values(position):  # decoded as the number: `at_<n>`, as Python names it
            extra.append(f"{{{value}, {names(f'{machine}.at_{value}')}}}")

    def array(kind: str, rows: list[str], suffix: str) -> str:
        if not rows:
            return "NULL"
        out.append(f"static const {kind} status_{index}_{suffix}[] = {{{', '.join(rows)}}};")
        return f"status_{index}_{suffix}"

    flags_name = array("plc_flag", flags, "flags")
    at_name = array("plc_at", at, "at")
    extra_name = array("plc_at", extra, "extra")

    def sig(name: str) -> int:
        return order.index(name) if name in order else -1

    if "State" not in order or "Seq" not in order:
        raise InputError(f"{message.name}: a Status needs State and Seq signals")
    sizes.append(len(STATES) + flag_signals + len(at) + min(1, len(extra)))  # one `where` at a time
    return (f"{{{message_index}, {sig('State')}, {sig('Seq')}, {sig('Error')}, {sig('Position')}, "
            f"{sig('Moving')}, {{{', '.join(map(str, state_raw))}}}, {{{', '.join(map(str, state_name))}}}, "
            f"{len(flags)}, {flags_name}, {len(at)}, {at_name}, {len(extra)}, {extra_name}}}")


UNNAMED_BITS_MAX = 8  # a wider Position gets no `at_<n>` signals for values its choices do not name


def _unnamed_values(signal: Signal) -> list[int]:
    """The raw values of an integer Position (unscaled, at most `UNNAMED_BITS_MAX` bits) that
    none of its choices names: cantools decodes them as the number itself."""
    conversion = signal.conversion
    plain = not conversion.is_float and (conversion.scale, conversion.offset) == (1, 0)
    if signal.length > UNNAMED_BITS_MAX or not plain:
        return []
    low = -(1 << (signal.length - 1)) if signal.is_signed else 0
    high = (1 << (signal.length - 1)) - 1 if signal.is_signed else (1 << signal.length) - 1
    named = {int(v) for v in (signal.choices or {})}
    return [v for v in range(low, high + 1) if v not in named]


def build_node(plan: CellPlan, database: Database, name: str) -> ControllerNode:
    """Controller `name` as a run builds it (never started: only read)."""
    port = controller_port(database, name, StepBus())
    return build_controller(plan, name, port, Scheduler(SimClock()))


def controller_tables(plan: CellPlan, database: Database, name: str, transform: Any = None) -> Tables:
    """The tables of controller `name`. `transform`, if given, may change the transition rows
    before they are written (a test's deliberately altered controller)."""
    node = build_node(plan, database, name)
    try:
        return _tables(plan, database, name, node, transform)
    finally:
        node.port.bus.shutdown()


def _tables(plan: CellPlan, database: Database, name: str, node: ControllerNode, transform: Any) -> Tables:
    net: Net = node.me.net
    messages = list(database.messages)
    msg_index = {m.name: i for i, m in enumerate(messages)}
    places = [p.name for p in net.places]
    pindex = net.place_index
    words = max(1, (len(places) + 63) // 64)
    arbiter = Arbiter(net)
    transitions = [net.transitions[j] for j in arbiter.order]
    number = {t.name: k for k, t in enumerate(transitions)}
    names = _Names()
    out: list[str] = [f"/* Controller {name} of cell {plan.cell.name}: generated by plcnet codegen. */",
                      '#include "plc.h"', ""]

    # -- the net ---------------------------------------------------------------------------
    is_system = name == SYSTEM
    command_rows: dict[int, list[list[int]]] = {}
    rows = []
    for k, t in enumerate(transitions):
        pre = [pindex[p] for p in t.input_places]
        post = [pindex[p] for p in t.output_places]
        out_only = [i for i in post if i not in pre]
        touch = sorted(set(pre) | set(post))
        flip = sorted(set(pre) ^ set(post))
        gates = [(names(g.signal), int(g.kind.internal), int(not g.kind.permissive)) for g in t.gates]
        marked = [i for i in range(len(places)) if i in out_only]
        commands = []
        if not is_system:
            for i in marked:
                for command in net.places[i].commands:
                    if command.machine == name:
                        commands.append(command_raw(database, name, command.code, dict(command.params)))
        command_rows[k] = commands
        rows.append({"name": t.name, "pre": pre, "out_only": out_only, "touch": touch, "flip": flip,
                     "gates": gates})
    if transform is not None:
        transform(rows)
    for k, row in enumerate(rows):
        if row["gates"]:
            body = ", ".join(f"{{{s}, {i}, {stop}}}" for s, i, stop in row["gates"])
            out.append(f"static const plc_gate gates_{k}[] = {{{body}}};")
        for c, raw in enumerate(command_rows[k]):
            out.append(f"static const int64_t command_{k}_{c}[PLC_MAXSIG] = {{{', '.join(map(str, raw))}}};")
        if command_rows[k]:
            refs = ", ".join(f"command_{k}_{c}" for c in range(len(command_rows[k])))
            out.append(f"static const int64_t *const commands_{k}[] = {{{refs}}};")
    out.append("static const plc_transition transitions[] = {")
    for k, row in enumerate(rows):
        out.append(
            f"    {{{c_string(row['name'])}, {_bits(row['pre'], words)}, {_bits(row['out_only'], words)}, "
            f"{_bits(row['touch'], words)}, {_bits(row['flip'], words)}, {len(row['gates'])}, "
            f"{f'gates_{k}' if row['gates'] else 'NULL'}, {len(command_rows[k])}, "
            f"{f'commands_{k}' if command_rows[k] else 'NULL'}}},")
    out.append("};")
    out.append(f"static const char *const place_names[] = {{{', '.join(map(c_string, places))}}};")
    rotations = arbiter._blocks  # each rotation's block of transition numbers
    if rotations:
        out.append(f"static const int rotation_base[] = {{{', '.join(str(b.base) for b in rotations)}}};")
        sizes = ", ".join(str(len(b.members)) for b in rotations)
        out.append(f"static const int rotation_size[] = {{{sizes}}};")
    invariants = node.conformance.invariants
    for i, inv in enumerate(invariants):
        terms = sorted((pindex[p], w) for p, w in inv.as_dict().items())
        out.append(f"static const int16_t inv_places_{i}[] = {{{', '.join(str(p) for p, _ in terms)}}};")
        out.append(f"static const int32_t inv_weights_{i}[] = {{{', '.join(str(w) for _, w in terms)}}};")
    if invariants:
        out.append("static const plc_invariant invariants[] = {" + ", ".join(
            f"{{{len(inv.as_dict())}, inv_places_{i}, inv_weights_{i}, {inv.value}}}"
            for i, inv in enumerate(invariants)) + "};")

    # -- what it reads and sends -----------------------------------------------------------
    sender = bus_node(name)
    heartbeat = msg_index[message_name(sender, Function.HEARTBEAT)]
    fault = msg_index[message_name(sender, Function.FAULT)]
    reads = sorted(database.get_message_by_name(m).frame_id for m in node.reads())
    out.append(f"static const uint32_t reads[] = {{{', '.join(f'0x{i:03X}u' for i in reads)}}};")

    status_rows: list[str] = []
    status_sizes: list[int] = []  # the most gate signals each Status can mean at once
    own_status = -1
    done_signal = -1
    machines: list[str] = []
    globals_rows = []
    specs = list(plan.globals)
    gindex = {g.gid: i for i, g in enumerate(specs)}
    fields: dict[str, str] = {}
    if isinstance(node, MachineController):
        positions = position_names(plan.cell)
        read = {name} | {g.signal.split(".", 1)[0] for t in net.transitions for g in t.gates}
        status_machines = [m for m in plan.cell.machine_names if m in read]
        for s, machine in enumerate(status_machines):
            status_name = message_name(machine, Function.STATUS)
            status_rows.append(_status_entry(out, s, machine, database.get_message_by_name(status_name),
                                             msg_index[status_name], positions, names, status_sizes))
            if machine == name:
                own_status = s
        done_signal = names(f"{name}.done")
        participant = node.participant
        roles = ("participant", "initiator", "responder")
        for spec in specs:
            part = participant.parts.get(spec.gid)
            role = -1 if part is None else roles.index(participant.role(spec.gid))
            peer = plan.controller(participant.peer(spec.gid)).node_id if part is not None and (
                spec.via is not Via.COORDINATOR) else 0
            conflicts = sum(1 << gindex[o] for o in participant.conflicts.get(spec.gid, ()))
            globals_rows.append((spec, -1 if part is None else number[part], role, peer, conflicts,
                                 0, -1, 0, [0]))
        machines = [c.name for c in plan.controllers if c.name not in (name, SYSTEM)]
        peer_sync = [msg_index.get(message_name(controller_node(p), Function.SYNC), -1) for p in machines]
        command_message = database.get_message_by_name(message_name(controller_node(name), Function.COMMAND))
        order = [s.name for s in command_message.signals]
        reset = command_raw(database, name, RESET_CODE, {})
        out.append(f"static const int64_t reset_command[PLC_MAXSIG] = {{{', '.join(map(str, reset))}}};")
        out.append(f"static const int peer_sync[] = {{{', '.join(map(str, peer_sync)) or '-1'}}};")
        fields.update({
            "msg_command": str(msg_index[command_message.name]),
            "msg_report": str(msg_index[message_name(controller_node(name), Function.REPORT)]),
            "msg_sync": str(msg_index[message_name(controller_node(name), Function.SYNC)]),
            "command_seq_sig": str(order.index("Seq")),
            "command_code_sig": str(order.index("Code")),
            "reset_command": "reset_command",
            "peer_sync": "peer_sync",
            "retry_s": hexfloat(node.retry_s),
            "command_timeout_s": hexfloat(node.command_timeout_s),
            "device_silence_s": hexfloat(node.device_silence_s),
        })
    else:
        assert isinstance(node, SystemController)
        coordinator: CoordinatorSide = node.coordinator
        machines = list(node.machines)
        for spec in specs:
            coordinated = spec.gid in coordinator.specs
            mask = sum(1 << machines.index(m) for m in spec.machines if m in machines)
            system_part = number[spec.part(SYSTEM)] if SYSTEM in spec.participants else -1
            conflict = 0
            drop = [0] * max(1, len(machines))
            if coordinated:
                for o, other in enumerate(specs):
                    if other.gid in coordinator.specs and coordinator.conflict(spec.gid, other.gid):
                        conflict |= 1 << o
                for participant in spec.participants:
                    if participant in machines:
                        for other in coordinator.conflicts.get(participant, {}).get(spec.gid, ()):
                            drop[machines.index(participant)] |= 1 << gindex[other]
            globals_rows.append((spec, -1, -1, 0, 0, mask, system_part, conflict, drop))
        nodes = [plan.controller(m).node_id for m in machines]
        out.append(f"static const int machine_node[] = {{{', '.join(map(str, nodes))}}};")
        for kind, function in (("heartbeat", Function.HEARTBEAT), ("report", Function.REPORT),
                               ("fault", Function.FAULT)):
            ids = [str(msg_index[message_name(controller_node(m), function)]) for m in machines]
            out.append(f"static const int machine_{kind}[] = {{{', '.join(ids)}}};")
            fields[f"machine_{kind}"] = f"machine_{kind}"
        fields.update({
            "machine_node": "machine_node",
            "msg_fire": str(msg_index[system_message(Function.FIRE)]),
            "msg_resync": str(msg_index[system_message(Function.RESYNC)]),
        })
    if machines:
        out.append(f"static const char *const machines[] = {{{', '.join(map(c_string, machines))}}};")
    nmachines_max = max(1, len(machines))
    if status_rows:
        out.append("static const plc_status status[] = {" + ", ".join(status_rows) + "};")
    out.append("static const plc_global globals[] = {")
    for spec, part, role, peer, conflicts, mask, system_part, conflict, drop in globals_rows:
        drops = ", ".join(f"0x{d:X}u" for d in (drop + [0] * nmachines_max)[:nmachines_max])
        out.append(f"    {{{c_string(spec.gid)}, {spec.number}, {int(spec.via is Via.COORDINATOR)}, {part}, "
                   f"{role}, {peer}, 0x{conflicts:X}u, 0x{mask:X}u, {system_part}, 0x{conflict:X}u, "
                   f"{{{drops}}}}},")
    if not globals_rows:
        out.append("    {NULL, 0, 0, -1, -1, 0, 0, 0, -1, 0, {0}},")
    out.append("};")
    by_gid = sorted(range(len(specs)), key=lambda g: specs[g].gid)
    out.append(f"static const int globals_by_gid[] = {{{', '.join(map(str, by_gid)) or '0'}}};")
    signal_names = list(names.index)
    if signal_names:
        out.append(f"static const char *const signal_names[] = {{{', '.join(map(c_string, signal_names))}}};")

    initial = [pindex[p] for p in net.initial_marking]
    fire_in = msg_index[system_message(Function.FIRE)]
    release_in = msg_index[system_message(Function.RELEASE)]
    resync_in = msg_index[system_message(Function.RESYNC)]
    plan_fields = {
        "name": c_string(name),
        "is_system": str(int(is_system)),
        "nplaces": str(len(places)),
        "ntrans": str(len(transitions)),
        "nsignals": str(len(signal_names)),
        "nglobals": str(len(specs)),
        "node_id": str(node.me.node_id),
        "cycle_s": hexfloat(node.me.cycle_s),
        "heartbeat_s": hexfloat(node.heartbeat_s),
        "watchdog_s": hexfloat(node.watchdog_s),
        "retry_s": "0.0",
        "command_timeout_s": "0.0",
        "device_silence_s": "0.0",
        "place_names": "place_names",
        "initial": _bits(initial, words),
        "transitions": "transitions",
        "nrotations": str(len(rotations)),
        "rotation_base": "rotation_base" if rotations else "NULL",
        "rotation_size": "rotation_size" if rotations else "NULL",
        "ninvariants": str(len(invariants)),
        "invariants": "invariants" if invariants else "NULL",
        "signal_names": "signal_names" if signal_names else "NULL",
        "nstatus": str(len(status_rows)),
        "status": "status" if status_rows else "NULL",
        "own_status": str(own_status),
        "done_signal": str(done_signal),
        "globals": "globals",
        "globals_by_gid": "globals_by_gid",
        "nreads": str(len(reads)),
        "reads": "reads",
        "msg_heartbeat": str(heartbeat),
        "msg_fault": str(fault),
        "msg_command": "-1",
        "msg_report": "-1",
        "msg_sync": "-1",
        "msg_fire": "-1",
        "msg_resync": "-1",
        "command_seq_sig": "-1",
        "command_code_sig": "-1",
        "reset_command": "NULL",
        "msg_fire_in": str(fire_in),
        "msg_release_in": str(release_in),
        "msg_resync_in": str(resync_in),
        "nmachines": str(len(machines)),
        "machines": "machines" if machines else "NULL",
        "machine_node": "NULL",
        "machine_heartbeat": "NULL",
        "machine_report": "NULL",
        "machine_fault": "NULL",
        "peer_sync": "NULL",
    }
    plan_fields.update(fields)
    out.append("")
    out.append("const plc_plan plc_the_plan = {")
    out += [f"    .{key} = {value}," for key, value in plan_fields.items()]
    out.append("};")
    out.append("")

    lateness = messages[heartbeat].get_signal_by_name("Lateness").conversion
    limits = {
        "PLC_NW": words,
        "PLC_NTRANS_MAX": len(transitions),
        "PLC_NSIGNALS_MAX": max(1, len(signal_names)),
        "PLC_NGLOBALS_MAX": max(1, len(specs)),
        "PLC_NMESSAGES": len(messages),
        "PLC_MAXSIG": max(len(m.signals) for m in messages),
        "PLC_NSTATUS_MAX": max(1, len(status_rows)),
        "PLC_STATUS_SIGNALS_MAX": max([1, *status_sizes]),
        "PLC_NMACHINES_MAX": nmachines_max,
        "PLC_NROT_MAX": max(1, len(rotations)),
        "PLC_NREADS_MAX": max(1, len(reads)),
    }
    if len(specs) > 63 or nmachines_max > 63:
        raise InputError(f"controller {name}: more than 63 global transitions or machines")
    return Tables(name, "\n".join(out), limits, (float(lateness.scale), float(lateness.offset)))


def limits_header(cell: str, tables: list[Tables]) -> str:
    """plan_limits.h: the largest of every size the controllers' tables need, so the runtime is
    compiled once for all of them (and nothing is allocated: every buffer has its size here)."""
    sizes: dict[str, int] = {}
    for table in tables:
        for key, value in table.limits.items():
            sizes[key] = max(sizes.get(key, 0), value)
    conversions = {table.lateness for table in tables}
    if len(conversions) != 1:
        raise InputError(f"cell {cell}: the controllers' heartbeats scale Lateness differently")
    scale, offset = conversions.pop()
    lines = [f"/* Sizes of the tables of cell {cell}'s controllers (generated by plcnet codegen). */",
             "#ifndef PLAN_LIMITS_H", "#define PLAN_LIMITS_H"]
    lines += [f"#define {key} {value}" for key, value in sizes.items()]
    lines += [f"#define PLC_LATENESS_SCALE {hexfloat(scale)}",
              f"#define PLC_LATENESS_OFFSET {hexfloat(offset)}", "#endif", ""]
    return "\n".join(lines)
