"""Controllers stepped from outside: frames delivered, scans and heartbeats at chosen times, resets,
and the state read back, through public methods only (what the replay relies on)."""

from __future__ import annotations

import gc
import logging
from pathlib import Path
from typing import Any

import can
import pytest
from cantools.database.can import Database

from plcnet.cell import SYSTEM
from plcnet.clock import Scheduler, SimClock
from plcnet.control.build import build_controller, controller_port
from plcnet.control.machine import MachineController
from plcnet.control.observer import NullObserver
from plcnet.control.plan import CellPlan
from plcnet.control.stepping import StepBus, SteppedController
from plcnet.control.system import SystemController
from plcnet.fieldbus import (
    Endpoint,
    Frame,
    Function,
    NodeState,
    bus_node,
    cell_database,
    device_node,
    message_name,
    system_message,
)
from plcnet.net.engine import Firing
from plcnet.rulebook import load
from plcnet.runtime.plan import plan_for_design

PAPER_CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"


@pytest.fixture(scope="module")
def plan() -> CellPlan:
    return plan_for_design(load(PAPER_CELL).design)


@pytest.fixture(scope="module")
def database(plan: CellPlan) -> Database:
    return cell_database(plan.cell)


class Outputs(NullObserver):
    """What a controller sent (decoded) and fired, in order."""

    def __init__(self, database: Database) -> None:
        self.reader = Endpoint(database)
        self.items: list[Frame | tuple[str, str | None] | tuple[str, str, str]] = []

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        decoded = self.reader.decode(msg)
        assert isinstance(decoded, Frame), decoded
        self.items.append(decoded)

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        self.items.append((firing.transition, gid))

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None:
        if kind != "start":
            self.items.append((kind, node, text))

    def take(self) -> list:
        items, self.items = self.items, []
        return items

    def frames(self, name: str) -> list[dict]:
        return [item.signals for item in self.items if isinstance(item, Frame) and item.name == name]


class Sender:
    """Encodes the frames of one bus node, its counters advancing as on the wire."""

    def __init__(self, database: Database, node: str) -> None:
        self.endpoint = Endpoint(database, node)

    def __call__(self, name: str, **signals: Any) -> can.Message:
        return self.endpoint.encode(name, signals)


def test_a_stepped_machine_controller_reports_then_fires_its_part_on_the_fire(
    plan: CellPlan, database: Database
) -> None:
    out = Outputs(database)
    cv1 = SteppedController(plan, "CV1", database, out)
    device, system = Sender(database, device_node("CV1")), Sender(database, bus_node(SYSTEM))
    status = message_name("CV1", Function.STATUS)
    fire = system_message(Function.FIRE)
    try:
        assert cv1.scan(0.0, [device(status, State="idle")])
        assert out.frames(message_name("CV1", Function.REPORT)) == [
            {"State": "enabled", "GlobalId": 1, "Sequence": 1, "Part": 0}]
        before = cv1.snapshot()
        assert before.state is NodeState.RUN and before.counts.reports_sent == 1
        assert before.counts.firings == 0 and "CV1.idle" in before.marking
        out.take()

        cv1.scan(0.01, [system(fire, GlobalId=1, Sequence=1)])
        assert ("G1", "G1") in out.items  # its part of G1, fired as a part of G1
        commands = out.frames(message_name("CV1", Function.COMMAND))
        assert [(c["Code"], c["Seq"]) for c in commands] == [("carry_in", 1)]
        after = cv1.snapshot()
        assert "CV1.idle" not in after.marking and after.counts.fires_done == after.counts.firings == 1
        out.take()

        cv1.scan(0.02, [system(fire, GlobalId=1, Sequence=1)])  # the same Fire again: a duplicate
        assert out.take() == [] and cv1.snapshot().counts.firings == 1
    finally:
        cv1.close()


def test_a_silent_device_faults_its_controller_and_the_reset_clears_it(
    plan: CellPlan, database: Database
) -> None:
    out = Outputs(database)
    cv1 = SteppedController(plan, "CV1", database, out)
    device = Sender(database, device_node("CV1"))
    status = message_name("CV1", Function.STATUS)
    try:
        cv1.scan(0.0, [device(status, State="idle")])
        silence = cv1.node.device_silence_s
        cv1.scan(0.0 + silence / 2)
        assert cv1.snapshot().faults == ()
        out.take()

        cv1.scan(silence + 0.1)
        faulted = cv1.snapshot()
        assert faulted.state is NodeState.FAULT
        assert faulted.faults == (f"CV1 device silent for {silence + 0.1:.3f} s",)
        assert out.frames(message_name("CV1", Function.FAULT)) == [{"Node": 2, "Code": "silent", "Detail": 0}]
        assert [b["State"] for b in out.frames(message_name("CV1", Function.HEARTBEAT))] == ["fault"]
        out.take()

        cv1.scan(silence + 0.2, [device(status, State="idle")], reset=True)
        assert [c["Code"] for c in out.frames(message_name("CV1", Function.COMMAND))] == ["reset"]
        assert cv1.snapshot().state is NodeState.RUN
    finally:
        cv1.close()


def test_the_stepped_coordinator_fires_once_every_participant_reported(
    plan: CellPlan, database: Database
) -> None:
    out = Outputs(database)
    system = SteppedController(plan, SYSTEM, database, out)
    cv1 = Sender(database, bus_node("CV1"))
    report = message_name("CV1", Function.REPORT)
    try:
        assert system.snapshot().marking == {"6", "8", "9"}
        system.scan(0.01, [cv1(report, State="enabled", GlobalId=1, Sequence=1, Part=0)])
        assert out.frames(system_message(Function.FIRE)) == [{"GlobalId": 1, "Sequence": 1}]
        assert ("1", "G1") in out.items
        fired = system.snapshot()
        assert fired.marking == {"1", "8", "9"}
        assert fired.counts.global_firings == fired.counts.firings == 1
        out.take()

        # The report again, for the round already fired: CV1 missed the Fire, which goes again.
        system.scan(0.02, [cv1(report, State="enabled", GlobalId=1, Sequence=1, Part=0)])
        assert out.frames(system_message(Function.FIRE)) == [{"GlobalId": 1, "Sequence": 1}]
        assert ("refire", SYSTEM, "G1 sent again to CV1") in out.items
        assert system.snapshot().counts.firings == 1
    finally:
        system.close()


def test_a_node_silent_for_three_heartbeats_holds_the_cell_until_the_reset(
    plan: CellPlan, database: Database
) -> None:
    out = Outputs(database)
    system = SteppedController(plan, SYSTEM, database, out)
    cv1 = Sender(database, bus_node("CV1"))
    beat = message_name("CV1", Function.HEARTBEAT)
    limit = 3 * system.heartbeat_s
    try:
        system.scan(0.1, [cv1(beat, State="run", Reports=0, Fires=0)])
        system.heartbeat(0.1)
        assert [b["State"] for b in out.frames(system_message(Function.HEARTBEAT))] == ["run"]
        system.scan(0.1 + limit)
        assert system.snapshot().hold_reason is None
        out.take()

        system.scan(0.11 + limit)
        held = system.snapshot()
        assert held.state is NodeState.HOLD and held.hold_reason == f"CV1 silent for {limit + 0.01:.3f} s"
        assert [b["State"] for b in out.frames(system_message(Function.HEARTBEAT))] == ["hold"]

        system.scan(0.2 + limit, [cv1(beat, State="run", Reports=0, Fires=0)], reset=True)
        resumed = system.snapshot()
        assert resumed.state is NodeState.RUN and resumed.hold_reason is None
    finally:
        system.close()


def test_a_controller_started_unscheduled_runs_only_when_stepped(plan: CellPlan, database: Database) -> None:
    stepped = SteppedController(plan, "R", database)
    scheduled = build_controller(plan, "R", controller_port(database, "R", StepBus()),
                                 Scheduler(SimClock()))
    try:
        stepped.advance(1.0)
        assert stepped.snapshot().counts == type(stepped.snapshot().counts)()  # nothing at all
        scheduled.start()
        scheduled.scheduler.run(until=1.0)
        assert scheduled.snapshot().counts.frames_sent >= 10  # its heartbeats at least
    finally:
        stepped.close()
        scheduled.port.close()


def test_build_controller_builds_what_the_plan_names(plan: CellPlan, database: Database) -> None:
    scheduler = Scheduler(SimClock())
    ports = [controller_port(database, name, StepBus()) for name in (SYSTEM, "R", "R")]
    try:
        system = build_controller(plan, SYSTEM, ports[0], scheduler)
        robot = build_controller(plan, "R", ports[1], scheduler, retry_s=0.25)
        assert isinstance(system, SystemController) and system.port.endpoint.node == "SYS"
        assert isinstance(robot, MachineController) and robot.participant.retry_s == 0.25
        assert robot.port.endpoint.node == bus_node("R")
        with pytest.raises(KeyError):
            build_controller(plan, "nobody", ports[2], scheduler)
    finally:
        for port in ports:
            port.close()


def test_a_retained_state_it_cannot_restore_raises_and_leaves_no_bus_open(
    plan: CellPlan, database: Database, caplog: pytest.LogCaptureFixture
) -> None:
    """A replay given a malformed state says so; the stepped controller's bus is closed behind it
    (python-can logged "StepBus was not properly shut down" once the half-made one was collected)."""
    with caplog.at_level(logging.WARNING, logger="can.bus"), pytest.raises(KeyError):
        SteppedController(plan, "R", database, retained={"marking": {}})
    gc.collect()
    assert not [r for r in caplog.records if "not properly shut down" in r.getMessage()]
