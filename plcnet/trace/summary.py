"""What a recording holds, in one pass: frames, rejections, firings, workpieces, faults, scan timing.

Works on any MCAP file: a recording without plcnet's other topics (one from `can_logger`, say)
still gets its frame statistics and bus load. Times are seconds since the recording's first
message. Scan timing is each node's last `/scan/stats` record, which covers its whole run. A global
transition fires its part in every participant; it counts once per firing, a round (the most any
single participant recorded, so a participant whose records are missing does not change the
count). Whether it went through the coordinator or directly follows from its recorded participants
by the coordinator table's rule (the system controller or three or more machines: coordinator; two
machines: direct). Each workpiece's route is read from its recorded route steps. Each hold
interval, and the time outside holds, gets its frames per second by kind (`plcnet.trace.holds`;
the kinds come from the caller, who may read message names). The bus load counts classic frames
with worst-case bit stuffing and CAN FD frames bit for bit, their data phase at the recording's
data bit rate (`plcnet.trace.busload`; the caller gives both, from the attached cell file).
"""

from __future__ import annotations

import re
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

from plcnet.trace.busload import BITRATES, RecordedBus, frame_bits, phase_load
from plcnet.trace.coordination import Announcer, RoundLatency, RoundTimer
from plcnet.trace.holds import HOLD_EDGES, FrameKey, FrameKinds, HoldReport, HoldSplitter
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import (
    NS_PER_S,
    CanFrame,
    CanRejected,
    CellEvent,
    EventKind,
    NetFiring,
    ScanStats,
    WireTiming,
    Workpiece,
    WorkpieceStep,
)
from plcnet.trace.wire import WireMeter, WireReport

UNKNOWN_NODE = "(unknown)"
LOAD_WINDOW_S = 1.0
SYSTEM_CONTROLLER = "system"
COORDINATOR, DIRECT = "coordinator", "direct"


def frame_key(frame_id: int, extended: bool) -> str:
    """Identifiers as candump writes them: 3 hex digits for 11-bit, 8 for 29-bit."""
    return f"0x{frame_id:08X}" if extended else f"0x{frame_id:03X}"


@dataclass(frozen=True)
class Event:
    time_s: float
    kind: str
    node: str | None
    text: str


@dataclass(frozen=True)
class RouteEntry:
    """One recorded step of a workpiece's route: an operation of the task done to it."""

    operation: str
    subtask: str | None
    workplace: str | None
    machines: tuple[str, ...]
    program: int | None
    time_s: float

    def to_json(self) -> dict[str, Any]:
        return {
            "operation": self.operation, "subtask": self.subtask, "workplace": self.workplace,
            "machines": list(self.machines), "program": self.program, "time_s": self.time_s,
        }


@dataclass(frozen=True)
class WorkpieceRoute:
    """A workpiece as the recording saw it: when it appeared, its route, where it was last, when it
    left (None: still in the cell when the recording ends)."""

    workpiece: str
    first_s: float
    position: str
    steps: tuple[RouteEntry, ...]
    left_s: float | None

    def to_json(self) -> dict[str, Any]:
        return {
            "workpiece": self.workpiece, "first_s": self.first_s, "position": self.position,
            "left_s": self.left_s, "steps": [step.to_json() for step in self.steps],
        }


def natural_key(name: str) -> tuple[Any, ...]:
    """G2 before G10: digits compare as numbers."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name))


def via_of(participants: set[str]) -> str:
    """How a global transition is synchronized, by the coordinator table's rule."""
    return COORDINATOR if SYSTEM_CONTROLLER in participants or len(participants) >= 3 else DIRECT


@dataclass(frozen=True)
class TraceSummary:
    path: str
    messages: int
    duration_s: float
    frames: int
    error_frames: int
    frames_by_id: dict[str, int]
    frames_by_node: dict[str, int]
    bus_bits: int
    bus_load: dict[int, float]
    bus_load_peak: dict[int, float]
    rejected_by_reason: dict[str, int]
    firings: dict[str, dict[str, int]]
    global_firings: dict[str, int]
    workpieces: dict[str, str]
    faults: tuple[Event, ...]
    holds: tuple[Event, ...]
    scan: dict[str, dict[str, Any]]
    truncated: str | None = None
    topics: dict[str, int] = field(default_factory=dict)
    global_via: dict[str, str] = field(default_factory=dict)  # gid -> coordinator | direct
    routes: tuple[WorkpieceRoute, ...] = ()  # in order of appearance
    hold_report: HoldReport | None = None  # hold intervals and frames per second in and out of them
    wire: WireReport | None = None  # a timed simulated wire's figures (`/can/wire`), if recorded
    rounds: dict[str, RoundLatency] = field(default_factory=dict)  # last Report/Sync -> firings
    fd_frames: int = 0  # CAN FD frames among `frames`
    switching_frames: int = 0  # of those, the ones that switch bit rate (BRS)
    data_phase_bits: int = 0  # of `bus_bits`, those sent at the data bit rate (FD frames that switch)
    bitrate: int | None = None  # the recording's nominal bit rate, where it says
    data_bitrate: int | None = None  # its CAN FD data phase's, where it says
    rates_from: str | None = None  # where those come from (None: no caller said)

    def global_rounds(self, via: str | None = None) -> int:
        """Firings of global transitions, each once (a round); of those synchronized `via` only."""
        return sum(n for gid, n in self.global_firings.items()
                   if via is None or self.global_via.get(gid) == via)

    def to_json(self) -> dict[str, Any]:
        def events(items: tuple[Event, ...]) -> list[dict[str, Any]]:
            return [{"time_s": e.time_s, "kind": e.kind, "node": e.node, "text": e.text} for e in items]

        return {
            "path": self.path,
            "messages": self.messages,
            "duration_s": self.duration_s,
            "topics": self.topics,
            "frames": self.frames,
            "error_frames": self.error_frames,
            "frames_by_id": self.frames_by_id,
            "frames_by_node": self.frames_by_node,
            "bus_bits": self.bus_bits,
            "bus_load": {str(rate): load for rate, load in self.bus_load.items()},
            "bus_load_peak": {str(rate): load for rate, load in self.bus_load_peak.items()},
            "fd_frames": self.fd_frames,
            "switching_frames": self.switching_frames,
            "data_phase_bits": self.data_phase_bits,
            "bitrate": self.bitrate,
            "data_bitrate": self.data_bitrate,
            "rates_from": self.rates_from,
            "rejected": sum(self.rejected_by_reason.values()),
            "rejected_by_reason": self.rejected_by_reason,
            "firings": self.firings,
            "global_firings": self.global_firings,
            "global_rounds": {
                "total": self.global_rounds(), COORDINATOR: self.global_rounds(COORDINATOR),
                DIRECT: self.global_rounds(DIRECT),
            },
            "global_via": self.global_via,
            "workpieces": self.workpieces,
            "routes": {route.workpiece: route.to_json() for route in self.routes},
            "faults": events(self.faults),
            "holds": events(self.holds),
            "bus_in_holds": None if self.hold_report is None else self.hold_report.to_json(),
            "scan": self.scan,
            "wire": None if self.wire is None else self.wire.to_json(),
            "round_latency": {gid: rounds.to_json() for gid, rounds in self.rounds.items()},
            "truncated": self.truncated,
        }


NOTICED = frozenset({EventKind.FAULT, EventKind.HOLD})


def summarise(
    reader: TraceReader, kinds: FrameKinds | None = None, announcer: Announcer | None = None,
    bus: RecordedBus | None = None,
) -> TraceSummary:
    """Read the whole recording once and count what it holds (a damaged one raises
    `CorruptRecording`; a cut one is summarised as far as it goes). `kinds` tells the frames
    apart by kind in and out of holds (without it they are all "other"); `announcer` tells the
    Reports and Syncs of global transitions, to time their rounds (without it, not timed); `bus`
    times CAN FD frames and gives the recording's bit rates (without it, FD frames are counted
    as classic ones at the nominal rate)."""
    by_id: Counter[FrameKey] = Counter()  # of the stretch of time being read (see `holds`)
    holds = HoldSplitter()
    tail: list[FrameKey] = []  # the frames counted at `tail_ns`, the latest frame's time
    tail_ns = -1
    by_node: Counter[str] = Counter()
    rejected: Counter[str] = Counter()
    firings: defaultdict[str, Counter[str]] = defaultdict(Counter)
    global_parts: defaultdict[str, Counter[str]] = defaultdict(Counter)
    workpieces: dict[str, str] = {}
    routes: dict[str, _RouteBuilder] = {}
    events: list[CellEvent] = []
    scan: dict[str, dict[str, Any]] = {}
    bits_by_window: Counter[int] = Counter()  # bits at the nominal rate
    fast_by_window: Counter[int] = Counter()  # bits at the data rate (FD frames that switch)
    phase_bits = bus.phase_bits if bus is not None else None
    first_ns = reader.first_log_time_ns()  # of any topic: times count from the first message
    frames = error_frames = bus_bits = fd_frames = switching = fast_bits = 0
    window_ns = int(LOAD_WINDOW_S * NS_PER_S)
    wire = WireMeter()
    rounds = RoundTimer()
    announcing = announcer.ids if announcer is not None else frozenset()
    kinds_read = (CanFrame, CanRejected, NetFiring, Workpiece, CellEvent, ScanStats, WireTiming)
    for record in reader.records(*kinds_read):
        stamp = record.time_ns
        if first_ns is None:  # no chunk index: messages outside chunks
            first_ns = stamp
        if isinstance(record, CanFrame):
            frame = record.frame
            frames += 1
            by_node[record.node or UNKNOWN_NODE] += 1
            key = None if frame.error else (frame.extended, frame.frame_id)
            if stamp != tail_ns:
                tail_ns, tail = stamp, [key]
            else:
                tail.append(key)
            by_id[key] += 1
            if key is None:
                error_frames += 1
                continue
            window = (stamp - first_ns) // window_ns
            if frame.fd and phase_bits is not None:
                fd_frames += 1
                bits, fast = phase_bits(frame)
                if not frame.brs:
                    bits, fast = bits + fast, 0
                else:
                    switching += 1
                    fast_by_window[window] += fast
                    fast_bits += fast
                    bus_bits += fast
            else:
                bits = frame_bits(0 if frame.remote else len(frame.data), frame.extended)
            bus_bits += bits
            bits_by_window[window] += bits
            if frame.frame_id in announcing and not frame.extended and announcer is not None:
                number = announcer.number(frame.frame_id, frame.data)
                if number is not None:
                    rounds.announced(stamp, number)
        elif isinstance(record, WireTiming):
            wire.add(record)
        elif isinstance(record, CanRejected):
            rejected[record.reason] += 1
        elif isinstance(record, NetFiring):
            firings[record.controller][record.transition] += 1
            if record.global_id is not None:
                global_parts[record.global_id][record.controller] += 1
                rounds.fired(stamp, record.controller, record.global_id)
        elif isinstance(record, Workpiece):
            key = str(record.workpiece)
            workpieces[key] = record.position
            route = routes.get(key)
            if route is None:
                route = routes[key] = _RouteBuilder(stamp)
            if record.step is not None:
                route.steps.append((stamp, record.step))
                if record.step.left:
                    route.left_ns = stamp
        elif isinstance(record, CellEvent):
            if record.kind in NOTICED:
                events.append(record)
            if record.kind in HOLD_EDGES:
                by_id = holds.split(record, by_id, tail if tail_ns == stamp else ())
        elif isinstance(record, ScanStats):
            scan[record.node] = record.timing()
    start, last_ns = reader.log_times or (0, 0)
    hold_report, counted = holds.finish(by_id, start, last_ns, kinds)
    known = {key: n for key, n in counted.items() if key is not None}  # error frames have no id
    gids = sorted(global_parts, key=natural_key)
    duration_s = (last_ns - start) / NS_PER_S
    window_s = min(LOAD_WINDOW_S, duration_s)
    rates = BITRATES
    if bus is not None and bus.bitrate and bus.bitrate not in rates:
        rates = tuple(sorted((*rates, bus.bitrate)))

    def data_rate(rate: int) -> int:
        return rate if bus is None else bus.data_rate(rate)

    def peak(rate: int) -> float:
        windows = bits_by_window.keys() | fast_by_window.keys()
        return max((phase_load(bits_by_window[w], fast_by_window[w], window_s, rate, data_rate(rate))
                    for w in windows), default=0.0)

    ordered_events = [
        Event((e.time_ns - start) / NS_PER_S, e.kind.value, e.node, e.text) for e in events
    ]
    return TraceSummary(
        path=reader.path,
        messages=reader.message_count or 0,
        duration_s=duration_s,
        frames=frames,
        error_frames=error_frames,
        frames_by_id={frame_key(fid, ext): n for (ext, fid), n in sorted(known.items())},
        frames_by_node=dict(sorted(by_node.items())),
        bus_bits=bus_bits,
        bus_load={rate: phase_load(bus_bits - fast_bits, fast_bits, duration_s, rate, data_rate(rate))
                  for rate in rates},
        bus_load_peak={rate: peak(rate) for rate in rates},
        rejected_by_reason=dict(rejected.most_common()),
        firings={name: dict(sorted(counts.items())) for name, counts in sorted(firings.items())},
        global_firings={gid: max(global_parts[gid].values()) for gid in gids},
        global_via={gid: via_of(set(global_parts[gid])) for gid in gids},
        workpieces=workpieces,
        routes=tuple(route.build(key, workpieces[key], start) for key, route in routes.items()),
        faults=tuple(e for e in ordered_events if e.kind == EventKind.FAULT),
        holds=tuple(e for e in ordered_events if e.kind == EventKind.HOLD),
        scan=dict(sorted(scan.items())),
        truncated=reader.truncation.line() if reader.truncation else None,
        topics=dict(sorted(reader.topic_counts.items())),
        hold_report=hold_report,
        wire=wire.report(),
        rounds=rounds.results(),
        fd_frames=fd_frames,
        switching_frames=switching,
        data_phase_bits=fast_bits,
        bitrate=None if bus is None else bus.bitrate,
        data_bitrate=None if bus is None else bus.data_bitrate,
        rates_from=None if bus is None else bus.source,
    )


@dataclass
class _RouteBuilder:
    """A workpiece's route while the recording is read (mutable; `build` freezes it)."""

    first_ns: int
    steps: list[tuple[int, WorkpieceStep]] = field(default_factory=list)
    left_ns: int | None = None

    def build(self, workpiece: str, position: str, start_ns: int) -> WorkpieceRoute:
        def seconds(stamp: int) -> float:
            return (stamp - start_ns) / NS_PER_S

        steps = tuple(
            RouteEntry(step.operation, step.subtask, step.workplace, step.machines, step.program,
                       seconds(stamp))
            for stamp, step in self.steps
        )
        left = None if self.left_ns is None else seconds(self.left_ns)
        return WorkpieceRoute(workpiece, seconds(self.first_ns), position, steps, left)


@dataclass(frozen=True)
class FiringRow:
    """One line of the paper's Table 2: when, which transition, the places marked after it."""

    step: int
    time_s: float
    transition: str
    global_id: str | None
    marking: tuple[str, ...]


def controllers(reader: TraceReader) -> list[str]:
    """The controllers that fired anything, in order of their first firing."""
    seen: dict[str, None] = {}
    for firing in reader.records(NetFiring):
        seen.setdefault(firing.controller, None)
    return list(seen)


def firing_table(reader: TraceReader, controller: str) -> list[FiringRow]:
    """The firing sequence of one controller, times since the recording's first message."""
    start = reader.first_log_time_ns() or 0
    rows: list[FiringRow] = []
    for firing in reader.records(NetFiring):
        if firing.controller != controller:
            continue
        rows.append(
            FiringRow(
                step=len(rows) + 1,
                time_s=(firing.time_ns - start) / NS_PER_S,
                transition=firing.transition,
                global_id=firing.global_id,
                marking=firing.marking,
            )
        )
    return rows
