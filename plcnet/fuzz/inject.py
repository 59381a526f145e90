"""A schedule put into a `CellRun` with the injectors the project has.

Devices get their faults as a fault plan (`plcnet.devices.faults`, the cell file's `faults:`
syntax), given to the run when it is built (`device_faults`). Controllers' sends go through a
`ScheduledBus`, the testing `FaultyBus` with its probabilities taken from the windows active at
each send, and a delay (frames held back overtake nothing of their own sender's but are overtaken
by other senders' frames: a reorder between senders). A silent controller is `crash`/`resume`, a
restart `plcnet.testing.restart` (killed, built again from its retained state), a slow clock
scans given a late timing as the scan task would measure it.

With a recording (`Injection.record_to`) each frame fault goes on record as the frame's fate
(`/can/fate`: lost, corrupted, duplicated with its copy's time, delayed with its delivery; a
bus-off loses every frame), and each restart as a `/snapshot` of the state it came back with.
"""

from __future__ import annotations

import random
from collections import Counter
from collections.abc import Callable
from typing import Any

import can

from plcnet.clock import Scheduler
from plcnet.control.node import ControllerNode
from plcnet.control.stats import ScanTiming
from plcnet.fieldbus import function_of, messages_by_id
from plcnet.fuzz.schedule import CONTROLLER_FRAMES, DEVICE_FRAMES, Fault, Schedule
from plcnet.runtime.cellrun import CellRun
from plcnet.testing.faulty_bus import FaultyBus
from plcnet.testing.restart import MemoryRetain, kill, restart, retain_all
from plcnet.trace.records import TraceRecord
from plcnet.trace.records.fate import DELAYED, DUPLICATED, LOST


def function_name(message: str) -> str:
    """A message's function as a fault window names it ("report", "fire", ...; "" if none)."""
    function = function_of(message)
    return "" if function is None else function.name.lower()


def device_faults(schedule: Schedule) -> dict[str, dict[str, Any]]:
    """Each machine's fault plan in the cell file's syntax; faults of one kind on one machine
    combine (the larger rate, the first babble window, each command once), and its frame faults
    are a burst over the span of their windows unless one of them is a steady rate."""
    plans: dict[str, dict[str, Any]] = {}
    bursts: dict[str, list[Fault]] = {}
    steady: set[str] = set()
    for fault in schedule.faults:
        plan = plans.setdefault(fault.target, {"seed": schedule.seed})
        if fault.kind in DEVICE_FRAMES:
            if fault.duration:
                bursts.setdefault(fault.target, []).append(fault)
            else:
                steady.add(fault.target)
            key = fault.kind.removeprefix("device_")
            if key == "delay":
                old = plan.get("delay", {"p": 0.0, "s": fault.amount})
                plan["delay"] = {"p": max(old["p"], fault.rate), "s": old["s"]}
            else:
                plan[key] = max(plan.get(key, 0.0), fault.rate)
        elif fault.kind == "stall":
            plan.setdefault("stall", {}).setdefault(fault.code, fault.nth)
        elif fault.kind == "fail":
            plan.setdefault("fail", {}).setdefault(fault.code, {"nth": fault.nth})
        elif fault.kind == "babble" and "babble" not in plan:
            plan["babble"] = {"period_s": fault.amount, "start_s": fault.at, "stop_s": fault.end}
    for machine, windows in bursts.items():  # one window a device (`schedule._one_regime`)
        if machine not in steady:
            plans[machine]["burst"] = {"start_s": min(f.at for f in windows),
                                       "stop_s": max(f.end for f in windows)}
    return {machine: plan for machine, plan in plans.items() if set(plan) != {"seed"}}


class ScheduledBus(FaultyBus):
    """A controller's sends with the frame faults of its windows: at each send the probabilities
    are the largest of the windows open then for that frame (a window naming a message function,
    `Fault.code`, hits only frames of it: a gateway's route for one message; bus-off: every frame
    lost). One draw per fault kind per frame whatever is open, so a window added or removed moves
    no other draw. A delayed frame is held back the window's time while the sender's later frames
    go on: they overtake it."""

    def __init__(self, bus: can.BusABC, rng: random.Random, scheduler: Scheduler,
                 windows: list[Fault], functions: dict[int, str] | None = None,
                 node: str | None = None) -> None:
        self.scheduler = scheduler
        self.windows = windows
        self.functions = functions or {}  # frame id -> its message's function ("report", ...)
        super().__init__(bus, rng, node=node)

    def _open(self, kind: str, now: float, function: str) -> list[Fault]:
        return [f for f in self.windows
                if f.kind == kind and f.at <= now < f.end and (not f.code or f.code == function)]

    def _rate(self, kind: str, now: float, function: str = "") -> float:
        return max((f.rate for f in self._open(kind, now, function)), default=0.0)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        now = self.scheduler.now()
        if any(f.kind == "bus_off" and f.at <= now < f.end for f in self.windows):
            self.faults["bus_off"] += 1
            self.fate(msg, LOST)
            return
        rng = self.rng
        function = self.functions.get(msg.arbitration_id, "")
        if rng.random() < self._rate("delay", now, function):
            hold = max(f.amount for f in self._open("delay", now, function))
            self.faults["delayed"] += 1
            self.fate(msg, DELAYED, at=now + hold)
            self.scheduler.after(hold, lambda: self._late(msg, timeout), "fuzz.delayed")
            return
        if rng.random() < self._rate("drop", now, function):
            self.faults["dropped"] += 1
            self.fate(msg, LOST)
            return  # the sender believes it went out, as with a frame lost on the wire
        sent = msg
        if rng.random() < self._rate("corrupt", now, function) and msg.data:
            sent = self.damaged(msg)
        if rng.random() < self._rate("duplicate", now, function):
            self.faults["duplicated"] += 1
            lag = max(f.amount for f in self._open("duplicate", now, function))
            self.fate(msg, DUPLICATED, at=now + lag)
            if lag:  # the copy comes late, after what the sender said since (a slow gateway's)
                self.scheduler.after(lag, lambda: self._late(sent, timeout), "fuzz.copy")
            else:
                self.bus.send(sent, timeout)
        self.bus.send(sent, timeout)

    def _late(self, msg: can.Message, timeout: float | None) -> None:
        if not self._is_shutdown:
            self.bus.send(msg, timeout)


class Injection:
    """The schedule's controller faults on a started-to-be run; `counts` what was done."""

    def __init__(self, run: CellRun, schedule: Schedule) -> None:
        self.run = run
        self.schedule = schedule
        self.counts: Counter[str] = Counter()
        self.buses: list[ScheduledBus] = []
        self.restarted: set[str] = set()
        self._write: Callable[[TraceRecord], None] | None = None  # the recording's, once attached
        self.functions = {frame_id: function_name(m.name)
                          for frame_id, m in messages_by_id(run.database).items()}
        kinds = {f.kind for f in schedule.faults}
        self.sinks: dict[str, MemoryRetain] = retain_all(run) if "restart" in kinds else {}
        for name in run.controllers:
            self._wrap(name)
            slow = [f for f in schedule.faults if f.kind == "slow" and f.target == name]
            if slow:
                _slow_scans(run.controllers[name], run.scheduler, slow, self.counts)

    def _windows(self, name: str) -> list[Fault]:
        return [f for f in self.schedule.faults
                if f.target == name and f.kind in (*CONTROLLER_FRAMES, "bus_off")]

    def _wrap(self, name: str) -> None:
        windows = self._windows(name)
        if not windows:
            return
        node = self.run.controllers[name]
        rng = random.Random(f"plcnet-fuzz/{self.schedule.seed}/{name}")
        bus = ScheduledBus(node.port.bus, rng, self.run.scheduler, windows, self.functions, name)
        if self._write is not None:
            bus.record_fates(self._write, self.run.scheduler.now)
        node.port.bus = bus
        self.buses.append(bus)

    def record_to(self, write: Callable[[TraceRecord], None]) -> None:
        """Put what the wire did to each frame on record (`/can/fate`) with `write`, a recorder's."""
        self._write = write
        for bus in self.buses:
            bus.record_fates(write, self.run.scheduler.now)

    def arm(self) -> None:
        """Schedule the silences and restarts (call once the run started)."""
        at = self.run.scheduler.at
        for fault in self.schedule.faults:
            if fault.kind == "silent" and fault.target in self.run.controllers:
                at(fault.at, self._action(fault, "silenced", lambda n: self.run.controllers[n].crash()))
                at(fault.end, self._action(fault, None, lambda n: self.run.controllers[n].resume()))
            elif fault.kind == "restart" and fault.target in self.run.controllers:
                at(fault.at, self._action(fault, "killed", self._kill))
                at(fault.end, self._action(fault, "restarted", self._restart))

    def _action(self, fault: Fault, counted: str | None, do: Callable[[str], None]) -> Callable[[], None]:
        def act() -> None:
            if counted:
                self.counts[counted] += 1
            do(fault.target)
        return act

    def _kill(self, name: str) -> None:
        if not self.run.controllers[name].suspended:  # (killed already, by an overlapping fault)
            kill(self.run, name)

    def _restart(self, name: str) -> None:
        """Start the controller's process again; one that runs (an overlapping fault restarted
        it already) dies first, as a process restarted by its service manager does."""
        self._kill(name)
        restart(self.run, name, self.sinks[name], self._write)
        self.restarted.add(name)
        self._wrap(name)

    def frame_counts(self) -> Counter[str]:
        """Frames the controllers' and devices' injectors dropped, repeated, damaged, delayed."""
        counts: Counter[str] = Counter()
        for bus in self.buses:
            counts.update(bus.faults)
        if self.run.emulator is not None:
            for device in self.run.emulator.nodes.values():
                counts.update(device.frame_faults)
        return counts


def _slow_scans(node: ControllerNode, scheduler: Scheduler, windows: list[Fault],
                counts: Counter[str]) -> None:
    """The node's scans in a window start `amount` late and find the scan before overran, as its
    scan task measures it when the node's CPU or clock is slow (before the node starts: the scan
    task calls what `run_scan` is then)."""
    scan = node.run_scan

    def late_scan(timing: ScanTiming | None = None) -> bool:
        now = scheduler.now()
        open_ = [f for f in windows if f.at <= now < f.end]
        if timing is None and open_:
            counts["late scans"] += 1
            timing = ScanTiming(max(f.amount for f in open_), 0, True)
        return scan(timing)

    node.run_scan = late_scan  # type: ignore[method-assign]
