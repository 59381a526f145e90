"""A machine controller (paper §5, Fig. 10): its local net against its device, in CAN frames.

Gates read the input image: every machine's latest Status (so interlocks can read a peer's
sensors) turned into signals by `plcnet.fieldbus.signals`; `<M>.done` of its own machine is true
only when the device reports done for the command this controller sent last (Seq echo), so a
stale "done" never completes the next command. A token entering a place with an output arc sends
that Command to the device. Parts of global transitions never fire locally: they are reported to
the coordinator (or requested from the peer, Fig. 8) and fire on its answer.

Rejoining after a restart: with retained state on, a controller evaluates nothing until its
machine's first Status. Restarted from its retained state, it takes a command in flight that the
machine has (busy, done or refused) as such, sends one the machine never got, and faults
(`mismatch`) where the machine contradicts what it retained: a command it does not know of, or
a position, grip or vice other than the machine had when its last command ended. Started
without a state, it begins from the initial marking only if the machine is at rest
(`plcnet.control.rest`), else it faults (`not_at_rest`) saying what the operator must do.
"""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

from plcnet.control.commit import commit
from plcnet.control.node import ControllerNode, NodeState
from plcnet.control.plan import SYSTEM, Via
from plcnet.control.protocol import ParticipantSide
from plcnet.control.rest import ACTUATED, rest_problem
from plcnet.control.snapshot import ControllerCounts
from plcnet.fieldbus import (
    RESET_CODE,
    DeviceError,
    DeviceState,
    FaultCode,
    Frame,
    Function,
    ReportState,
    SyncKind,
    controller_node,
    message_name,
    parse_message_name,
    system_message,
)
from plcnet.fieldbus.signals import command_signals, position_names, status_signals
from plcnet.net.engine import Firing
from plcnet.net.model import Command

DEFAULT_RETRY_S = 1.0  # a report or request without an answer is repeated after this long
DEVICE_SILENCE_CYCLES = 3  # no Status for this many of its cycles: the device is lost
COMMAND_TIMEOUT_FACTOR = 3.0  # a command not done after 3 × the machine's timings is a stall


def _plain(value: Any) -> Any:
    """A decoded signal value as JSON keeps it (a named value as its name)."""
    return value if isinstance(value, int | float | str | None) else str(value)


class MachineController(ControllerNode):
    def __init__(self, *args: Any, retry_s: float = DEFAULT_RETRY_S, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        machine = self.me.machine
        assert machine is not None
        self.machine = machine
        self.participant = ParticipantSide(self.name, self.me.net, self.plan.globals, retry_s)
        self.retry_s = retry_s
        # Whatever the command, the machine's timings in the cell bound it (at least 1 s of work).
        self.command_timeout_s = COMMAND_TIMEOUT_FACTOR * max(1.0, sum(v for _, v in machine.timings))
        self.command_sent_at: float | None = None  # when the command in progress was sent
        self._command_frame: dict[str, Any] | None = None  # its signals, to send again if lost
        self._command_resent_at = 0.0
        self.positions = position_names(self.plan.cell)
        self.status: dict[str, dict] = {}  # machine -> latest decoded Status
        self._status_signals: dict[str, dict[str, bool]] = {}  # machine -> its Status as gate signals
        self.command_seq = 0
        self.reports_sent = 0  # Report frames sent, for the coordinator's loss check
        self.fires_done = 0  # coordinated parts fired on a Fire
        # Direct synchronisations fired here, per gid (both peers fire each round once).
        self.direct_firings: Counter[str] = Counter()
        self._resync = False
        self.completed_seq = 0  # the last of our commands the device reported done
        self.last_command: Command | None = None
        self._again: Command | None = None  # the command a reset interrupted: given again once reset
        self.last_status_at: float | None = None
        self.node_ids = {c.name: c.node_id for c in self.plan.controllers}
        self._sender = controller_node(self.name)
        self._command_name = message_name(self.name, Function.COMMAND)
        self._report_name = message_name(self._sender, Function.REPORT)
        self._sync_name = message_name(self._sender, Function.SYNC)
        self._signals: dict[str, bool] = {}
        self._parts = self.participant.all_parts
        status = self.port.endpoint.database.get_message_by_name(message_name(self.name, Function.STATUS))
        cycle_s = (status.cycle_time or 0) / 1000 or self.heartbeat_s
        self.device_silence_s = DEVICE_SILENCE_CYCLES * max(cycle_s, self.heartbeat_s)
        # The Status signals only its own commands change, as they were when its last command
        # ended: what a restarted controller expects of its machine (see module docstring).
        self._actuated_names = ACTUATED.get(machine.kind, ())
        self.actuated: dict[str, Any] = {}
        self.rejoining: str | None = None  # "retained" or "cold" until the machine's first Status
        # After a scan that did nothing: when its next check is due, and what it left (`scan`).
        self._quiet: tuple[Any, ...] | None = None
        self._held_inputs: tuple[list, list, list] = ([], [], [])

    # -- retained state ----------------------------------------------------------------------

    @property
    def fresh(self) -> bool:
        return self.reports_sent == 0 and self.fires_done == 0 and not self.participant.fired_any

    def retained(self) -> dict[str, Any]:
        last = self.last_command
        return {
            **super().retained(),
            "command_seq": self.command_seq,
            "completed_seq": self.completed_seq,
            "last_command": None if last is None else {"code": last.code, "params": dict(last.params)},
            "command_frame": self._command_frame,
            "again": None if self._again is None else {"code": self._again.code,
                                                       "params": dict(self._again.params)},
            "actuated": dict(self.actuated),
            "reports_sent": self.reports_sent,
            "fires_done": self.fires_done,
            "direct_firings": dict(self.direct_firings),
            "protocol": self.participant.retained(),
        }

    def restore(self, state: Any) -> None:
        super().restore(state)
        self.command_seq = int(state["command_seq"])
        self.completed_seq = int(state["completed_seq"])
        last = state["last_command"]
        self.last_command = None if last is None else Command.of(self.name, str(last["code"]), last["params"])
        frame = state["command_frame"]
        self._command_frame = None if frame is None else dict(frame)
        again = state.get("again")  # absent from states retained before it was kept
        self._again = None if again is None else Command.of(self.name, str(again["code"]), again["params"])
        self.actuated = dict(state["actuated"])
        self.reports_sent = int(state["reports_sent"])
        self.fires_done = int(state["fires_done"])
        self.direct_firings = Counter({str(g): int(n) for g, n in state["direct_firings"].items()})
        self.participant.restore(state["protocol"], self.now())

    def start(self, at: float | None = None, *, scheduled: bool = True) -> None:
        super().start(at, scheduled=scheduled)
        if self.state is NodeState.RUN and (self.restored or self.retain is not None):
            self.rejoining = "retained" if self.restored else "cold"
            self.state = NodeState.INIT

    def _rejoin(self, now: float) -> bool:
        """With the machine's first Status: go on (True) or fault saying why not."""
        own = self.status.get(self.name)
        if own is None:
            return False
        how, self.rejoining = self.rejoining, None
        if how == "cold":
            problem = rest_problem(self.plan.cell, self.machine, own)
            if problem is not None:
                where = self.plan.cell.file or self.plan.cell.name
                self.state = NodeState.RUN  # so the fault latches and says why
                self.fault(FaultCode.NOT_AT_REST,
                           f"{problem}, and {self.name} has no retained state to go on from: stop "
                           f"the cell's controllers, run `plcnet home {where}`, start them again")
                return False
            self.actuated = self._actuated_of(own)
            self.state = NodeState.RUN
            self.observer.event(now, "rejoin", self.name,
                                f"{self.name} started cold: its machine is at rest, initial marking")
            return True
        problem = self._contradiction(own)
        self.state = NodeState.RUN
        if problem is not None:
            self.fault(FaultCode.MISMATCH, problem)
            return False
        self.last_status_at = now
        if self.command_sent_at is None and self.completed_seq != self.command_seq:
            self.command_sent_at = now  # its stall clock starts again; a frame not taken goes again
            self._command_resent_at = now - self.retry_s
        for pending in self.participant.pending.values():
            pending.since = now
        self.observer.event(now, "rejoin", self.name,
                            f"{self.name} rejoined from its retained state (start {self.starts}): "
                            f"command {self.command_seq}, machine at command {own.get('Seq')} "
                            f"{own.get('State')}")
        return True

    def _actuated_of(self, status: dict) -> dict[str, Any]:
        return {k: _plain(status.get(k)) for k in self._actuated_names if k in status}

    def _contradiction(self, own: dict) -> str | None:
        """What the machine's Status says against the retained state, naming both, or None."""
        seq = int(own.get("Seq") or 0)
        in_flight = self.completed_seq != self.command_seq
        if in_flight and seq == self.command_seq:
            return None  # it has the command: the scans go on from what it reports
        if seq == 0 and self.command_seq != 0:
            return (f"{self.name}'s machine reports no command since it started, but the retained "
                    f"state's last command is {self.command_seq}: the machine restarted and may "
                    "not be where the net says")
        if seq != self.completed_seq:
            return (f"{self.name}'s machine reports command {seq} ({own.get('Code')}), but the "
                    f"retained state's last command is {self.command_seq}"
                    f"{' (not yet taken)' if in_flight else ''}: it was commanded by someone else")
        now_actuated = self._actuated_of(own)
        differ = {k: v for k, v in self.actuated.items() if k in now_actuated and now_actuated[k] != v}
        if not differ:
            return None
        retained = ", ".join(f"{k} {v}" for k, v in sorted(differ.items()))
        machine = ", ".join(f"{k} {now_actuated[k]}" for k in sorted(differ))
        return f"{self.name}: the retained state says {retained}; its machine says {machine}"


    def interest(self) -> set[str]:
        """Decisions, peers' sync frames, and the status of every machine the net's gates read."""
        read = {self.name} | {
            g.signal.split(".", 1)[0] for t in self.me.net.transitions for g in t.gates
        }
        machines = [m for m in self.plan.cell.machine_names if m in read]
        peers = [c.name for c in self.plan.controllers if c.name not in (self.name, SYSTEM)]
        return (
            {system_message(f) for f in (Function.FIRE, Function.RELEASE, Function.RESYNC)}
            | {message_name(m, Function.STATUS) for m in machines}
            | {message_name(controller_node(p), Function.SYNC) for p in peers}
        )

    def read_on_arrival(self) -> set[str]:
        """Its device's Status: it scans each time one arrives, as a fixed-cycle scan reads it at
        the next cycle, so the device's silence is measured from the same scan."""
        return {message_name(self.name, Function.STATUS)}

    # -- input image -------------------------------------------------------------------------

    def _read(self, now: float, frames: list[Frame]) -> tuple[list, list, list]:
        fires, releases, syncs = [], [], []
        for frame in frames:
            parsed = parse_message_name(frame.name)
            if parsed is None:
                continue
            owner, function = parsed
            if function is Function.STATUS:
                if self.status.get(owner) != frame.signals:
                    self.status[owner] = frame.signals
                    self._status_signals[owner] = status_signals(owner, frame.signals, self.positions)
                if owner == self.name:
                    self.last_status_at = now
            elif function is Function.FIRE:
                fires.append(frame.signals)
            elif function is Function.RELEASE:
                releases.append(frame.signals)
            elif function is Function.RESYNC and frame.signals.get("Node") == self.me.node_id:
                self._resync = True  # until served: one that comes while it rejoins waits for it
            elif function is Function.SYNC and frame.signals.get("Peer") == self.me.node_id:
                syncs.append((frame.sender, frame.signals))
        return fires, releases, syncs

    def _image_signals(self) -> dict[str, bool]:
        signals: dict[str, bool] = {}
        for machine_signals in self._status_signals.values():
            signals.update(machine_signals)
        own = self.status.get(self.name)
        again = self._again
        reset_done = own and own.get("State") == DeviceState.DONE and own.get("Seq") == self.command_seq
        if again is not None and reset_done:
            # The device finished the reset: now it takes the command the fault interrupted, and
            # `done` stays false until that command is done (the reset's own done is not its).
            self._again = None
            self._command(again)
        done = bool(own and own.get("State") == DeviceState.DONE and own.get("Seq") == self.command_seq)
        if done and self.completed_seq != self.command_seq:
            self.completed_seq = self.command_seq
            self.actuated = self._actuated_of(own)
        elif own is not None and not self.actuated and self.completed_seq == self.command_seq:
            self.actuated = self._actuated_of(own)  # as it came up, before any command
        signals[f"{self.name}.done"] = done
        return signals

    # -- the scan ----------------------------------------------------------------------------

    def scan(self, now: float, frames: list[Frame]) -> None:
        """One scan; a scan that only reads Status frames saying what it knows, after a scan that
        did nothing and before any check of its own clock is due, would do nothing again: it
        only takes note of when it heard its device."""
        quiet = self._quiet
        unchanged = quiet is not None and now < quiet[0] and quiet[1:] == self._state_key()
        if unchanged and self._heard(now, frames):
            return
        activity = self._activity
        self._quiet = None
        self._evaluate(now, frames)
        if self._activity == activity:
            due = self.next_check()
            self._quiet = (math.inf if due is None else due, *self._state_key())

    def _state_key(self) -> tuple[Any, ...]:
        """What a scan that did nothing leaves as it was, unless something outside a scan moved it
        (between scans it sends only its heartbeat, which changes nothing here)."""
        return (self.firings, self.state, self.rejoining, self.reset_requested, self.command_seq,
                self.suspended)

    def _heard(self, now: float, frames: list[Frame]) -> bool:
        """Whether every frame is a Status equal to the one known (then: its device heard now)."""
        own = False
        for frame in frames:
            parsed = parse_message_name(frame.name)
            if parsed is None or parsed.function is not Function.STATUS:
                return False
            if self.status.get(parsed.owner) != frame.signals:
                return False
            own = own or parsed.owner == self.name
        if own:
            self.last_status_at = now
        return True

    def _evaluate(self, now: float, frames: list[Frame]) -> None:
        fires, releases, syncs = self._read(now, frames)
        if self.rejoining is not None:
            held = self._held_inputs  # decisions that came before the machine's first Status
            for kept, new in zip(held, (fires, releases, syncs), strict=True):
                kept.extend(new)
            if not self._rejoin(now):
                return
            fires, releases, syncs = held
            self._held_inputs = ([], [], [])
        signals = self._image_signals()
        changed = {k: v for k, v in signals.items() if self._signals.get(k) != v}
        if changed:
            self._signals.update(changed)
            self.engine.set_signals(changed)
            for signal, value in changed.items():
                self.observer.gate(now, self.name, signal, value)
        self._check_device(now)
        if self.reset_requested:
            self._reset(now)

        # Decisions first: they concern tokens reserved in earlier scans.
        for signals_ in fires:
            spec = self.gids.get(int(signals_["GlobalId"]))
            if spec is not None and self.name in spec.participants:
                part = self.participant.on_fire(spec.gid, int(signals_["Sequence"]))
                if part is not None:
                    self.fires_done += 1
                    self._commit(part, spec.gid)
        if self._resync:
            self._resync = False
            for gid, seq in self.participant.pending_reports():
                self._report(gid, seq)
        for signals_ in releases:
            spec = self.gids.get(int(signals_["GlobalId"]))
            if spec is not None and self.participant.on_release(spec.gid, int(signals_["Sequence"])):
                self.observer.event(now, "release", self.name, f"{spec.gid} released")
        for sender, signals_ in syncs:
            self._on_sync(sender, signals_)

        if self.state is not NodeState.RUN:
            return
        for firing in self.engine.scan(exclude=self._parts, reserved=self.participant.reserved):
            self._after(firing, None)
        fireable = self.engine.fireable
        for gid, seq in self.participant.responder_ready(fireable):
            part = self.participant.responded(gid)
            self.direct_firings[gid] += 1
            self._commit(part, gid)
            self._send_sync(gid, SyncKind.REPLY, seq)
        for gid, seq in self.participant.to_announce(self.engine.fireable, now):
            if self.participant.specs[gid].via is Via.COORDINATOR:
                self._report(gid, seq)
            else:
                self._send_sync(gid, SyncKind.REQUEST, seq)

    def _report(self, gid: str, seq: int) -> None:
        self.reports_sent += 1
        self.send(
            self._report_name,
            {"State": ReportState.ENABLED, "GlobalId": self.numbers[gid], "Sequence": seq, "Part": 0},
        )

    def heartbeat_counts(self) -> dict[str, int]:
        return {"Reports": self.reports_sent % 256, "Fires": self.fires_done % 256}

    def counts(self) -> ControllerCounts:
        base = super().counts()
        return ControllerCounts(scans=base.scans, frames_sent=base.frames_sent, firings=base.firings,
                                reports_sent=self.reports_sent, fires_done=self.fires_done)

    def _on_sync(self, sender: str, signals: dict) -> None:
        spec = self.gids.get(int(signals["SyncId"]))
        if spec is None or spec.gid not in self.participant.specs:
            return
        seq = int(signals["Sequence"])
        kind = signals["Kind"]
        if kind == SyncKind.REQUEST:
            if self.participant.on_request(spec.gid, seq):
                self._send_sync(spec.gid, SyncKind.REPLY, seq)
        elif kind == SyncKind.REPLY:
            part = self.participant.on_fire(spec.gid, seq)
            if part is not None:
                self.direct_firings[spec.gid] += 1
                self._commit(part, spec.gid)

    def _send_sync(self, gid: str, kind: SyncKind, seq: int) -> None:
        peer = self.participant.peer(gid)
        self.send(
            self._sync_name,
            {"Kind": kind, "SyncId": self.numbers[gid], "Peer": self.node_ids[peer],
             "Interlocks": 0, "Sequence": seq},
        )

    def _commit(self, part: str, gid: str) -> None:
        """Fire a promised part: its places were reserved, so only gates could have moved."""
        self._after(commit(self.engine, part), gid)

    def _after(self, firing: Firing, gid: str | None) -> None:
        self.fired(firing, gid)
        for command in firing.commands:
            if command.machine == self.name:
                self._command(command)

    def _command(self, command: Command) -> None:
        self.command_seq = self.command_seq % 255 + 1
        self.last_command = command
        self._send_command(command_signals(command.code, dict(command.params), self.command_seq))
        self._signals[f"{self.name}.done"] = False
        self.engine.set_signal(f"{self.name}.done", False)

    def _send_command(self, signals: dict[str, Any]) -> None:
        self._command_frame = signals
        self.command_sent_at = self._command_resent_at = self.now()
        self.send(self._command_name, signals)

    # -- health ------------------------------------------------------------------------------

    scans_each_heartbeat = False  # its checks on its own clock say when they are due

    def next_check(self) -> float | None:
        """The earliest of the device's silence, the command's stall or its next repeat (while the
        device has not taken it), and the next repeat of a direct request (`_check_device`,
        `ParticipantSide.to_announce`); checked only while it runs."""
        quiet = self._quiet
        if quiet is not None and quiet[1:] == self._state_key():
            return None if quiet[0] == math.inf else quiet[0]  # no later than the true one: early is safe
        if self.state is not NodeState.RUN or self.suspended or self.rejoining is not None:
            return None
        due = self.participant.retries_due()
        if self.last_status_at is not None:
            due.append(self.last_status_at + self.device_silence_s)
        if self.command_sent_at is not None and self.completed_seq != self.command_seq:
            due.append(self.command_sent_at + self.command_timeout_s)
            own = self.status.get(self.name)
            taken = own is not None and own.get("Seq") == self.command_seq
            if not taken and self._command_frame is not None:
                due.append(self._command_resent_at + self.retry_s)
        return min(due, default=None)

    def _resumed(self, now: float) -> None:
        """Back after falling silent: the device's silence and the command's time while this
        controller was down are not the device's fault, so their clocks start again."""
        self.last_status_at = now
        if self.command_sent_at is not None:
            self.command_sent_at = self._command_resent_at = now

    def _check_command(self, now: float, own: dict | None) -> None:
        """A command the device never took is sent again (the firmware ignores a repeat); one
        that does not finish within `command_timeout_s` is a stall: a fault, so the cell holds."""
        if self.command_sent_at is None or self.completed_seq == self.command_seq:
            return
        if now - self.command_sent_at > self.command_timeout_s:
            code = self._command_frame.get("Code") if self._command_frame else None
            late = now - self.command_sent_at
            self.fault(FaultCode.STALL, f"{self.name} {code} not done after {late:.3f} s")
            return
        taken = own is not None and own.get("Seq") == self.command_seq
        if not taken and self._command_frame is not None and now - self._command_resent_at >= self.retry_s:
            self._command_resent_at = now
            self.send(self._command_name, self._command_frame)
            self.observer.event(now, "info", self.name, f"{self.name} command {self.command_seq} sent again")

    def _check_device(self, now: float) -> None:
        if self.state is not NodeState.RUN:
            return
        own = self.status.get(self.name)
        if own is not None and own.get("State") in (DeviceState.ERROR, DeviceState.FAULT):
            state, error = own.get("State"), own.get("Error")
            code = (FaultCode.REFUSED if state == DeviceState.ERROR
                    else FaultCode.INTERNAL if error == DeviceError.INTERNAL else FaultCode.INTERLOCK)
            self.fault(code, f"{self.name} device {state}: {error}")
            return
        seen = self.last_status_at  # None: the device has not come up yet, which is no fault
        if seen is not None and now - seen > self.device_silence_s:
            self.fault(FaultCode.SILENT, f"{self.name} device silent for {now - seen:.3f} s")
            return
        self._check_command(now, own)

    def _reset(self, now: float) -> None:
        """Operator reset: clear the device's fault and repeat the command it did not finish."""
        self.reset_requested = False
        if self.state is not NodeState.FAULT:
            return
        unfinished = self.last_command if self.completed_seq != self.command_seq else None
        self.command_seq = self.command_seq % 255 + 1
        self._send_command({"Code": RESET_CODE, "Seq": self.command_seq})
        self.state = NodeState.RUN
        self.last_status_at = now
        self.observer.event(now, "reset", self.name, f"{self.name} reset")
        # The device drops the command it was executing: it is given again once the device has
        # done the reset (`_image_signals`), never while the device is busy with anything else.
        self._again = unfinished
