"""No global transition fired on a stale report, judged from the wire.

A coordinated round is a promise: each machine participant's Report "enabled" of the round's
sequence number, then the coordinator's Fire of that number. What the coordinator believes it
received is its own view; what the wire carried is not. `PromiseWatch` listens on the run's
simulated wire (every frame as it arrived, after every injected fault) and checks that the first
intact Fire of each (global transition, sequence number) came after an intact Report of that
number from every machine participant. A Fire sent again (the same number) is an answer, not a
new round, and a damaged frame (its E2E checksum wrong) counts as neither: no receiver takes it.
A coordinator that takes a Report of an earlier round for the coming one (a repeated or late
Report crossing the round's Fire) fires rounds nobody promised, which this sees even when the
plant happens to survive it. On a clean run the same watch says when each round's last Report
came (`rounds`), where the fuzzer aims its faults.
"""

from __future__ import annotations

from plcnet.control.plan import Via
from plcnet.control.protocol import next_seq
from plcnet.fieldbus import Frame, Function, ReportState, controller_of, function_of, messages_by_id
from plcnet.fieldbus.endpoint import Endpoint
from plcnet.fieldbus.simbus import WireFrame
from plcnet.fuzz.schedule import Round
from plcnet.runtime.cellrun import CellRun

SHOWN = 5  # problems listed (the rest counted)


class PromiseWatch:
    """Reports and Fires as the wire carried them; `problems()` the rounds fired unpromised."""

    def __init__(self, run: CellRun) -> None:
        self.endpoint = Endpoint(run.database)  # checks E2E (counters forgotten per frame)
        messages = messages_by_id(run.database)
        self.functions = {frame_id: function_of(m.name) for frame_id, m in messages.items()}
        self.specs = {s.number: s for s in run.plan.globals if s.via is Via.COORDINATOR}
        self.by_gid = {s.gid: s for s in self.specs.values()}
        self.promised: dict[tuple[str, str, int], float] = {}  # (participant, gid, seq) -> when
        self.fired: dict[tuple[str, int], float] = {}  # (gid, seq) -> when first
        self.unpromised: list[str] = []
        self.listening = run.sim_wire is not None
        if run.sim_wire is not None:
            run.sim_wire.on_arrival.append(self.arrived)

    def arrived(self, frame: WireFrame) -> None:
        function = None if frame.is_extended_id else self.functions.get(frame.arbitration_id)
        if function is not Function.REPORT and function is not Function.FIRE:
            return
        self.endpoint.forget(frame.arbitration_id)
        decoded = self.endpoint.decode(frame)
        if not isinstance(decoded, Frame):
            return
        signals = decoded.signals
        spec = self.specs.get(int(signals["GlobalId"]))
        if spec is None:
            return
        seq = int(signals["Sequence"])
        if function is Function.REPORT:
            node = controller_of(decoded.sender)
            if node is not None and signals["State"] == ReportState.ENABLED:
                self.promised.setdefault((node, spec.gid, seq), frame.timestamp)
            return
        if (spec.gid, seq) in self.fired:
            return
        self.fired[(spec.gid, seq)] = frame.timestamp
        coming = next_seq(seq)  # its number's last use was 254 rounds ago: forget it
        if self.fired.pop((spec.gid, coming), None) is not None:
            for machine in spec.machines:
                self.promised.pop((machine, spec.gid, coming), None)
        missing = [m for m in spec.machines if (m, spec.gid, seq) not in self.promised]
        if missing:
            self.unpromised.append(f"{spec.gid} round {seq} fired at {frame.timestamp:.3f} s without "
                                   f"{', '.join(missing)}'s Report of it on the wire")

    def rounds(self) -> list[Round]:
        """Each coordinated round fired on a promise, with the Report that completed it."""
        found = []
        for (gid, seq), at in self.fired.items():
            spec = self.by_gid[gid]
            reports = [(self.promised[key], key[0]) for key in ((m, gid, seq) for m in spec.machines)
                       if key in self.promised]
            if len(reports) == len(spec.machines):
                last_at, last = max(reports)
                found.append(Round(at, spec.participants, last, last_at))
        return found

    def problems(self) -> list[str]:
        found = self.unpromised[:SHOWN]
        if len(self.unpromised) > SHOWN:
            found.append(f"{len(self.unpromised) - SHOWN} more round(s) fired unpromised")
        return found
