"""Bringing a cell's machines to rest through their own commands: what `plcnet home` runs.

With the cell's controllers stopped, a `Homing` listens to every machine's Status and, machine by
machine, does the next thing its Status asks for, until every machine is at rest
(`plcnet.control.rest`) or the time is up:

- busy: wait for the command to end; error or fault: `reset`;
- robot: a part in the gripper (or the gripper closed on nothing): the operator takes it out; then
  `home` (never with a part in the gripper: at a handover or in a clamped vice that would trip an
  interlock);
- machining center: `unclamp` when clamped, then the operator takes the part out of the vice;
- conveyor: the operator takes the part off its workplace.

What the operator does is asked for with the operator's `TakeOut` frame
(`plcnet.fieldbus.operator_dbc`): an emulated plant does it, a real one ignores the frame, and the
operator does it by hand while `Homing` waits (it then goes on, e.g. homes the robot whose part
was taken out). Commands go out as the machine's controller would send them (its own port, E2E
counter and CRC): a command the device has not taken is sent again, under a new Seq after a few
tries (the firmware ignores a repeat of its last command); one that keeps failing is not sent again.

It speaks for the controllers, so it must never run beside one: a controller's heartbeat heard on
the bus (before or while it works) stops it at once (`HomingOutcome.heartbeat`).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import can
from cantools.database.can import Database

from plcnet.cell import Cell, Machine, MachineKind
from plcnet.clock import Scheduler, Task
from plcnet.control.build import controller_port
from plcnet.control.rest import Finding, Unrest, rest_findings, rest_problem, robot_home
from plcnet.fieldbus import (
    RESET_CODE,
    BusPort,
    DeviceError,
    DeviceState,
    Endpoint,
    Frame,
    Function,
    message_name,
    messages_by_id,
    parse_message_name,
    split_id,
)
from plcnet.fieldbus.e2e import NODE_COUNTER_GAP
from plcnet.fieldbus.operator_dbc import NODE_SIGNAL, OPERATOR_NODE, TAKE_OUT, operator_database

TICK_S = 0.02  # how often Homing looks at what it heard and acts
RETRY_S = 0.25  # a command the device has not taken (its Status does not echo it) goes again
NEW_SEQ_AFTER = 3  # sends of one Seq before the command goes under the next Seq
TAKE_OUT_RETRY_S = 0.5  # the operator is asked again while the part is still there
MAX_FAILURES = 2  # a command that ended in error or fault this often is not sent again
LISTEN_HEARTBEATS = 3  # heartbeat periods of listening (for a running controller) before acting
STALE_CYCLES = 5  # a Status older than this many of its cycles is not acted on
DEFAULT_STATUS_CYCLE_S = 0.05

REMEDIES: dict[Unrest, str] = {
    Unrest.MISSING: "check its firmware against the cell's DBC",
    Unrest.FAULT: "clear the fault at the machine",
    Unrest.ERROR: "clear the error at the machine",
    Unrest.BUSY: "wait for it to finish or stop it at the machine",
    Unrest.MOVING: "wait for it to stop",
    Unrest.HOLDING: "take the part out of its gripper",
    Unrest.GRIPPER: "open its gripper by hand",
    Unrest.AWAY: "bring it to its home position",
    Unrest.CLAMPED: "open the vice",
    Unrest.PROCESSING: "wait for the program to end or stop it at the machine",
    Unrest.RUNNING: "wait for the belt to stop",
}
PART_REMEDIES: dict[MachineKind, str] = {
    MachineKind.MACHINING_CENTER: "take the part out of its vice",
    MachineKind.CONVEYOR: "take the part off its workplace",
    MachineKind.ROBOT: "take the part out",
}


@dataclass
class _Command:
    """A command in flight: what, under which Seq, and what to say once it is done."""

    code: str
    seq: int
    note: str
    sent_at: float = 0.0
    sends: int = 0


@dataclass
class _Machine:
    """What Homing knows and did about one machine (mutable: it changes every tick)."""

    machine: Machine
    port: BusPort
    status: dict[str, Any] | None = None
    heard_at: float = 0.0
    command: _Command | None = None
    failures: Counter[str] = field(default_factory=Counter)
    gave_up: str | None = None  # why no more commands go to it
    take_out: str | None = None  # what was asked of the operator ("part taken out"), until done
    take_out_at: float = 0.0
    done: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class MachineOutcome:
    """One machine after homing: what was done, and what still keeps it from rest."""

    machine: Machine
    done: tuple[str, ...]
    heard: bool
    findings: tuple[Finding, ...]
    problem: str | None  # rest_problem's phrase (None: at rest)
    gave_up: str | None

    @property
    def at_rest(self) -> bool:
        return self.heard and self.problem is None

    def line(self) -> str:
        """One line for the operator: what was done, or what is wrong and what to do about it."""
        name = self.machine.name
        if not self.heard:
            return (f"{name}: no Status heard: check that it is powered and on the bus, "
                    "then run plcnet home again")
        if self.problem is None:
            return f"{name}: " + (", ".join(self.done) if self.done else "at rest")
        remedies: list[str] = []
        kinds = {finding.kind for finding in self.findings}
        for finding in self.findings:
            if finding.kind is Unrest.AWAY and kinds & {Unrest.HOLDING, Unrest.GRIPPER}:
                continue  # homing it waits for the gripper: the next run homes it
            text = (PART_REMEDIES[self.machine.kind] if finding.kind is Unrest.PART
                    else REMEDIES[finding.kind])
            if text not in remedies:
                remedies.append(text)
        why = f" ({self.gave_up})" if self.gave_up else ""
        return f"{self.problem}{why}: {'; '.join(remedies)}, then run plcnet home again"


@dataclass(frozen=True)
class HomingOutcome:
    """The whole cell after homing; `heartbeat` names the controller heard, if homing refused."""

    machines: tuple[MachineOutcome, ...]
    heartbeat: str | None

    @property
    def at_rest(self) -> bool:
        return self.heartbeat is None and all(m.at_rest for m in self.machines)


class Homing:
    """Brings every machine of `cell` to rest on `bus` (controllers stopped), as a scheduler task.

    `start()` schedules it; it is `finished` when every machine is at rest, the `timeout_s` is up,
    or a controller's heartbeat was heard; `outcome()` says how it ended. The bus is the caller's
    (Homing sends and listens on it, never closes it).
    """

    def __init__(
        self, cell: Cell, database: Database, bus: can.BusABC, scheduler: Scheduler, timeout_s: float
    ) -> None:
        self.cell = cell
        self.scheduler = scheduler
        self.timeout_s = timeout_s
        self.listener = BusPort(bus, Endpoint(database, None, NODE_COUNTER_GAP), owns_bus=False)
        # Each machine's commands go out as its controller's would (that node's port, E2E); the
        # ports share the caller's bus, so none of them is closed here.
        self.machines = {m.name: _Machine(m, controller_port(database, m.name, bus)) for m in cell.machines}
        self.operator = BusPort(bus, Endpoint(operator_database(), OPERATOR_NODE), owns_bus=False)
        self.by_id = messages_by_id(database)
        self.controller_nodes = {cell.system.node} | {m.node for m in cell.machines}
        status_cycle_s = max((_status_cycle_s(database, m) for m in cell.machines),
                             default=DEFAULT_STATUS_CYCLE_S)
        heartbeat_s = cell.system.heartbeat_ms / 1000
        self.listen_s = max(LISTEN_HEARTBEATS * heartbeat_s, 3 * status_cycle_s)
        self.stale_s = STALE_CYCLES * status_cycle_s
        self.heartbeat: str | None = None
        self.finished = False
        self.started_at = 0.0
        self._task: Task | None = None

    def start(self) -> Homing:
        self.started_at = self.scheduler.now()
        self._task = self.scheduler.every(TICK_S, self.step, "home")
        return self

    def step(self) -> None:
        """One look at the bus and one action per machine (the scheduled task's work)."""
        if self.finished:
            return
        now = self.scheduler.now()
        self._read(now)
        if self.heartbeat is not None or now - self.started_at >= self.timeout_s:
            self._finish()
            return
        if now - self.started_at < self.listen_s:
            return  # first make sure no controller runs, and hear every machine
        for machine in self.machines.values():
            self._act(machine, now)
        if all(self._resting(m, now) for m in self.machines.values()):
            self._finish()

    def outcome(self) -> HomingOutcome:
        results = []
        for m in self.machines.values():
            heard = m.status is not None
            findings = rest_findings(self.cell, m.machine, m.status) if m.status is not None else ()
            problem = rest_problem(self.cell, m.machine, m.status) if m.status is not None else None
            results.append(MachineOutcome(m.machine, tuple(m.done), heard, findings, problem, m.gave_up))
        return HomingOutcome(tuple(results), self.heartbeat)

    def _finish(self) -> None:
        self.finished = True
        if self._task is not None:
            self._task.cancel()

    # -- listening ---------------------------------------------------------------------------

    def _read(self, now: float) -> None:
        for item in self.listener.receive():
            function, node = split_id(item.message.arbitration_id)
            if function == Function.HEARTBEAT and node in self.controller_nodes:
                if self.heartbeat is None:  # by its id: even a heartbeat this DBC cannot decode
                    can_id = item.message.arbitration_id
                    known = self.by_id.get(can_id)
                    self.heartbeat = known.name if known is not None else f"0x{can_id:03X}"
                continue
            if not isinstance(item, Frame):
                continue
            parsed = parse_message_name(item.name)
            if parsed is not None and parsed.function is Function.STATUS and parsed.owner in self.machines:
                machine = self.machines[parsed.owner]
                machine.status = dict(item.signals)
                machine.heard_at = now

    def _fresh(self, m: _Machine, now: float) -> bool:
        return m.status is not None and now - m.heard_at <= self.stale_s

    def _resting(self, m: _Machine, now: float) -> bool:
        return (self._fresh(m, now) and m.command is None and m.status is not None
                and rest_problem(self.cell, m.machine, m.status) is None)

    # -- acting ------------------------------------------------------------------------------

    def _act(self, m: _Machine, now: float) -> None:
        if not self._fresh(m, now):
            return
        status = m.status
        assert status is not None
        wanted = self._wants_take_out(m.machine, status)
        if m.take_out is not None and wanted is None:
            m.done.append(m.take_out)  # the part is out (by the emulated plant or by hand)
            m.take_out = None
        if m.command is not None:
            self._follow(m, now)
            return
        if m.gave_up is not None:
            return
        state = str(status["State"])
        if state == DeviceState.BUSY:
            return
        if state in (DeviceState.ERROR, DeviceState.FAULT):
            error = str(status.get("Error", DeviceError.NONE))
            because = f" ({error})" if error != DeviceError.NONE else ""
            self._command(m, RESET_CODE, f"reset from {state}{because}", now)
            return
        if wanted is not None:
            self._ask_take_out(m, wanted, now)
            return
        kind = m.machine.kind
        if kind is MachineKind.ROBOT:
            where = str(status["Position"])
            if not int(status["Moving"]) and where != robot_home(self.cell, m.machine):
                self._command(m, "home", f"homed from {where}", now)
        elif (kind is MachineKind.MACHINING_CENTER and int(status["ViceClamped"])
              and not int(status["Processing"])):
            self._command(m, "unclamp", "unclamped", now)

    def _wants_take_out(self, machine: Machine, status: dict[str, Any]) -> str | None:
        """What the operator must take out of the machine now ("part taken out"), if anything."""
        if machine.kind is MachineKind.ROBOT:
            if int(status.get("Holding", 0)):
                return "part taken out"
            return "gripper opened" if int(status.get("GripperClosed", 0)) else None
        if not int(status.get("PartPresent", 0)):
            return None
        if machine.kind is MachineKind.MACHINING_CENTER and int(status.get("ViceClamped", 0)):
            return None  # unclamp first
        return "part taken out"

    def _ask_take_out(self, m: _Machine, what: str, now: float) -> None:
        if m.take_out is not None and now - m.take_out_at < TAKE_OUT_RETRY_S:
            return
        m.take_out, m.take_out_at = what, now
        self.operator.send(TAKE_OUT, {NODE_SIGNAL: m.machine.node})

    def _command(self, m: _Machine, code: str, note: str, now: float) -> None:
        assert m.status is not None
        m.command = _Command(code, int(m.status.get("Seq", 0)) % 255 + 1, note)
        self._send(m, now)

    def _send(self, m: _Machine, now: float) -> None:
        command = m.command
        assert command is not None
        command.sent_at = now
        command.sends += 1
        name = message_name(m.machine.name, Function.COMMAND)
        m.port.send(name, {"Code": command.code, "Seq": command.seq})

    def _follow(self, m: _Machine, now: float) -> None:
        """The command in flight: taken and ended, or sent again."""
        command, status = m.command, m.status
        assert command is not None and status is not None
        taken = int(status.get("Seq", -1)) == command.seq and str(status.get("Code")) == command.code
        if not taken:
            if now - command.sent_at >= RETRY_S:
                if command.sends % NEW_SEQ_AFTER == 0:
                    command.seq = command.seq % 255 + 1
                self._send(m, now)
            return
        state = str(status["State"])
        if state == DeviceState.BUSY:
            return
        m.command = None
        if state == DeviceState.DONE:
            m.done.append(command.note)
            return
        m.failures[command.code] += 1
        if m.failures[command.code] >= MAX_FAILURES:
            error = str(status.get("Error", DeviceError.NONE))
            m.gave_up = f"{command.code} ended in {state} ({error}) {m.failures[command.code]} times"


def _status_cycle_s(database: Database, machine: Machine) -> float:
    """How often the machine's Status comes at least (its DBC cycle time)."""
    status = database.get_message_by_name(message_name(machine.name, Function.STATUS))
    return (status.cycle_time or 0) / 1000 or DEFAULT_STATUS_CYCLE_S
