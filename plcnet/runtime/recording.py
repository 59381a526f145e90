"""The bridge from controllers and devices to the MCAP recorder.

Every frame is recorded once, by the node that sent it (its tap), with the simulated or real time
of the scheduler, so a recording made on the simulated clock replays exactly. Frames decoded and
rejected are recorded by the node that received them.
"""

from __future__ import annotations

from typing import Any

import can
from cantools.database.can import Database

from plcnet.control.stats import ScanSummary
from plcnet.net.engine import Firing
from plcnet.trace.recorder import Recorder
from plcnet.trace.schemas import EVENT_KINDS


class RecordingObserver:
    """An `Observer` (plcnet.control.observer) that writes to a `Recorder`."""

    def __init__(self, recorder: Recorder, database: Database, places: dict[str, tuple[str, ...]]) -> None:
        self.recorder = recorder
        self.database = database
        self.places = places  # controller -> its places in net order, for readable markings
        self._names: dict[int, Any] = {m.frame_id: m for m in database.messages}

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        order = self.places.get(node, ())
        marking = [p for p in order if p in firing.marking] if order else sorted(firing.marking)
        self.recorder.record_firing(
            node, firing.transition, marking, global_id=gid, commands=firing.commands, log_time=time
        )

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        self.recorder.record_gate(node, signal, value, log_time=time)

    def event(self, time: float, kind: str, node: str, text: str, **fields: Any) -> None:
        if kind not in EVENT_KINDS:
            fields = {**fields, "what": kind}
            kind = "info"
        self.recorder.record_event(kind, node, text, log_time=time, **fields)

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        self.recorder.record_frame(msg, node=node, direction=direction, log_time=time)
        message = self._names.get(msg.arbitration_id)
        if message is not None and not msg.is_extended_id:
            try:
                signals = message.decode(msg.data, decode_choices=True, scaling=True)
            except Exception:  # a frame we sent always decodes; a recorder never stops a run
                return
            self.recorder.record_decoded(
                message.name, {k: _plain(v) for k, v in signals.items()},
                frame_id=msg.arbitration_id, node=node, log_time=time,
            )

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        self.recorder.record_rejected(msg, node=node, reason=reason, detail=detail, log_time=time)

    def inputs(self, time: float, node: str, messages: list[can.Message]) -> None:
        self.recorder.record_inputs(node, messages, log_time=time)

    def scan_stats(self, time: float, summary: ScanSummary) -> None:
        self.recorder.record_scan_stats(
            summary.node, cycle_s=summary.cycle_s, scans=summary.scans,
            lateness_p50_s=summary.lateness_p50_s, lateness_p99_s=summary.lateness_p99_s,
            lateness_max_s=summary.lateness_max_s, overruns=summary.overruns,
            skipped=summary.skipped, log_time=time,
        )


def _plain(value: Any) -> Any:
    name = getattr(value, "name", None)
    return name if isinstance(name, str) else value
