"""The lockstep protocol (version 1): one controller driven scan by scan over a pipe, as text.

A controller need not be this project's Python: a controller written in C, or anything else, is
checked against a recording by `plcnet replay --verify --external NODE=PROGRAM`, which starts
`PROGRAM --lockstep` and steps it exactly as the replay steps its own controllers. What passes
between the two is lines of text, one event in, what the controller did out:

The program's first line, before it reads anything, names the protocol, its version and the
controller it runs (its name in the plan: system, R, CV1, ...):

    plcnet-lockstep 1 NODE

Then it reads one event a line and answers every line, however many lines it reads, with what
the controller did in response (zero or more lines, in the order it did them) and a line holding
only `.`, after which it flushes: the harness waits for that `.` before it goes on, so neither side
can run ahead of the other.

A time T is in seconds with exactly nine decimals, both ways (a recording keeps nanoseconds).
A frame is written as candump -L writes one, with the time in its parentheses: `(T) can0 ID#DATA`,
ID three uppercase hex digits (11-bit identifiers), DATA two uppercase hex digits a byte, none for
an empty frame.

Events (what the program reads):

    start T              the controller starts at T (`ControllerNode.start(at=T)`); the first line
    (T) can0 ID#DATA     a raw frame for the next scan's input image (the controller's endpoint
                         checks it: length, CRC-8, alive counter)
    scan T [reset] [late=S] [skipped=N] [overrun]
                         one scan at T over what was delivered; `reset`: the operator's reset
                         reached the controller just before it; `late`, `skipped`, `overrun`: the
                         scan's timing (`ScanTiming`: lateness in seconds with nine decimals,
                         deadlines skipped, the scan before overran), absent meaning 0, 0, no
    heartbeat T          the heartbeat its periodic task would send at T
    advance T            time passes to T: the controller's own timers due by then run
    crash T              it falls silent (`ControllerNode.crash`)
    resume T             it runs again, dropping what was delivered meanwhile
    drop T               what was delivered is dropped unread, its senders' alive counters
                         forgotten (`ControllerNode.drop_stale`: what queued before it started)
    quit                 it exits with status 0 (so does the end of its input)

Outputs (what it writes before each `.`):

    (T) can0 ID#DATA     a frame it sent at T, byte for byte
    fire T TRANSITION GID MARKING
                         a firing: the transition, its global id or `-`, and the marking after it,
                         the marked places in the net's place order joined by `,` (`-`: none)
    gate T SIGNAL 0|1    a gate signal changed
    reject T REASON ID#DATA
                         its endpoint rejected a frame (the `Reason` value, e.g. bad_crc)
    error TEXT           it cannot go on (then it exits with a non-zero status)

Anything else the program writes, a missing `.`, a wrong first line or an exit before `quit` is the
program's error; the harness names the program and the line it was answering.

This module is the text and nothing else: each line parsed into an event or an output and written
back, and `serve`, the loop that answers a program's input with a stepped Python controller
(`plcnet.control.stepping`), which `plcnet.runtime.lockstep` runs as the reference program.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Protocol, TextIO

import can

from plcnet.control.observer import NullObserver, Observer
from plcnet.control.stats import ON_TIME, ScanTiming
from plcnet.net.engine import Firing

PROTOCOL = "plcnet-lockstep"
VERSION = 1
END = "."  # the line that ends every answer

_TIME = r"-?[0-9]+\.[0-9]{9}"
_FRAME = re.compile(rf"\(({_TIME})\) can0 ([0-9A-F]{{3}})#((?:[0-9A-F]{{2}}){{0,8}})")
_TIME_RE = re.compile(_TIME)
_COUNT_RE = re.compile(r"[0-9]+")
_NAME_RE = re.compile(r"[^\s,]+")  # a transition, place, signal or reason: one word, no comma
MAX_ID = 0x7FF


class LockstepError(ValueError):
    """A line that is not the protocol's (the text says what is wrong with it)."""


# -- times and frames ------------------------------------------------------------------------

def format_time(t: float) -> str:
    return f"{t:.9f}"


def parse_time(text: str) -> float:
    if not _TIME_RE.fullmatch(text):
        raise LockstepError(f"{text!r} is not a time in seconds with nine decimals")
    return float(text)


def format_frame(t: float, msg: can.Message) -> str:
    """`(T) can0 ID#DATA`, the frame as candump -L writes it (with nine decimals)."""
    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd or not (
            0 <= msg.arbitration_id <= MAX_ID):
        raise LockstepError(f"frame 0x{msg.arbitration_id:X}: only classic 11-bit data frames pass")
    return f"({format_time(t)}) can0 {msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}"


def _frame_id_data(text: str) -> str:
    """`ID#DATA` of a frame line (the part after the time and the channel)."""
    return text.split(" ", 2)[2]


def parse_frame(line: str) -> tuple[float, can.Message]:
    """The time and the frame of a `(T) can0 ID#DATA` line."""
    match = _FRAME.fullmatch(line)
    if match is None:
        raise LockstepError(f"{line!r} is not a frame '(T) can0 ID#DATA' (three hex digits of id, "
                            "uppercase hex data, at most 8 bytes)")
    t = float(match.group(1))
    data = bytes.fromhex(match.group(3))
    return t, can.Message(timestamp=t, arbitration_id=int(match.group(2), 16), is_extended_id=False,
                          data=data, dlc=len(data))


def _word(value: str, what: str) -> str:
    if not _NAME_RE.fullmatch(value):
        raise LockstepError(f"{what} {value!r} is not one word without a comma")
    return value


# -- events: what a program reads ------------------------------------------------------------

@dataclass(frozen=True)
class Start:
    at: float


@dataclass(frozen=True)
class Deliver:
    at: float
    frame: can.Message


@dataclass(frozen=True)
class Scan:
    at: float
    reset: bool = False
    timing: ScanTiming = ON_TIME


@dataclass(frozen=True)
class Heartbeat:
    at: float


@dataclass(frozen=True)
class Advance:
    until: float


@dataclass(frozen=True)
class Crash:
    at: float


@dataclass(frozen=True)
class Resume:
    at: float


@dataclass(frozen=True)
class Drop:
    at: float


@dataclass(frozen=True)
class Quit:
    pass


Event = Start | Deliver | Scan | Heartbeat | Advance | Crash | Resume | Drop | Quit

_TIMED: dict[str, type[Start | Heartbeat | Advance | Crash | Resume | Drop]] = {
    "start": Start, "heartbeat": Heartbeat, "advance": Advance, "crash": Crash, "resume": Resume,
    "drop": Drop,
}


def format_event(event: Event) -> str:
    """The event's input line (without its newline)."""
    match event:
        case Deliver(at, frame):
            return format_frame(at, frame)
        case Scan(at, reset, timing):
            words = ["scan", format_time(at)]
            if reset:
                words.append("reset")
            if timing.lateness_s:
                words.append(f"late={format_time(timing.lateness_s)}")
            if timing.skipped:
                words.append(f"skipped={timing.skipped}")
            if timing.overrun:
                words.append("overrun")
            return " ".join(words)
        case Quit():
            return "quit"
        case Advance(until):
            return f"advance {format_time(until)}"
    for word, kind in _TIMED.items():
        if isinstance(event, kind):
            return f"{word} {format_time(event.at)}"  # type: ignore[union-attr]
    raise TypeError(f"not a lockstep event: {event!r}")


def parse_event(line: str) -> Event:
    """The event of one input line (its newline stripped); `LockstepError` if it is none."""
    if line.startswith("("):
        at, frame = parse_frame(line)
        return Deliver(at, frame)
    words = line.split(" ")
    head = words[0]
    if head == "quit" and len(words) == 1:
        return Quit()
    if head in _TIMED and len(words) == 2:
        at = parse_time(words[1])
        return Advance(at) if head == "advance" else _TIMED[head](at)  # type: ignore[call-arg]
    if head == "scan" and len(words) >= 2:
        return _parse_scan(words)
    raise LockstepError(f"{line!r} is not an event (start, a frame, scan, heartbeat, advance, crash, "
                        "resume, drop or quit)")


def _parse_scan(words: list[str]) -> Scan:
    at = parse_time(words[1])
    reset = overrun = False
    lateness, skipped = 0.0, 0
    seen: set[str] = set()
    for word in words[2:]:
        key, _, value = word.partition("=")
        if key in seen:
            raise LockstepError(f"scan: {key} twice")
        seen.add(key)
        if word == "reset":
            reset = True
        elif word == "overrun":
            overrun = True
        elif key == "late" and value:
            lateness = parse_time(value)
        elif key == "skipped" and _COUNT_RE.fullmatch(value):
            skipped = int(value)
        else:
            raise LockstepError(f"scan: {word!r} is not reset, late=S, skipped=N or overrun")
    timing = ScanTiming(lateness, skipped, overrun) if (lateness or skipped or overrun) else ON_TIME
    return Scan(at, reset, timing)


# -- outputs: what a program writes ----------------------------------------------------------

@dataclass(frozen=True)
class Sent:
    at: float
    frame: can.Message


@dataclass(frozen=True)
class Fired:
    at: float
    transition: str
    gid: str | None
    marking: tuple[str, ...]  # in the net's place order


@dataclass(frozen=True)
class GateChanged:
    at: float
    signal: str
    value: bool


@dataclass(frozen=True)
class Rejected:
    at: float
    reason: str
    frame: can.Message


@dataclass(frozen=True)
class Failed:
    text: str


Output = Sent | Fired | GateChanged | Rejected | Failed


def format_output(output: Output) -> str:
    """The output's line (without its newline)."""
    match output:
        case Sent(at, frame):
            return format_frame(at, frame)
        case Fired(at, transition, gid, marking):
            places = ",".join(_word(p, "place") for p in marking) or "-"
            gid_text = "-" if gid is None else _word(gid, "global id")
            return f"fire {format_time(at)} {_word(transition, 'transition')} {gid_text} {places}"
        case GateChanged(at, signal, value):
            return f"gate {format_time(at)} {_word(signal, 'signal')} {int(bool(value))}"
        case Rejected(at, reason, frame):
            raw = _frame_id_data(format_frame(at, frame))
            return f"reject {format_time(at)} {_word(reason, 'reason')} {raw}"
        case Failed(text):
            return f"error {' '.join(text.split())}"
    raise TypeError(f"not a lockstep output: {output!r}")


def parse_output(line: str) -> Output:
    """The output of one line a program wrote (not the `.`); `LockstepError` if it is none."""
    if line.startswith("("):
        at, frame = parse_frame(line)
        return Sent(at, frame)
    words = line.split(" ")
    head = words[0]
    if head == "error":
        return Failed(line[len("error"):].strip())
    if head == "fire" and len(words) == 5:
        at = parse_time(words[1])
        transition = _word(words[2], "transition")
        gid = None if words[3] == "-" else _word(words[3], "global id")
        marking = () if words[4] == "-" else tuple(_word(p, "place") for p in words[4].split(","))
        return Fired(at, transition, gid, marking)
    if head == "gate" and len(words) == 4 and words[3] in ("0", "1"):
        return GateChanged(parse_time(words[1]), _word(words[2], "signal"), words[3] == "1")
    if head == "reject" and len(words) == 4:
        at = parse_time(words[1])
        _, frame = parse_frame(f"({words[1]}) can0 {words[3]}")
        return Rejected(at, _word(words[2], "reason"), frame)
    raise LockstepError(f"{line!r} is not an output (a frame, fire, gate, reject or error)")


def parse_handshake(line: str) -> str:
    """The controller a program's first line names; `LockstepError` if it is not the handshake."""
    words = line.split(" ")
    if len(words) != 3 or words[0] != PROTOCOL or not _NAME_RE.fullmatch(words[2]):
        raise LockstepError(f"{line!r} is not the handshake '{PROTOCOL} {VERSION} NODE'")
    if words[1] != str(VERSION):
        raise LockstepError(f"protocol version {words[1]!r}, not {VERSION}")
    return words[2]


def handshake(node: str) -> str:
    return f"{PROTOCOL} {VERSION} {_word(node, 'node')}"


# -- the serving side ------------------------------------------------------------------------

class LineObserver(NullObserver):
    """Writes what a controller sends, fires, sets and rejects as output lines on `out`."""

    def __init__(self, places: Iterable[str], out: TextIO) -> None:
        self.places = tuple(places)
        self.out = out

    def _write(self, output: Output) -> None:
        self.out.write(format_output(output) + "\n")

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        marking = tuple(p for p in self.places if p in firing.marking)
        self._write(Fired(time, firing.transition, gid, marking))

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        if direction == "tx":
            self._write(Sent(time, msg))

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        self._write(GateChanged(time, signal, bool(value)))

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        self._write(Rejected(time, reason, msg))


class Stepped(Protocol):
    """What `serve` steps (a `plcnet.control.stepping.SteppedController`)."""

    def deliver(self, messages: Iterable[can.Message]) -> None: ...

    def scan(self, at: float, messages: Iterable[can.Message] = (), *, reset: bool = False,
             timing: ScanTiming = ON_TIME) -> Any: ...

    def heartbeat(self, at: float) -> None: ...

    def advance(self, until: float) -> None: ...

    def crash(self, at: float) -> None: ...

    def resume(self, at: float) -> None: ...

    def drop_stale(self, at: float) -> None: ...

    def close(self) -> None: ...


def serve(
    node: str,
    places: Iterable[str],
    stepped: Callable[[float, Observer], Stepped],
    lines_in: Iterable[str],
    out: TextIO,
) -> int:
    """Answer `lines_in` as a lockstep program running controller `node` (net places `places`):
    `stepped(at, observer)` builds and starts it at the `start` line's time, reporting to
    `observer`. The exit status: 0 after `quit` or the end of the input, 1 after an `error` line."""
    out.write(handshake(node) + "\n")
    out.flush()
    observer = LineObserver(places, out)
    controller: Stepped | None = None
    try:
        for raw in lines_in:
            line = raw.rstrip("\r\n")
            try:
                event = parse_event(line)
                if isinstance(event, Quit):
                    return 0
                if isinstance(event, Start):
                    if controller is not None:
                        raise LockstepError("a second start")
                    controller = stepped(event.at, observer)
                elif controller is None:
                    raise LockstepError(f"{line!r} before start")
                else:
                    step(controller, event)
            except LockstepError as exc:
                return _fail(out, str(exc))
            except Exception as exc:  # the controller's own failure ends the program, said in one line
                return _fail(out, f"{line!r}: {type(exc).__name__}: {exc}")
            out.write(END + "\n")
            out.flush()
        return 0
    finally:
        if controller is not None:
            controller.close()


def step(controller: Stepped, event: Event) -> None:
    """Give `controller` one event after its start, as a replay steps it (`Start` and `Quit` are
    the caller's)."""
    match event:
        case Deliver(_, frame):
            controller.deliver((frame,))
        case Scan(at, reset, timing):
            controller.scan(at, reset=reset, timing=timing)
        case Heartbeat(at):
            controller.heartbeat(at)
        case Advance(until):
            controller.advance(until)
        case Crash(at):
            controller.crash(at)
        case Resume(at):
            controller.resume(at)
        case Drop(at):
            controller.drop_stale(at)


def _fail(out: TextIO, text: str) -> int:
    out.write(format_output(Failed(text)) + "\n")
    out.flush()
    return 1
