"""A controller's transcript from a real bus, verified against the bus record and the cell's own
Python controller.

Why transcripts: a generated C controller has libc only and cannot write MCAP, and what a replay
needs of a controller is every input it was given and every output it made, on one clock. The
lockstep protocol (`plcnet.control.lockstep`) is the text for exactly that, so the SocketCAN main
of a generated controller writes its run as a lockstep stream (`PROGRAM --channel vcan0
--transcript FILE`): every input line it acted on after `< ` (the frames each scan drained, time
passing, the scan with its timing, the heartbeat), every output after `> ` (frames sent, firings
with the marking after, gate changes, rejections), in the order they happened. `plcnet replay
BUS.mcap --verify --transcript NODE=FILE` then checks two things, which together say that the
program's run is one the Python controller would have made on the same bus (turning a transcript
into an MCAP recording of the node instead would have the Python side write down what the program
did and then replay that: the same comparison, with one more translation to trust; here the bus
record vouches for the inputs and the Python controller for the outputs):

- re-execution: every input line goes to the cell's Python controller, stepped as the reference
  lockstep program steps it, and what it answers must be the transcript's outputs after that line,
  line for line (frames byte for byte, counters and CRCs included);
- the bus record (`plcnet emulate --record`, which records every frame on the bus): the frames the
  node says it sent are, in order and byte for byte, the bus record's frames of the messages it
  sends, every one of them; the frames it says it read are, in order sender by sender, the bus
  record's frames of the identifiers it reads (its acceptance filter), every one of them from the
  first it heard to its last scan, and each was on the bus before the scan that read it. (Across
  senders the record's order is not the wire's: the emulator stamps a device's frame with when it
  was due, and sends it later when it runs late.)

Clocks: a transcript's times are seconds since the controller started, on CLOCK_MONOTONIC, in
whole nanoseconds (so a time read back is the very double the controller used); its first line
gives that start on CLOCK_MONOTONIC and on CLOCK_REALTIME. The bus record's times are on the
emulator's clock (monotonic since its own start, which its file does not carry), so the offset
between the two is measured, as the median over the frames the node sent of bus time minus
transcript time, and every frame is checked against that one offset (`TOLERANCE_S`); with several
transcripts, each must put the bus record's start at the same CLOCK_MONOTONIC instant (one bus,
one clock).

A transcript without its last line (`# stopped ...`: the controller was killed) is verified up to
its last whole line, and said so (exit status 1, as for a cut recording).
"""

from __future__ import annotations

import io
import statistics
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import can
from cantools.database.can import Database

from plcnet.cell.load import load_cell
from plcnet.control.lockstep import (
    Advance,
    Deliver,
    Event,
    LineObserver,
    LockstepError,
    Quit,
    Start,
    parse_event,
    parse_output,
    step,
)
from plcnet.control.plan import CellPlan
from plcnet.control.stepping import SteppedController
from plcnet.errors import InputError
from plcnet.fieldbus import bus_node, cell_database
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.replay_external import OutsideView
from plcnet.trace.replay import RecordedRun

HEADER = "plcnet-transcript"
VERSION = "1"
IN, OUT, NOTE = "< ", "> ", "#"
# Two stamps of one frame on one clock are this close: the node's (its scan's time) and the bus
# record's, which for a device's frame is the emulator's scheduler time, off the wire by as much as
# the emulator runs late (tens of milliseconds on a slow, shared CPU).
TOLERANCE_S = 0.05


@dataclass(frozen=True)
class Step:
    """One input line of a transcript and the output lines that answered it."""

    line: int
    event: Event
    text: str
    outputs: tuple[tuple[int, str], ...]  # (line number, text)


@dataclass(frozen=True)
class Transcript:
    """One controller's run as its SocketCAN main wrote it down: its steps, in order."""

    node: str
    path: str
    clocks: Mapping[str, str]
    steps: tuple[Step, ...]
    complete: bool  # it ends with the line a stopped controller writes last
    dropped: tuple[tuple[int, int], ...] = ()  # (line, frames): the kernel dropped, queue full

    def frames(self, outputs: bool) -> list[tuple[float, can.Message, int]]:
        """The frames it sent (`outputs`) or read, each with its time and line, in order."""
        found = []
        for item in self.steps:
            if outputs:
                for number, text in item.outputs:
                    if text.startswith("("):
                        at, frame = _frame(text)
                        found.append((at, frame, number))
            elif isinstance(item.event, Deliver):
                found.append((item.event.at, item.event.frame, item.line))
        return found

    def scan_times(self) -> list[tuple[int, float]]:
        return [(s.line, s.event.at) for s in self.steps if s.text.startswith("scan ")]  # type: ignore[union-attr]


def _at(event: Event) -> float:
    return event.until if isinstance(event, Advance) else event.at  # type: ignore[union-attr]


def _frame(text: str) -> tuple[float, can.Message]:
    output = parse_output(text)
    return output.at, output.frame  # type: ignore[union-attr]


def read_transcript(path: str, node: str) -> Transcript:
    """The transcript in `path` of controller `node`; a line that is not one is an `InputError`
    naming the file and the line (a last line cut by a kill is left out, and said by `complete`)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the transcript: {exc}", path) from None
    lines = text.split("\n")
    cut = lines[-1] != ""  # the writer was killed inside a line
    lines = lines[:-1]
    if not lines:
        raise InputError("empty transcript", path)
    words = lines[0].split(" ")
    if len(words) < 3 or words[0] != HEADER or words[1] != VERSION:
        raise InputError(f"line 1: {lines[0][:80]!r} is not '{HEADER} {VERSION} NODE ...'", path)
    if words[2] != node:
        raise InputError(f"line 1: the transcript names controller {words[2]!r}, not {node!r}", path)
    clocks = dict(word.partition("=")[::2] for word in words[3:])
    steps: list[Step] = []
    event: tuple[int, Event, str] | None = None
    outputs: list[tuple[int, str]] = []
    complete = False
    dropped: list[tuple[int, int]] = []
    for number, line in enumerate(lines[1:], start=2):
        try:
            if line.startswith(IN):
                if event is not None:
                    steps.append(Step(*event, tuple(outputs)))
                body = line[len(IN):]
                parsed = parse_event(body)
                if isinstance(parsed, Quit) or (isinstance(parsed, Start) != (event is None)):
                    raise LockstepError(f"{body!r} here (a transcript is one start, then steps)")
                event, outputs = (number, parsed, body), []
            elif line.startswith(OUT):
                if event is None:
                    raise LockstepError("an output before the start")
                parse_output(line[len(OUT):])
                outputs.append((number, line[len(OUT):]))
            elif line.startswith(NOTE):
                complete = line.startswith("# stopped")
                words = line.split(" ")
                if words[:2] == ["#", "dropped"] and len(words) == 3 and words[2].isdigit():
                    dropped.append((number, int(words[2])))
            else:
                raise LockstepError(f"{line[:80]!r} is neither '< INPUT', '> OUTPUT' nor '# NOTE'")
        except LockstepError as exc:
            raise InputError(f"line {number}: {exc}", path) from None
    if event is None:
        raise InputError("no start line", path)
    steps.append(Step(*event, tuple(outputs)))
    return Transcript(node, path, clocks, tuple(steps), complete and not cut, tuple(dropped))


@dataclass
class TranscriptReport:
    """What verifying transcripts found: one line per controller, or the first divergence."""

    checked: list[str] = field(default_factory=list)
    divergence: str | None = None
    cut: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        if self.divergence is not None:
            return [f"divergence: {self.divergence}"]
        tail = [f"{path}: no '# stopped' line: the controller did not stop cleanly (verified up to its "
                "last line)" for path in self.cut]
        return [*self.checked, *tail]


class Diverged(Exception):
    pass


def verify_transcripts(path: str, transcripts: Mapping[str, str]) -> TranscriptReport:
    """Verify each `NODE: FILE` transcript against the bus record `path` and re-execute it with the
    cell (attached to the record) and its Python controller."""
    run = RecordedRun(path)
    plan, database = _rebuild(run)
    bus = [(msg.timestamp, msg) for msg in run.reader.frames()]
    report = TranscriptReport()
    zeros: dict[str, float] = {}  # where each transcript puts the bus record's 0 on CLOCK_MONOTONIC
    for node, file in transcripts.items():
        if node not in plan.names:
            raise InputError(f"--transcript {node}: no controller {node!r} in the recorded cell "
                             f"(its controllers: {', '.join(plan.names)})", path)
        transcript = read_transcript(file, node)
        try:
            firings, outputs = _re_execute(transcript, plan, database)
            offset, wire = _cross_check(transcript, plan, database, bus)
            zero = _monotonic(transcript) - offset
            if zeros and abs(zero - statistics.median(zeros.values())) > TOLERANCE_S:
                other = next(iter(zeros))
                raise Diverged(f"its frames put the bus record's start at CLOCK_MONOTONIC {zero:.6f} s, "
                               f"{other}'s at {zeros[other]:.6f} s: not one bus")
            zeros[node] = zero
        except Diverged as exc:
            report.divergence = f"{node} {file}: {exc}"
            return report
        report.checked.append(
            f"{node} ({file}): {len(transcript.steps)} steps re-executed by the Python controller, "
            f"{outputs} outputs identical ({firings} firings); {wire}")
        if not transcript.complete:
            report.cut.append(file)
    if len(zeros) > 1:
        spread = max(zeros.values()) - min(zeros.values())
        report.checked.append(f"one clock: every transcript puts the bus record's start at CLOCK_MONOTONIC "
                              f"{statistics.median(zeros.values()):.6f} s (within {_ms(spread)})")
    return report


def _monotonic(transcript: Transcript) -> float:
    """CLOCK_MONOTONIC at the transcript's 0, from its first line."""
    try:
        return float(transcript.clocks["monotonic"])
    except (KeyError, ValueError):
        raise InputError("line 1: no monotonic=SECONDS (the clock its times count from)",
                         transcript.path) from None


def _rebuild(run: RecordedRun) -> tuple[CellPlan, Database]:
    with tempfile.TemporaryDirectory(prefix="plcnet-transcript-") as folder:
        cell_path = run.write_files(folder)
        cell = load_cell(str(cell_path))
        return plan_for_cell(cell), cell_database(cell, Path(folder) / "dbc")


def _re_execute(transcript: Transcript, plan: CellPlan, database: Database) -> tuple[int, int]:
    """Step the Python controller through the transcript's inputs; its answers must be the
    transcript's outputs. The firings and outputs compared."""
    places = tuple(p.name for p in plan.controller(transcript.node).net.places)
    answer = io.StringIO()
    observer = LineObserver(places, answer)
    first = transcript.steps[0]
    controller = SteppedController(plan, transcript.node, database, observer, origin=first.event.at)  # type: ignore[union-attr]
    firings = outputs = 0
    try:
        for item in transcript.steps:
            if item is not first:
                step(controller, item.event)
            said = answer.getvalue().splitlines()
            answer.seek(0)
            answer.truncate()
            recorded = [text for _n, text in item.outputs]
            if said != recorded:
                at = next((i for i, (a, b) in enumerate(zip(said, recorded, strict=False)) if a != b),
                          min(len(said), len(recorded)))
                where = item.outputs[at][0] if at < len(item.outputs) else item.line
                expected = said[at] if at < len(said) else "nothing more"
                found = recorded[at] if at < len(recorded) else "nothing more"
                raise Diverged(f"line {where} (answering {item.text!r}): the Python controller says "
                               f"{expected!r}, the transcript {found!r}")
            outputs += len(said)
            firings += sum(text.startswith("fire ") for text in said)
    finally:
        controller.close()
    return firings, outputs


def _cross_check(transcript: Transcript, plan: CellPlan, database: Database,
                 bus: list[tuple[float, can.Message]]) -> tuple[float, str]:
    """The transcript's frames against the bus record's (see the module docstring): the bus
    record's clock minus the transcript's, and what was compared, in words."""
    node = transcript.node
    sender = bus_node(node)
    sends = {m.frame_id for m in database.messages if m.senders and m.senders[0] == sender}
    filters = OutsideView(plan, node, database, filtered=True).port.filters or ()
    reads = {int(f["can_id"]) for f in filters}  # type: ignore[call-overload]
    sent = transcript.frames(outputs=True)
    if not sent:
        raise Diverged("it sent nothing: no frame to put its clock beside the bus record's")
    on_bus = [(t, m) for t, m in bus if not m.is_extended_id and m.arbitration_id in sends]
    offset = _offset(sent, on_bus)
    # A controller killed lost its last lines: what it sent after them is on the bus only.
    end = None if transcript.complete else _at(transcript.steps[-1].event)
    pairs = _match(sent, [(t - offset, m) for t, m in on_bus], f"frames of {sender}", until=end)
    for (at, frame, number), t in pairs:
        if t < at - TOLERANCE_S:
            raise Diverged(f"line {number}: it sent {_text(frame)} at {at:.6f} s, the bus had it before, "
                           f"at {t:.6f} s (its clock {offset:+.6f} s from the record's, from the frames "
                           "it sent)")
    delays = sorted(t - at for (at, _f, _n), t in pairs)
    read = transcript.frames(outputs=False)
    for at, frame, number in read:
        if frame.arbitration_id not in reads:
            raise Diverged(f"line {number}: it read {_text(frame)} at {at:.6f} s, which its acceptance "
                           "filter does not pass")
    wanted = [(t - offset, m) for t, m in bus if not m.is_extended_id and m.arbitration_id in reads]
    scans = transcript.scan_times()
    last_scan = scans[-1][1] if scans else 0.0
    # In order sender by sender: the emulator stamps a device's frame with when it was due, so
    # the record's order across senders is not the wire's when the emulator ran late.
    senders = {m.frame_id: (m.senders[0] if m.senders else "?") for m in database.messages}
    got = []
    for who in sorted({senders.get(m.arbitration_id, "?") for _t, m in wanted}):
        mine = [r for r in read if senders.get(r[1].arbitration_id, "?") == who]
        theirs = [w for w in wanted if senders.get(w[1].arbitration_id, "?") == who]
        try:
            got += _match(mine, theirs, f"frames of {who} it reads", lead_in=True, until=last_scan)
        except Diverged as exc:
            lost = sum(n for _line, n in transcript.dropped)
            if not lost:
                raise
            where = ", ".join(f"line {line}" for line, _n in transcript.dropped[:3])
            raise Diverged(f"{exc} (the kernel dropped {lost} frames it would have read, its receive "
                           f"queue full: {where})") from None
    late_read = 0.0
    for (at, frame, number), t in got:
        if t > at + TOLERANCE_S:
            raise Diverged(f"line {number}: it read {_text(frame)} at {at:.6f} s, on the bus only at "
                           f"{t:.6f} s")
        late_read = max(late_read, at - t)
    return offset, (f"{len(sent)} frames sent and {len(read)} read are the bus record's, in order "
                     f"sender by sender (its clock "
            f"{offset:+.6f} s from the record's; on the bus a median {_ms(delays[len(delays) // 2])} "
            f"and at most {_ms(delays[-1])} after the scan that sent them; read at most "
            f"{_ms(late_read)} after the bus had them)")


def _ms(seconds: float) -> str:
    return f"{seconds * 1e3:.3f} ms"


def _offset(sent: list[tuple[float, can.Message, int]], on_bus: list[tuple[float, can.Message]]) -> float:
    """The bus record's clock minus the transcript's: the median over the frames sent, each paired
    with the record's frame of the same identifier and bytes at the same count."""
    seen: dict[tuple[int, bytes], list[float]] = {}
    for t, m in on_bus:
        seen.setdefault((m.arbitration_id, bytes(m.data)), []).append(t)
    counts: dict[tuple[int, bytes], int] = {}
    differences = []
    for at, frame, _n in sent:
        key = (frame.arbitration_id, bytes(frame.data))
        i = counts[key] = counts.get(key, -1) + 1
        if i < len(seen.get(key, ())):
            differences.append(seen[key][i] - at)
    if not differences:
        raise Diverged("no frame it sent is on the bus record")
    return statistics.median(differences)


def _match(
    ours: list[tuple[float, can.Message, int]], record: list[tuple[float, can.Message]], what: str,
    *, lead_in: bool = False, until: float | None = None,
) -> list[tuple[tuple[float, can.Message, int], float]]:
    """Pair each of `ours` with the record's next frame of the same bytes, in order; the record's
    stamps (already on our clock) may swap frames less than `TOLERANCE_S` apart, nothing more.
    `lead_in`: the record's frames before the first of `ours` may be missing from it (they came
    before the node listened: its socket is bound before its clock starts, and the emulator stamps
    a device's frame with when it was due, which a busy emulator sends later); `until`: those after
    it too (in flight at its stop).
    Each pair with the record's time."""
    pending = list(record)
    pairs = []
    head = 0
    for item in ours:
        at, frame, number = item
        if lead_in and not pairs:
            # The first frame heard is the record's last of the same bytes before it was read (an
            # idle Status repeats its bytes every 16 frames: the first would put it a round early).
            latest = [j for j, (t, m) in enumerate(pending) if t <= at + TOLERANCE_S and _same(m, frame)]
            if latest:
                head = latest[-1]
        while True:
            if head >= len(pending):
                raise Diverged(f"line {number}: {_text(frame)} at {at:.6f} s is not on the bus record "
                               f"(it has no more {what})")
            window = pending[head][0] + TOLERANCE_S
            found = None
            for j in range(head, len(pending)):
                if pending[j][0] > window:
                    break
                if pending[j][1] is not None and _same(pending[j][1], frame):
                    found = j
                    break
            if found is not None:
                break
            if lead_in and not pairs:
                head += 1  # before the node listened (a device's frame is stamped when it was due)
                continue
            t, other = pending[head]
            raise Diverged(f"line {number}: {_text(frame)} at {at:.6f} s, where the bus record's next "
                           f"of the {what} is {_text(other)} at {t:.6f} s (on this clock)")
        if lead_in and not pairs:
            head = found  # what came before the first frame it heard, it did not hear
        pairs.append((item, pending[found][0]))
        pending[found] = (pending[found][0], None)  # type: ignore[assignment]
        while head < len(pending) and pending[head][1] is None:
            head += 1
    for t, other in pending[head:]:
        if other is not None and (until is None or t <= until - TOLERANCE_S):
            raise Diverged(f"the bus record has {_text(other)} at {t:.6f} s (on this clock), of the "
                           f"{what}, which the transcript does not")
    return pairs


def _same(a: can.Message, b: can.Message) -> bool:
    return a.arbitration_id == b.arbitration_id and bytes(a.data) == bytes(b.data)


def _text(msg: can.Message) -> str:
    return f"{msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}"
