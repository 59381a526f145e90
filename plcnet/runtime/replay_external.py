"""A recorded controller re-executed by another program, over the lockstep protocol.

`plcnet replay --verify --external NODE=PROGRAM` checks a controller that is not this project's
Python (a generated C controller, say) against a recording: `ExternalController` starts
`PROGRAM --lockstep` (the command split as a shell would, `shlex`), and steps it exactly as the
replay steps its own controllers (`plcnet.control.stepping.SteppedController`, whose interface it
has), each step one line of `plcnet.control.lockstep`. What the program answers becomes the same
observer calls the Python controller makes (frames sent, firings, gate changes, rejections), so
`plcnet.runtime.replay_node` compares the two with the recording by one and the same code. A
rejection's detail is the Python endpoint's wording, not part of the protocol: a program's
rejection is compared on its reason and frame.

A program that does not keep to the protocol (a first line that is not the handshake naming NODE,
a line that is not an output, no `.`, an `error` line, an exit, no answer within `LINE_TIMEOUT_S`)
is bad input: an `InputError` naming the program and the line it was answering.

What the replay reads of a controller besides its outputs is known from outside the program:
its acceptance filters and watchdog limit from the plan (as the run's controller had them), whether
it is silent from the crashes and resumes it was given, its worst scan lateness from the scans it
was given (`OutsideView`). Time passing again to the instant it last passed to is not sent: the
replay lets time pass to a microsecond after each recorded time before its records, and a scan or
heartbeat at that recorded time in between could only have set a timer due within that
microsecond, which no controller has (this halves the lines a replay sends).

What it retains is not known: an external controller verifies a whole recording, from the start
of the run, made with the default settings (no rotated part, no retained state to restore).
"""

from __future__ import annotations

import contextlib
import os
import select
import shlex
import subprocess
import tempfile
import time
from collections.abc import Iterable
from dataclasses import dataclass

import can
from cantools.database.can import Database

from plcnet.clock import Scheduler
from plcnet.control.build import build_controller, controller_port
from plcnet.control.lockstep import (
    Advance,
    Crash,
    Deliver,
    Drop,
    Event,
    Failed,
    Fired,
    GateChanged,
    Heartbeat,
    LockstepError,
    Rejected,
    Resume,
    Scan,
    Sent,
    Start,
    format_event,
    parse_handshake,
    parse_output,
)
from plcnet.control.observer import NullObserver, Observer
from plcnet.control.plan import CellPlan
from plcnet.control.stats import ON_TIME, ScanStats, ScanTiming
from plcnet.control.stepping import StepBus, StepClock
from plcnet.errors import InputError
from plcnet.net.engine import Firing

START_TIMEOUT_S = 60.0  # for the handshake: the program may build its cell first, on a loaded host
LINE_TIMEOUT_S = 5.0  # for each answer after it
MAX_LINE = 1 << 16  # no line of the protocol comes near this


@dataclass
class _Port:
    filters: tuple[dict[str, object], ...] | None


class OutsideView:
    """The parts of a controller the replay reads besides its outputs, known from outside it:
    `suspended`, `stats.lateness_max_s`, `watchdog_s` and `port.filters`, as `ControllerNode` has
    them."""

    def __init__(self, plan: CellPlan, name: str, database: Database, filtered: bool) -> None:
        # The run's controller, built but never started, tells its filters and its watchdog.
        clock = StepClock()
        model = build_controller(plan, name, controller_port(database, name, StepBus()), Scheduler(clock),
                                 NullObserver(), filtered=filtered)
        self.watchdog_s = model.watchdog_s
        self.port = _Port(model.port.filters)
        model.port.close()
        self.stats = ScanStats(name, plan.controller(name).cycle_s, window=1)
        self.suspended = False


class ExternalController:
    """Controller `name` of the plan, run by `program` over the lockstep protocol from `origin`.

    What it sends, fires, sets and rejects goes to `observer`, with the times it gives. The program
    starts when this is made and is asked for its handshake and first answer at the first step, so
    several programs start at once.
    """

    def __init__(
        self,
        plan: CellPlan,
        name: str,
        database: Database,
        observer: Observer,
        *,
        program: str,
        origin: float = 0.0,
        filtered: bool = True,
        line_timeout_s: float = LINE_TIMEOUT_S,
        start_timeout_s: float = START_TIMEOUT_S,
    ) -> None:
        self.name = name
        self.program = program
        self.observer = observer
        self.node = OutsideView(plan, name, database, filtered)
        self._cycle_s = plan.controller(name).cycle_s
        self._heartbeat_s = plan.heartbeat_s
        self._places = tuple(p.name for p in plan.controller(name).net.places)
        self._index = {place: i for i, place in enumerate(self._places)}
        self._line_timeout_s = line_timeout_s
        self._start_timeout_s = start_timeout_s
        self._now = origin
        self._advanced_to: float | None = None  # where the last `advance` took it
        self._buffer = b""
        try:
            argv = [*shlex.split(program), "--lockstep"]
        except ValueError as exc:
            raise InputError(f"--external {name}={program!r}: {exc}") from None
        if not argv[:-1]:
            raise InputError(f"--external {name}=: no program")
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 (closed by close(), with the program)
        try:
            self._process = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                             stderr=self._stderr, bufsize=0)
        except OSError as exc:
            self._stderr.close()
            raise InputError(f"{self._who()}: cannot start it: {exc.strerror or exc}") from None
        self._handshaken = False
        self._unanswered: list[str] = []
        self._send([Start(origin)])

    # -- the interface of SteppedController --------------------------------------------------

    @property
    def cycle_s(self) -> float:
        return self._cycle_s

    @property
    def heartbeat_s(self) -> float:
        return self._heartbeat_s

    def now(self) -> float:
        return self._now

    def deliver(self, messages: Iterable[can.Message]) -> None:
        """Frames for the next scan's input image, each a line of its own."""
        self._exchange([Deliver(msg.timestamp, msg) for msg in messages])

    def scan(
        self, at: float, messages: Iterable[can.Message] = (), *, reset: bool = False,
        timing: ScanTiming = ON_TIME,
    ) -> bool:
        """The frames, then the scan; True (whether the scan did something is not told)."""
        self._now = at
        events: list[Event] = [Deliver(msg.timestamp, msg) for msg in messages]
        events.append(Scan(at, reset, timing))
        if not self.node.suspended:
            self.node.stats.begin(timing)
        self._exchange(events)
        return True

    def crash(self, at: float) -> None:
        self._now = at
        self.node.suspended = True
        self._exchange([Crash(at)])

    def resume(self, at: float) -> None:
        self._now = at
        self.node.suspended = False
        self._exchange([Resume(at)])

    def drop_stale(self, at: float) -> None:
        """What was delivered is dropped unread, the senders' counters forgotten."""
        self._now = at
        self._exchange([Drop(at)])

    def heartbeat(self, at: float) -> None:
        self._now = at
        self._exchange([Heartbeat(at)])

    def advance(self, until: float) -> None:
        self._now = max(self._now, until)
        self._exchange([Advance(until)])

    def close(self) -> None:
        """Ask the program to quit, and end it if it does not at once."""
        process = self._process
        if process.poll() is None:
            try:
                assert process.stdin is not None
                process.stdin.write(b"quit\n")
                process.stdin.close()
            except OSError:
                pass
            try:
                process.wait(timeout=1.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        for stream in (process.stdin, process.stdout):
            if stream is not None and not stream.closed:
                stream.close()
        self._stderr.close()

    # -- the protocol ------------------------------------------------------------------------

    def _who(self) -> str:
        return f"external controller {self.name} ({self.program})"

    def _send(self, events: list[Event]) -> None:
        if len(events) == 1 and isinstance(events[0], Advance):
            if events[0].until == self._advanced_to:
                return  # time passed to this instant already (see the module docstring)
            self._advanced_to = events[0].until
        try:
            lines = [format_event(event) for event in events]
        except LockstepError as exc:  # a frame on record the protocol has no words for
            raise InputError(f"{self._who()}: cannot give it {exc}") from None
        assert self._process.stdin is not None
        with contextlib.suppress(OSError):  # it has exited: said when its answer is read
            self._process.stdin.write("".join(line + "\n" for line in lines).encode())
        self._unanswered.extend(lines)

    def _exchange(self, events: list[Event]) -> None:
        self._send(events)
        if not self._handshaken:
            self._handshake()
        while self._unanswered:
            self._answer(self._unanswered[0])
            self._unanswered.pop(0)

    def _handshake(self) -> None:
        step = "in its first line"
        line = self._read_line(step, self._start_timeout_s)
        try:
            node = parse_handshake(line)
        except LockstepError as exc:
            raise self._failure(step, str(exc)) from None
        if node != self.name:
            raise self._failure(step, f"the handshake names controller {node!r}, not {self.name!r}")
        self._handshaken = True

    def _answer(self, step: str) -> None:
        """Read the program's answer to input line `step` up to its `.`, handing each output on."""
        while True:
            where = f"answering {step!r}"
            line = self._read_line(where, self._line_timeout_s)
            if line == ".":
                return
            try:
                output = parse_output(line)
            except LockstepError as exc:
                raise self._failure(where, str(exc)) from None
            self._hand_on(output, where)

    def _hand_on(self, output: object, where: str) -> None:
        name, observer = self.name, self.observer
        match output:
            case Sent(at, frame):
                observer.frame(at, name, "tx", frame)
            case Fired(at, transition, gid, marking):
                observer.firing(at, name, self._firing(transition, marking, where), gid)
            case GateChanged(at, signal, value):
                observer.gate(at, name, signal, value)
            case Rejected(at, reason, frame):
                observer.rejected(at, name, frame, reason, None)  # type: ignore[arg-type]
            case Failed(text):
                raise self._failure(where, f"error {text}")

    def _firing(self, transition: str, marking: tuple[str, ...], where: str) -> Firing:
        unknown = [p for p in marking if p not in self._index]
        if unknown:
            raise self._failure(where, f"firing {transition}: no place {unknown[0]!r} in {self.name}'s net")
        bits = sum(1 << self._index[p] for p in marking)
        return Firing(transition, (), (), (), bits, self._places)

    def _read_line(self, where: str, timeout_s: float) -> str:
        """The program's next line, or an `InputError` for an exit, a timeout or no text."""
        assert self._process.stdout is not None
        fd = self._process.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        while b"\n" not in self._buffer:
            left = deadline - time.monotonic()
            ready = select.select([fd], [], [], max(left, 0.0))[0] if left > 0 else []
            if not ready:
                raise self._failure(where, f"no answer within {timeout_s:g} s")
            chunk = os.read(fd, 65536)
            if not chunk:
                try:
                    code = self._process.wait(timeout=timeout_s)
                except subprocess.TimeoutExpired:
                    raise self._failure(where, "it closed its output") from None
                why = f"it exited (status {code})" if not self._buffer else "it exited inside a line"
                raise self._failure(where, why)
            self._buffer += chunk
            if len(self._buffer) > MAX_LINE and b"\n" not in self._buffer:
                raise self._failure(where, f"a line longer than {MAX_LINE} bytes")
        raw, self._buffer = self._buffer.split(b"\n", 1)
        try:
            return raw.decode("utf-8").rstrip("\r")
        except UnicodeDecodeError:
            raise self._failure(where, f"{raw[:40]!r} is not text") from None

    def _failure(self, where: str, why: str) -> InputError:
        said = self._said()
        return InputError(f"{self._who()} {where}: {why}" + (f" (it said: {said})" if said else ""))

    def _said(self) -> str:
        """The last line the program wrote on stderr, if any."""
        try:
            self._stderr.seek(0)
            text = self._stderr.read().decode("utf-8", "replace")
            lines = [line for line in text.splitlines() if line.strip()]
        except (OSError, ValueError):
            return ""
        return lines[-1].strip()[:200] if lines else ""
