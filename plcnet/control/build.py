"""Building a controller from the plan: the one place that knows which class runs which controller.

The runtime (`CellRun`), the replay and the tests all build controllers here, so a controller
replayed from a recording is built exactly as the run built it.
"""

from __future__ import annotations

import can
from cantools.database.can import Database

from plcnet.clock import Scheduler
from plcnet.control.intrusion import IntrusionWatch
from plcnet.control.machine import DEFAULT_RETRY_S, MachineController
from plcnet.control.node import ControllerNode
from plcnet.control.observer import FanOut, NullObserver, Observer
from plcnet.control.plan import SYSTEM, CellPlan
from plcnet.control.system import SystemController
from plcnet.fieldbus import BusPort, Endpoint, bus_node
from plcnet.fieldbus.e2e import NODE_COUNTER_GAP


def controller_port(
    database: Database, name: str, bus: can.BusABC, counter_gap: int = NODE_COUNTER_GAP
) -> BusPort:
    """The port of controller `name` (SYSTEM or a machine) on `bus`: it encodes what its node sends
    and takes a frame after up to `counter_gap - 1` lost ones of its sender (a replay passes the
    recorded run's, so a recording of an older run replays as it ran)."""
    return BusPort(bus, Endpoint(database, bus_node(name), counter_gap))


def build_controller(
    plan: CellPlan,
    name: str,
    port: BusPort,
    scheduler: Scheduler,
    observer: Observer | None = None,
    *,
    retry_s: float = DEFAULT_RETRY_S,
    watchdog_s: float | None = None,
    filtered: bool = True,
) -> ControllerNode:
    """The controller `name` of the plan (the system controller or a machine's), not started.

    `retry_s` is a machine controller's repeat time for unanswered reports and requests (the
    system controller repeats nothing on a timer); `watchdog_s` overrides the scan watchdog;
    `filtered`: its port receives only what it reads (`ControllerNode.reads`; False: every frame,
    as controllers did before acceptance filters, for replaying their recordings). A secured port
    (`Endpoint.secure`) gets an `IntrusionWatch` among the controller's observers.
    """
    me = plan.controller(name)
    watch: IntrusionWatch | None = None
    if port.endpoint.authenticator is not None:  # a secured cell: a burst of refused frames faults
        watch = IntrusionWatch()
        observer = FanOut(observer or NullObserver(), watch)
    node: ControllerNode
    if name == SYSTEM:
        node = SystemController(plan, me, port, scheduler, observer, watchdog_s)
    else:
        node = MachineController(plan, me, port, scheduler, observer, watchdog_s, retry_s=retry_s)
    if watch is not None:
        watch.node = node
    if filtered:
        database = port.endpoint.database
        port.accept_only(database.get_message_by_name(message).frame_id for message in node.reads())
    return node
