"""`plcnet replay FILE --verify`: re-execute every recorded controller and compare with the record.

The cell is rebuilt from the recording alone (its attached cell file, library and DBC files,
written to a temporary folder), and every controller named in the run metadata is built again on
a bus and a clock the replay sets (`plcnet.control.stepping`). The recording is walked once in
log-time order; for each controller the replay

- at each recorded scan (`/control/inputs`), feeds exactly the raw frames that scan read through a
  real `Endpoint` (so length, CRC and counter checks run again) and calls the controller's scan at
  the recorded scan time;
- runs a scan without inputs where the controller sent a frame, fired or logged an event at a time
  when it had no recorded scan (the recorder writes inputs only for scans that read something);
- hands the operator's reset to the controller at the scan where the record shows it took effect
  (a reset is a signal to the process, not a frame);
- lets the controller's own timers (the repeated command after a reset) run on that clock.

What the controller sends and fires is compared, in order, with what it sent and fired in the
recording: every frame byte for byte (Command, Report, Fire, Release, Sync, Fault: counters and
CRCs included) and every firing (transition, global id, marking after). Heartbeats come from a
periodic task beside the scan and carry the scan lateness, which a replay cannot reproduce: the
replay sends one where the recording has one (the periodic task, at its recorded time) unless the
scan itself just sent it (a fault or a hold), and compares its State only.

On the simulated clock a scan's time is start + k·cycle, computed as the scheduler computes it, so
the controller sees the very same float the run saw (a recording keeps nanoseconds); on the real
clock the recorded times are used as they are. What a replay cannot reproduce, and reports as a
divergence if it mattered: a scan-overrun watchdog trip (lateness is not recorded per scan) and a
frame whose send failed on the original bus (the record has no trace of it).
"""

from __future__ import annotations

import tempfile
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from itertools import groupby
from pathlib import Path
from typing import Any

import can
from cantools.database.can import Database

from plcnet.cell import load_cell
from plcnet.control.machine import DEFAULT_RETRY_S
from plcnet.control.observer import NullObserver
from plcnet.control.plan import CellPlan
from plcnet.control.retain import design_digest, opened, retained_attachment
from plcnet.control.stepping import SteppedController
from plcnet.errors import InputError
from plcnet.fieldbus import Function, cell_database, function_of, messages_by_id
from plcnet.fieldbus.e2e import CRC
from plcnet.net.engine import Firing
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.wording import CYCLES_WITH_WORK, plural
from plcnet.trace.reader import Truncation
from plcnet.trace.replay import (
    OPERATOR_EVENTS,
    FiredTransition,
    NodeEvent,
    Record,
    RecordedRun,
    ScanInputs,
    SentFrame,
    seconds,
)

TIMER_SLACK_S = 1e-6  # a recorded time is rounded to the nanosecond; timers due that close run first
GRID_SNAP_S = 1e-6  # a simulated-clock time this close to a scan deadline is that deadline


@dataclass(frozen=True)
class Output:
    """One thing a controller did, recorded or replayed: a frame sent or a transition fired."""

    time: float
    frame: can.Message | None = None
    firing: tuple[str, str | None, tuple[str, ...]] | None = None  # transition, gid, marking


@dataclass(frozen=True)
class Divergence:
    time: float
    node: str
    expected: str
    produced: str

    def line(self) -> str:
        return f"t={self.time:.6f} s {self.node}: expected {self.expected}, produced {self.produced}"


@dataclass
class NodeCounts:
    """What a replay compared: scans re-executed (the recording's scans with work), frames other
    than heartbeats (byte for byte), heartbeats (their State) and firings."""

    scans: int = 0
    frames: int = 0
    heartbeats: int = 0
    firings: int = 0


@dataclass(frozen=True)
class VerifyReport:
    path: str
    nodes: tuple[str, ...]
    divergence: Divergence | None
    truncation: Truncation | None
    counts: dict[str, NodeCounts]
    end_time: float

    @property
    def ok(self) -> bool:
        return self.divergence is None and self.truncation is None

    def lines(self) -> list[str]:
        scans = sum(c.scans for c in self.counts.values())
        frames = sum(c.frames for c in self.counts.values())
        beats = sum(c.heartbeats for c in self.counts.values())
        firings = sum(c.firings for c in self.counts.values())
        head = (
            f"{self.path}: {', '.join(self.nodes)} re-executed to t={self.end_time:.3f} s: "
            f"{plural(scans, 'scan')} ({CYCLES_WITH_WORK}), {plural(frames, 'frame')} sent byte for byte, "
            f"{plural(beats, 'heartbeat state')}, {plural(firings, 'firing')}"
        )
        if self.divergence is not None:
            return [f"{self.path}: divergence at {self.divergence.line()}", head + " before it"]
        lines = [head + " match the recording"]
        if self.truncation is not None:
            lines.append(f"truncated: {self.truncation.line()}; verified up to there")
        return lines


class _Capture(NullObserver):
    """Collects what the replayed controller sends and fires, in order."""

    def __init__(self, places: tuple[str, ...]) -> None:
        self.places = places
        self.out: deque[Output] = deque()

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        marking = tuple(p for p in self.places if p in firing.marking)
        self.out.append(Output(time, firing=(firing.transition, gid, marking)))

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        if direction == "tx":
            self.out.append(Output(time, frame=msg))


class _Describer:
    """Frames and firings as one readable phrase, with the DBC's names."""

    def __init__(self, database: Database) -> None:
        self.messages = messages_by_id(database)

    def name(self, msg: can.Message) -> str | None:
        message = self.messages.get(msg.arbitration_id)
        return None if message is None else message.name

    def signals(self, msg: can.Message) -> dict[str, Any]:
        message = self.messages.get(msg.arbitration_id)
        if message is None:
            return {}
        try:
            return dict(message.decode(bytes(msg.data), decode_choices=True, scaling=True))
        except Exception:  # a frame that does not decode is described by its bytes alone
            return {}

    def frame(self, msg: can.Message) -> str:
        values = " ".join(f"{k}={_plain(v)}" for k, v in self.signals(msg).items() if k != CRC)
        name = self.name(msg) or f"0x{msg.arbitration_id:03X}"
        return f"{name} {values} [{bytes(msg.data).hex(' ')}]".replace("  ", " ")

    def output(self, item: Output | None) -> str:
        if item is None:
            return "nothing"
        if item.frame is not None:
            return self.frame(item.frame)
        assert item.firing is not None
        transition, gid, marking = item.firing
        part = f" of {gid}" if gid else ""
        return f"firing {transition}{part} -> {{{', '.join(marking)}}}"


def _plain(value: Any) -> Any:
    name = getattr(value, "name", None)
    return name if isinstance(name, str) else value


class _NodeReplay:
    """One controller rebuilt on a stepping bus and clock, stepped through its part of the recording."""

    def __init__(
        self,
        plan: CellPlan,
        name: str,
        database: Database,
        describe: _Describer,
        *,
        origin: float,
        on_grid: bool,
        retry_s: float,
        counter_gap: int,
        retained: dict | None = None,
        retaining: bool = False,
    ) -> None:
        self.name = name
        self.capture = _Capture(tuple(p.name for p in plan.controller(name).net.places))
        # The replay calls scans and heartbeats at the recorded times.
        self.stepped = SteppedController(plan, name, database, self.capture, origin=origin, retry_s=retry_s,
                                         counter_gap=counter_gap, retained=retained, retaining=retaining)
        self.origin = origin
        self.on_grid = on_grid
        self.describe = describe
        self.counts = NodeCounts()
        self.last_scan_ns: int | None = None

    def close(self) -> None:
        self.stepped.close()

    # -- time --------------------------------------------------------------------------------

    def _exact(self, time_ns: int, period: float) -> float:
        """The float the run's scheduler had at this recorded time (on the simulated clock)."""
        t = seconds(time_ns)
        if self.on_grid:
            grid = self.origin + round((t - self.origin) / period) * period
            if abs(grid - t) <= GRID_SNAP_S:
                return grid
        return t

    def _advance(self, time_ns: int) -> None:
        """Run the controller's own timers that were due by this recorded time."""
        self.stepped.advance(seconds(time_ns) + TIMER_SLACK_S)

    # -- actions -----------------------------------------------------------------------------

    def _scan(self, time_ns: int, messages: Iterable[can.Message], reset: bool) -> None:
        self.stepped.scan(self._exact(time_ns, self.stepped.cycle_s), messages, reset=reset)
        self.last_scan_ns = time_ns
        self.counts.scans += 1

    def _heartbeat(self, time_ns: int) -> None:
        self.stepped.heartbeat(self._exact(time_ns, self.stepped.heartbeat_s))

    # -- one time step of the recording ------------------------------------------------------

    def step(self, records: list[Record]) -> Divergence | None:
        """Replay this controller's records of one recorded time (in file order)."""
        for index, record in enumerate(records):
            self._advance(record.time_ns)
            if isinstance(record, ScanInputs):
                extra = self._extra()
                if extra is not None:
                    return extra
                self._scan(record.time_ns, record.messages, _reset_follows(records, index))
            elif isinstance(record, NodeEvent):
                if self.last_scan_ns != record.time_ns:
                    extra = self._extra()
                    if extra is not None:
                        return extra
                    self._scan(record.time_ns, (), _reset_follows(records, index))
            else:
                divergence = self._compare(records, index)
                if divergence is not None:
                    return divergence
        return None

    def _compare(self, records: list[Record], index: int) -> Divergence | None:
        record = records[index]
        expected = _expected_output(record)
        is_beat = expected.frame is not None and self._is_heartbeat(expected.frame)
        produced = self.capture.out
        if not produced:
            if is_beat:
                self._heartbeat(record.time_ns)
            elif self.last_scan_ns != record.time_ns:
                self._scan(record.time_ns, (), _reset_follows(records, index))
        got = produced.popleft() if produced else None
        if got is None or not self._same(expected, got, is_beat):
            describe = self.describe.output
            return Divergence(expected.time, self.name, describe(expected), describe(got))
        if is_beat:
            self.counts.heartbeats += 1
        elif expected.frame is not None:
            self.counts.frames += 1
        else:
            self.counts.firings += 1
        return None

    def _is_heartbeat(self, msg: can.Message) -> bool:
        name = self.describe.name(msg)
        return name is not None and function_of(name) is Function.HEARTBEAT

    def _same(self, expected: Output, got: Output, is_beat: bool) -> bool:
        if expected.firing is not None or got.firing is not None:
            if expected.firing is None or got.firing is None:
                return False
            (t1, g1, m1), (t2, g2, m2) = expected.firing, got.firing
            return t1 == t2 and g1 == g2 and frozenset(m1) == frozenset(m2)
        assert expected.frame is not None and got.frame is not None
        a, b = expected.frame, got.frame
        if a.arbitration_id != b.arbitration_id:
            return False
        if is_beat:
            return self.describe.signals(a).get("State") == self.describe.signals(b).get("State")
        return bytes(a.data) == bytes(b.data) and a.dlc == b.dlc

    def _extra(self) -> Divergence | None:
        """Something the replay sent or fired that the recording does not have."""
        if not self.capture.out:
            return None
        got = self.capture.out[0]
        return Divergence(got.time, self.name, "nothing", self.describe.output(got))

    def finish(self, truncated: bool) -> Divergence | None:
        """At the end of the recording: nothing produced may be left over (unless the file was cut)."""
        return None if truncated else self._extra()


def _expected_output(record: Record) -> Output:
    if isinstance(record, SentFrame):
        return Output(seconds(record.time_ns), frame=record.message)
    assert isinstance(record, FiredTransition)
    return Output(seconds(record.time_ns), firing=(record.transition, record.gid, record.marking))


def _reset_follows(records: list[Record], index: int) -> bool:
    """Whether the scan that starts at `index` handled an operator reset (its event follows it)."""
    for record in records[index:]:
        if isinstance(record, ScanInputs) and record is not records[index]:
            return False
        if isinstance(record, NodeEvent) and record.kind in OPERATOR_EVENTS:
            return True
    return False


def _by_time(records: Iterable[Record]) -> Iterator[list[Record]]:
    for _, group in groupby(records, key=lambda r: r.time_ns):
        yield list(group)


def _attachment_error(exc: InputError, folder: Path, path: str) -> InputError:
    """An error in a file rebuilt from the attachments, named as the attachment it came from."""
    where = ""
    if exc.file:
        file = Path(exc.file)
        name = file.relative_to(folder) if file.is_relative_to(folder) else file
        where = f"attachment {name.as_posix()}" + (f":{exc.where}" if exc.where else "") + ": "
    return InputError(f"cannot rebuild the cell from the recording: {where}{exc.message}", path)


def verify_recording(path: str | Path) -> VerifyReport:
    """Re-execute every recorded controller of a `plcnet run` recording; the first divergence."""
    run = RecordedRun(path)
    if not run.nodes:
        raise InputError("the recording names no controllers (metadata 'nodes'): nothing to verify", run.path)
    with tempfile.TemporaryDirectory(prefix="plcnet-replay-") as folder:
        cell_path = run.write_files(folder)
        try:
            cell = load_cell(str(cell_path))
            plan = plan_for_cell(cell)
            database = cell_database(cell, Path(folder) / "dbc")
        except InputError as exc:
            raise _attachment_error(exc, Path(folder), run.path) from None
    unknown = [n for n in run.nodes if n not in plan.names]
    if unknown:
        names = ", ".join(unknown)
        raise InputError(f"recorded controller(s) {names} are not in the attached cell", run.path)
    describe = _Describer(database)
    starts = run.start_times_ns()
    retry_s = float(run.metadata.get("retry_s", DEFAULT_RETRY_S))
    # Recordings made before nodes stepped over lost frames say nothing: they ran strict (gap 1).
    counter_gap = int(run.metadata.get("counter_gap", "1"))
    digest = design_digest(plan)
    retained: dict[str, dict | None] = {}
    for name in run.nodes:
        document = run.retained(name)
        where = f"{run.path}: attachment {retained_attachment(name)}"
        retained[name] = None if document is None else opened(document, digest, name, where)
    try:
        replays = {
            name: _NodeReplay(
                plan, name, database, describe,
                origin=seconds(starts.get(name, 0)), on_grid=run.clock == "sim", retry_s=retry_s,
                counter_gap=counter_gap, retained=retained[name], retaining=run.retaining,
            )
            for name in run.nodes
        }
    except (KeyError, TypeError, ValueError) as exc:
        why = f"a retained state attached does not fit its controller: {exc!r}"
        raise InputError(why, run.path) from None
    divergence: Divergence | None = None
    end = 0.0
    try:
        for group in _by_time(run.records()):
            end = seconds(group[0].time_ns)
            for name in dict.fromkeys(r.node for r in group):
                divergence = replays[name].step([r for r in group if r.node == name])
                if divergence is not None:
                    break
            if divergence is not None:
                break
        else:
            for replay in replays.values():
                divergence = replay.finish(run.truncation is not None)
                if divergence is not None:
                    break
    finally:
        for replay in replays.values():
            replay.close()
    return VerifyReport(
        run.path, run.nodes, divergence, run.truncation if divergence is None else None,
        {name: r.counts for name, r in replays.items()}, end,
    )
