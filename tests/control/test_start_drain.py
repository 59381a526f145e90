"""A controller drops what queued on its bus before it started: a slow start is no skipped counter.

Why: a controller process opens its bus, then builds its nets and plan (seconds on a slow machine)
before its first scan. Frames queue meanwhile, and a socket whose buffer filled drops some, so the
first read of that queue finds a sender's alive counter skipping and refuses the frame (seen on
SocketCAN: a restarted controller refused each machine's Status once). What queued before the
start is stale: dropped unread, on record as a stale drain, counters forgotten; the first scan
reads the bus as it is from then on.
"""

from __future__ import annotations

import can

from plcnet.cell import load_cell
from plcnet.control.observer import NullObserver
from plcnet.fieldbus.endpoint import Endpoint
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.testing.hilcell import private_bus


class Inputs(NullObserver):
    """Every drain on record: (time, node, frames, stale), and every refusal."""

    def __init__(self) -> None:
        self.drains: list[tuple[float, str, list[can.Message], bool]] = []
        self.refused: list[tuple[str, str]] = []

    def inputs(self, time: float, node: str, messages: list[can.Message], **timing: object) -> None:
        self.drains.append((time, node, list(messages), bool(timing.get("stale"))))

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        self.refused.append((node, reason))


def test_frames_queued_before_a_start_are_dropped_on_record_and_no_counter_gap_is_refused() -> None:
    spec = private_bus()
    inputs = Inputs()
    run = CellRun(plan_for_cell(load_cell("cells/robot_cell.yaml")), bus=spec, clock="sim",
                  nodes=["R"], emulate=(), observers=[inputs])
    device = Endpoint(run.database, "R_DEV")
    robot_bus = can.Bus(interface="virtual", channel=spec.partition(":")[2])
    try:
        queued = []
        for counter in (0, 1, 2, 6):  # 3 to 5 lost: the socket's buffer was full
            device.continue_counters({"R_Status": counter})
            queued.append(device.encode("R_Status"))
            robot_bus.send(queued[-1])
        run.start()
        stale = [d for d in inputs.drains if d[3]]
        assert [(node, [bytes(m.data) for m in frames]) for _t, node, frames, _s in stale] == [
            ("R", [bytes(m.data) for m in queued])]
        assert stale[0][0] == run.scheduler.now() == 0.0

        robot_bus.send(device.encode("R_Status"))  # the next one after counter 6
        run.run(until=0.5)
        read = [m for _t, node, frames, is_stale in inputs.drains if node == "R" and not is_stale
                for m in frames if m.arbitration_id == queued[0].arbitration_id]
        assert len(read) == 1 and read[0].data[1] & 0x0F == 7, read
        assert inputs.refused == []
        assert sum(run.controllers["R"].port.endpoint.rejected.values()) == 0
    finally:
        robot_bus.shutdown()
        run.close()
