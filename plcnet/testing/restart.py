"""A controller killed and started again inside one process: what a process restart leaves.

`plcnet run --node` in its own process restarts from its state file alone; in a test on the
simulated clock the same happens when the old controller object is thrown away (nothing of its
memory survives but what it retained) and a new one is built from the plan and restored from the
retained document. `MemoryRetain` is the state file of such a test: the last document written.

A recorded run says where a controller came back and with what (`restart(record=...)`): a
`/snapshot` of part 0 at the restart, holding the retained-state document the new controller
loads (the serialization a state file and a rotated recording's part hold), so `replay --verify`
builds it again there from the same state and re-executes the new process too.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable, Mapping
from typing import Any

from plcnet.control.build import build_controller, controller_port
from plcnet.control.node import ControllerNode
from plcnet.control.retain import design_digest, envelope
from plcnet.fieldbus import bus_node
from plcnet.runtime.cellrun import CellRun
from plcnet.trace.records import RESTART_PART, Snapshot, TraceRecord, time_ns_of


class MemoryRetain:
    """A retained-state sink that keeps the last document, as JSON would give it back."""

    problem: str | None = None

    def __init__(self) -> None:
        self.state: dict[str, Any] | None = None
        self.writes = 0

    def write(self, state: Mapping[str, Any] | None, then: Callable[[], None] | None = None) -> None:
        if state is not None:
            self.state = json.loads(json.dumps(state))  # only what survives the file
            self.writes += 1
        if then is not None:
            then()

    def flush(self) -> None:
        pass


def retain_all(run: CellRun) -> dict[str, MemoryRetain]:
    """A memory sink for every controller of `run` (before it starts)."""
    sinks = {name: MemoryRetain() for name in run.controllers}
    for name, node in run.controllers.items():
        node.retain = sinks[name]
    return sinks


def kill(run: CellRun, name: str) -> None:
    """The process of controller `name` dies: it stops at once, mid-whatever, and says nothing."""
    node = run.controllers[name]
    node.crash()
    node.stop()


def restart(run: CellRun, name: str, sink: MemoryRetain | None,
            record: Callable[[TraceRecord], None] | None = None) -> ControllerNode:
    """A new controller `name` on the run's bus and clock, from `sink`'s retained state (None or an
    empty sink: a cold start), retaining into the same sink; `record` (a recorder's `write`) gets
    the `/snapshot` of the restart first."""
    old = run.controllers[name]
    old.port.close()
    if record is not None:
        state = sink.state if sink is not None else None
        document = {} if state is None else envelope(run.plan, design_digest(run.plan), name, state)
        now = run.scheduler.now()  # the start's float, which the new scan grid begins at
        record(Snapshot(time_ns_of(now), RESTART_PART, {name: document}, {name: {"started_at": now}}, {}))
    port = controller_port(run.database, name, run.open_bus(bus_node(name)))  # on the run's wire
    node = build_controller(run.plan, name, port, run.scheduler, run.observer)
    if sink is not None and sink.state is not None:
        node.restore(copy.deepcopy(sink.state))
    node.retain = sink
    if run.wire is not None:
        node.attach(run.wire)
    run.controllers[name] = node
    node.start()
    return node
