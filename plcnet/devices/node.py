"""One emulated machine on the bus: its firmware behind its own bus object and E2E endpoint.

The node knows only its own two messages (`<M>_Command` in, `<M>_Status` out): its receive filter
passes only its command (and the operator's `TakeOut`), and its E2E check rejects and counts what
of those is damaged, exactly as a device's hardware filter and E2E check would. A firmware cycle
task (every `cycle_s`) drains the bus, hands each
accepted command to the firmware and publishes Status when it changed; Status also goes out at the
message's cycle time (the DBC's GenMsgCycleTime) and at once when the firmware itself changes
state. Frame faults (drop, corrupt, duplicate, delay), crashes and babbling are applied here.
`taps` see every frame the node sends or receives (the recorder's hook). An exception in the
node's cycle or in publishing its Status latches the firmware's internal fault (State=fault,
Error=internal): the device goes on answering, its controller faults and the cell holds.

The node also hears the operator's `TakeOut` frame for its node id (`plcnet.fieldbus.operator_dbc`,
what `plcnet home` sends): the emulated plant's stand-in for a person taking workpieces out of the
machine by hand (`plcnet.devices.takeout`). It is heard only while the firmware runs no command.
"""

from __future__ import annotations

import random
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import can
from cantools.database.can import Database

from plcnet.clock import Scheduler, Task
from plcnet.devices.faults import FaultPlan
from plcnet.devices.firmware import Firmware, Timer
from plcnet.devices.takeout import take_out
from plcnet.fieldbus import BusPort, Endpoint, Frame, Function, Rejected, device_node, message_name
from plcnet.fieldbus.e2e import NODE_COUNTER_GAP
from plcnet.fieldbus.operator_dbc import NODE_SIGNAL, TAKE_OUT, operator_database

DEFAULT_CYCLE_S = 0.002
DEFAULT_STATUS_CYCLE_S = 0.05
MAX_FRAMES_PER_CYCLE = 64  # a babbling bus cannot starve the firmware's cycle

Tap = Callable[[str, str, can.Message, float], None]  # (machine, "rx" | "tx", frame, time)


def device_database(database: Database, machine: str) -> Database:
    """The part of the cell database one device knows: its Command and its Status."""
    wanted = (message_name(machine, Function.COMMAND), message_name(machine, Function.STATUS))
    messages = [database.get_message_by_name(name) for name in wanted]
    return Database(messages=messages, nodes=[], strict=False)


class DeviceNode:
    """Firmware + bus port + cycle task + fault injection for one machine."""

    def __init__(
        self,
        firmware: Firmware,
        database: Database,
        bus: can.BusABC,
        scheduler: Scheduler,
        rng: random.Random,
        cycle_s: float = DEFAULT_CYCLE_S,
    ) -> None:
        self.firmware = firmware
        self.name = firmware.name
        self.scheduler = scheduler
        self.rng = rng
        self.cycle_s = cycle_s
        self.command_name = message_name(self.name, Function.COMMAND)
        self.status_name = message_name(self.name, Function.STATUS)
        mine = device_database(database, self.name)
        status = mine.get_message_by_name(self.status_name)
        self.status_cycle_s = (status.cycle_time or DEFAULT_STATUS_CYCLE_S * 1000) / 1000
        heard = Database(messages=[*mine.messages, operator_database().get_message_by_name(TAKE_OUT)],
                         nodes=[], strict=False)
        self.port = BusPort(bus, Endpoint(heard, device_node(self.name), NODE_COUNTER_GAP))
        # Its receive filter: only its command and the operator's TakeOut reach its E2E check.
        read = (self.command_name, TAKE_OUT)
        self.port.accept_only(heard.get_message_by_name(name).frame_id for name in read)
        self.taken_out = 0  # workpieces the operator took out of this machine (TakeOut frames)
        self.taps: list[Tap] = []
        self.crashed = False
        self.closed = False
        self.published = 0
        self.frame_faults: Counter[str] = Counter()  # dropped, corrupted, duplicated, delayed, babbled
        self._last_status: dict[str, Any] | None = None
        self._heard_status: dict[str, Any] | None = None  # the last Status that went out intact
        self.last_status_sent: can.Message | None = None  # the last Status that went on the wire
        self._seen_version = -1
        self._tasks: list[Task] = []
        self._babble: Task | None = None
        self._delayed: list[tuple[float, float, can.Message, bool]] = []  # (due, since, frame, wake)
        self._resume_babble: tuple[float, int] | None = None  # (origin, next index) of a restore
        # Frames that had reached the node's bus when its state was saved, read before the bus.
        self._pending: deque[can.Message] = deque()
        firmware.listeners.append(lambda _fw: self.publish())

    @property
    def faults(self) -> FaultPlan:
        return self.firmware.faults

    @property
    def endpoint(self) -> Endpoint:
        return self.port.endpoint

    @property
    def rejected(self) -> int:
        """Frames the E2E receiver refused (of those its filter passed: damaged commands)."""
        return sum(self.endpoint.rejected.values())

    # --- life ---------------------------------------------------------------------------------
    def start(self, cyclic: bool = True) -> None:
        """Schedule the node's tasks; `cyclic=False` leaves the cycle and cyclic Status to a caller
        that runs several nodes' cycles in one task (the emulator: fewer scheduler entries)."""
        if self.crashed:  # restored after its crash: silent for good
            return
        every = self.scheduler.every
        if cyclic:
            self._tasks.append(every(self.cycle_s, self.cycle, f"{self.name}.cycle"))
            # the first cycle publishes the first Status (it differs from none); cyclic ones follow
            first = self.scheduler.now() + self.status_cycle_s
            self._tasks.append(every(self.status_cycle_s, self.publish_cyclic, f"{self.name}.status", first))
        plan = self.faults
        if plan.crash_at is not None:
            self._tasks.append(self.scheduler.at(plan.crash_at, self.crash, f"{self.name}.crash"))
        if plan.babble_period_s is not None:
            origin, index = self._resume_babble or (plan.babble_start_s, 0)
            period = plan.babble_period_s
            self._babble = every(period, self.babble, f"{self.name}.babble", start=origin, index=index)
            self._tasks.append(self._babble)

    def crash(self) -> None:
        """Fall silent for good: no frames in or out, the running command never ends."""
        if self.crashed:
            return
        self.crashed = True
        self.firmware.halt()
        self._cancel()
        self.port.close()  # a dead node's receive queue must not fill up and block the senders

    def close(self) -> None:
        self._cancel()
        if not self.closed:
            self.closed = True
            if not self.crashed:
                self.port.close()

    def _cancel(self) -> None:
        for task in self._tasks:
            task.cancel()
        self._tasks.clear()

    # --- cycle --------------------------------------------------------------------------------
    def cycle(self) -> bool:
        """Drain the bus, execute accepted commands, publish Status if the plant changed it.

        True when it did something (frames came in or the world changed), so that an event-driven
        emulator looks again at its next cycle.
        """
        if self.crashed or self.closed:
            return False
        try:
            return self._cycle()
        except Exception as exc:  # an emulator bug is the device's internal fault, not the run's end
            self.firmware.internal("cycle", exc)
            return True

    def _cycle(self) -> bool:
        received = self._receive(MAX_FRAMES_PER_CYCLE)
        for item in received:
            now = self.scheduler.now()
            for tap in self.taps:
                tap(self.name, "rx", item.message, now)
            if isinstance(item, Frame) and item.name == self.command_name:
                self.firmware.command(item.signals)
            elif isinstance(item, Frame) and item.name == TAKE_OUT:
                self._take_out(item.signals)
        version = self.firmware.plant.version
        changed = version != self._seen_version
        if changed:  # another machine changed the world: maybe my sensors
            self._seen_version = version
            if self.firmware.status() != self._last_status:
                self.publish()
        return bool(received) or changed

    def _receive(self, limit: int) -> list[Frame | Rejected]:
        """What arrived, checked: first what was waiting when the state was saved, then the bus."""
        pending, decode = self._pending, self.endpoint.decode
        items: list[Frame | Rejected] = []
        while pending and len(items) < limit:
            items.append(decode(pending.popleft()))
        if len(items) < limit:
            items.extend(self.port.receive(limit - len(items)))
        return items

    def _take_out(self, signals: dict[str, Any]) -> None:
        """The operator takes this machine's workpieces out (not while it runs a command)."""
        firmware = self.firmware
        if signals.get(NODE_SIGNAL) != firmware.machine.node or firmware.running is not None:
            return
        self.taken_out += len(take_out(firmware.plant, self.name, self.scheduler.now()))
        firmware.changed()  # the world changed: every machine's sensors look again

    def publish_cyclic(self) -> None:
        """The periodic Status: it only refreshes what receivers know, so it wakes nobody, unless
        the last Status that said something new did not reach them intact (lost, damaged, held
        back): then this one brings the news."""
        self.publish(wake=None)

    def publish(self, wake: bool | None = True) -> None:
        """Send the Status now; `wake` None: wake receivers only if it says what they have not had."""
        if self.crashed or self.closed:
            return
        try:
            status = self.firmware.status()
            msg = self.port.endpoint.encode(self.status_name, status)
            self._last_status = status
            self.published += 1
            if wake is None:
                wake = status != self._heard_status
            if self._transmit(msg, wake):
                self._heard_status = status
        except Exception as exc:
            # Latched once (the fault's own Status is published from here); a Status that cannot
            # be built even then leaves the device silent, which its controller sees as well.
            self.firmware.internal("status", exc)

    # --- the wire, with injected faults ---------------------------------------------------------
    def _transmit(self, msg: can.Message, wake: bool = True) -> bool:
        """Send with the plan's frame faults; whether it reached the bus intact now."""
        plan = self.faults
        intact = True
        if plan.touches_frames and plan.frames_at(self.scheduler.now()):
            rng = self.rng
            if plan.drop and rng.random() < plan.drop:
                self.frame_faults["dropped"] += 1
                return False
            if plan.corrupt and rng.random() < plan.corrupt:
                data = bytearray(msg.data)
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)  # CRC-8 catches every 1-bit error
                msg = _copy(msg, bytes(data))
                self.frame_faults["corrupted"] += 1
                intact, wake = False, True  # receivers reject it at once, as scanning every cycle
            if plan.delay and rng.random() < plan.delay:
                self.frame_faults["delayed"] += 1
                now = self.scheduler.now()
                self._delay((now + max(0.0, plan.delay_s), now, msg, wake))
                return False
            if plan.duplicate and rng.random() < plan.duplicate:
                self.frame_faults["duplicated"] += 1
                self._send(_copy(msg, msg.data), wake)  # two frames on the wire, each its own
        self._send(msg, wake)
        return intact

    def _delay(self, entry: tuple[float, float, can.Message, bool]) -> None:
        """Send a held-back frame at its due time."""

        def send() -> None:
            self._delayed.remove(entry)
            self._send(entry[2], entry[3])
            self._heard_status = None  # receivers may hold what it says now, older than the last

        self._delayed.append(entry)
        self.scheduler.at(entry[0], send, f"{self.name}.delayed")

    def _send(self, msg: can.Message, wake: bool = True) -> None:
        if self.crashed or self.closed:
            return
        now = self.scheduler.now()
        if self.port.send_raw(msg, self.status_name, wake):
            self.last_status_sent = msg
            for tap in self.taps:
                tap(self.name, "tx", msg, now)

    # --- saved state ----------------------------------------------------------------------------
    def saved(self) -> dict[str, Any]:
        """The node as JSON: its firmware, E2E counters, random stream, frames held back, what it
        last published, where its babbling is on its grid, and the frames that reached its bus
        and wait for its next cycle (taken off the bus now, read first by that cycle)."""
        endpoint = self.endpoint
        babble = self._babble
        if not (self.crashed or self.closed):  # what reached the bus and waits for the next cycle
            while (msg := self.port.bus.recv(0)) is not None:
                self._pending.append(msg)
        return {
            "firmware": self.firmware.saved(),
            "crashed": self.crashed,
            "taken_out": self.taken_out,
            "published": self.published,
            "frame_faults": dict(self.frame_faults),
            "last_status": self._last_status,
            "heard_status": self._heard_status,
            "last_status_sent": None if self.last_status_sent is None else _frame_json(self.last_status_sent),
            "seen_version": self._seen_version,
            "random": random_json(self.rng),
            "endpoint": {
                "tx": endpoint.tx_counters(),
                # the receive side has no accessor; the controllers' continuation reads it the same way
                "rx": {str(i): c for i, c in endpoint._rx_counter.items()},
                "accepted": endpoint.accepted, "rejected": dict(endpoint.rejected), "lost": endpoint.lost,
            },
            "delayed": [{"due": due, "since": since, "frame": _frame_json(msg), "wake": wake}
                        for due, since, msg, wake in self._delayed],
            "babble": None if babble is None else {"origin": babble.origin, "index": babble.index},
            "received": [_frame_json(msg) for msg in self._pending],
        }

    def restore(self, state: dict[str, Any]) -> list[Timer]:
        """Take over `saved()` before `start` (the plant restored first); the timers to schedule
        again (the firmware's command in progress, frames held back)."""
        timers = self.firmware.restore(state["firmware"])
        self.taken_out, self.published = int(state["taken_out"]), int(state["published"])
        self.frame_faults = Counter({str(k): int(v) for k, v in state["frame_faults"].items()})
        self._last_status = state["last_status"]
        self._heard_status = state.get("heard_status", self._last_status)  # absent in older states
        sent = state["last_status_sent"]
        self.last_status_sent = None if sent is None else _frame_of(sent)
        self._seen_version = int(state["seen_version"])
        random_restore(self.rng, state["random"])
        endpoint, counters = self.endpoint, state["endpoint"]
        endpoint.continue_counters(dict(counters["tx"]))
        endpoint._rx_counter.clear()
        endpoint._rx_counter.update({int(k): int(v) for k, v in counters["rx"].items()})
        endpoint.accepted, endpoint.lost = int(counters["accepted"]), int(counters["lost"])
        endpoint.rejected = Counter({str(k): int(v) for k, v in counters["rejected"].items()})
        babble = state["babble"]
        self._resume_babble = None if babble is None else (float(babble["origin"]), int(babble["index"]))
        self._pending = deque(_frame_of(frame) for frame in state.get("received", ()))
        if state["crashed"]:
            self.crashed = True
            self.firmware.halt()
            self.port.close()
            return []
        for held in state["delayed"]:
            entry = (float(held["due"]), float(held["since"]), _frame_of(held["frame"]), bool(held["wake"]))
            timers.append((entry[0], entry[1], lambda entry=entry: self._delay(entry)))
        return timers

    def babble(self) -> None:
        """Send one garbage frame: any 11-bit id, any length, any bytes."""
        plan = self.faults
        now = self.scheduler.now()
        if plan.babble_stop_s is not None and now >= plan.babble_stop_s:
            return
        rng = self.rng
        length = rng.randrange(9)
        msg = can.Message(
            arbitration_id=rng.randrange(0x800),
            data=bytes(rng.randrange(256) for _ in range(length)),
            is_extended_id=False,
        )
        self.frame_faults["babbled"] += 1
        if self.port.send_raw(msg, "babble"):
            for tap in self.taps:
                tap(self.name, "tx", msg, now)


def _frame_json(msg: can.Message) -> dict[str, Any]:
    return {"id": msg.arbitration_id, "data": bytes(msg.data).hex()}


def _frame_of(data: dict[str, Any]) -> can.Message:
    return _copy(can.Message(arbitration_id=int(data["id"])), bytes.fromhex(data["data"]))


def random_json(rng: random.Random) -> list[Any]:
    """`random.Random.getstate()` as JSON."""
    version, internal, gauss = rng.getstate()
    return [version, list(internal), gauss]


def random_restore(rng: random.Random, state: list[Any]) -> None:
    version, internal, gauss = state
    rng.setstate((version, tuple(internal), gauss))


def _copy(msg: can.Message, data: bytes | bytearray) -> can.Message:
    return can.Message(
        arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False, dlc=len(data),
        is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,  # a secured cell's (plcnet.fieldbus.secoc)
    )
