"""The lockstep protocol's text: every event and output a line that reads back as itself, a line
that is not the protocol refused, and `serve` answering as the stepped Python controller acts.

Why: another program (a generated C controller) is checked against this text line by line, and
against recordings through it, so a time, a frame or a marking that does not survive the round
trip would make a correct controller diverge, or a wrong one pass.
"""

from __future__ import annotations

import io
from pathlib import Path

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plcnet.control import lockstep
from plcnet.control.lockstep import (
    Advance,
    Crash,
    Deliver,
    Failed,
    Fired,
    GateChanged,
    Heartbeat,
    LockstepError,
    Quit,
    Rejected,
    Resume,
    Scan,
    Sent,
    Start,
    format_event,
    format_output,
    parse_event,
    parse_handshake,
    parse_output,
    serve,
)
from plcnet.control.observer import NullObserver, Observer
from plcnet.control.plan import CellPlan
from plcnet.control.stats import ON_TIME, ScanTiming
from plcnet.control.stepping import SteppedController
from plcnet.net.engine import Firing
from plcnet.rulebook import load
from plcnet.runtime.lockstep import main as reference_main
from plcnet.runtime.plan import plan_for_design

ROOT = Path(__file__).resolve().parents[2]
CELL = ROOT / "cells" / "robot_cell.yaml"

times = st.integers(min_value=0, max_value=10**7 * 10**9).map(lambda ns: ns / 1e9)  # to 10^7 s
frames = st.builds(
    lambda i, d: can.Message(arbitration_id=i, data=d, is_extended_id=False, dlc=len(d)),
    st.integers(min_value=0, max_value=0x7FF), st.binary(min_size=0, max_size=8),
)
words = st.text(st.characters(min_codepoint=33, max_codepoint=126, blacklist_characters=","),
                min_size=1, max_size=12)
timings = st.builds(
    ScanTiming, times, st.integers(min_value=0, max_value=10**6), st.booleans()
)


def _same_frame(a: can.Message, b: can.Message) -> bool:
    return (a.arbitration_id, bytes(a.data), a.dlc, a.is_extended_id) == (
        b.arbitration_id, bytes(b.data), b.dlc, b.is_extended_id)


@settings(max_examples=100, deadline=None)
@given(times, frames)
def test_a_frame_line_reads_back_as_the_frame_at_the_same_time(t: float, msg: can.Message) -> None:
    line = lockstep.format_frame(t, msg)
    assert line == f"({t:.9f}) can0 {msg.arbitration_id:03X}#{bytes(msg.data).hex().upper()}"
    at, back = lockstep.parse_frame(line)
    assert at == t  # nanoseconds survive nine decimals exactly
    assert _same_frame(back, msg)


events = st.one_of(
    st.builds(Start, times), st.builds(Deliver, times, frames),
    st.builds(Scan, times, st.booleans(), st.one_of(st.just(ON_TIME), timings)),
    st.builds(Heartbeat, times), st.builds(Advance, times), st.builds(Crash, times),
    st.builds(Resume, times), st.just(Quit()),
)


@settings(max_examples=100, deadline=None)
@given(events)
def test_every_event_reads_back_as_itself(event: lockstep.Event) -> None:
    back = parse_event(format_event(event))
    if isinstance(event, Deliver):
        assert isinstance(back, Deliver) and back.at == event.at and _same_frame(back.frame, event.frame)
    elif isinstance(event, Scan):
        assert isinstance(back, Scan) and (back.at, back.reset) == (event.at, event.reset)
        assert back.timing == event.timing
    else:
        assert back == event


outputs = st.one_of(
    st.builds(Sent, times, frames),
    st.builds(Fired, times, words, st.one_of(st.none(), words), st.lists(words, max_size=6).map(tuple)),
    st.builds(GateChanged, times, words, st.booleans()),
    st.builds(Rejected, times, words, frames),
    st.builds(Failed, st.text(st.characters(min_codepoint=33, max_codepoint=126), min_size=1)),
)


@settings(max_examples=100, deadline=None)
@given(outputs)
def test_every_output_reads_back_as_itself(output: lockstep.Output) -> None:
    line = format_output(output)
    assert "\n" not in line
    back = parse_output(line)
    if isinstance(output, Sent | Rejected):
        assert type(back) is type(output) and back.at == output.at  # type: ignore[union-attr]
        assert _same_frame(back.frame, output.frame)  # type: ignore[union-attr]
        if isinstance(output, Rejected):
            assert isinstance(back, Rejected) and back.reason == output.reason
    elif isinstance(output, Fired) and output.gid == "-":
        assert back == Fired(output.at, output.transition, None, output.marking)  # `-` is no gid
    elif isinstance(output, Fired) and output.marking == ("-",):
        assert back == Fired(output.at, output.transition, output.gid, ())  # `-` is no place
    else:
        assert back == output


def test_the_written_forms_are_the_protocols() -> None:
    msg = can.Message(arbitration_id=0x203, data=bytes.fromhex("8210020100"), is_extended_id=False)
    assert format_output(Sent(1.5, msg)) == "(1.500000000) can0 203#8210020100"
    assert format_output(Fired(2.0, "t3", "G1", ("p1", "p7"))) == "fire 2.000000000 t3 G1 p1,p7"
    assert format_output(Fired(2.0, "t3", None, ())) == "fire 2.000000000 t3 - -"
    assert format_output(GateChanged(0.25, "R.done", True)) == "gate 0.250000000 R.done 1"
    assert format_output(Rejected(3.0, "bad_crc", msg)) == "reject 3.000000000 bad_crc 203#8210020100"
    timing = ScanTiming(0.0015, 2, True)
    late = "scan 0.010000000 reset late=0.001500000 skipped=2 overrun"
    assert format_event(Scan(0.01, True, timing)) == late
    assert format_event(Scan(0.01)) == "scan 0.010000000"
    empty = can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False)
    assert format_event(Deliver(0.0, empty)) == "(0.000000000) can0 7FF#"
    back = parse_event("scan 1.000000000 overrun late=0.000000001")
    assert back == Scan(1.0, False, ScanTiming(1e-9, 0, True))


@pytest.mark.parametrize("line", [
    "", "scan", "scan 1.0", "scan 1.0000000000", "scan 1.000000000 late=1", "scan 1.000000000 reset reset",
    "scan 1.000000000 skipped=-1", "scan 1.000000000 early", "heartbeat", "advance 1.000000000 2.000000000",
    "(1.000000000) can0 203#82100", "(1.000000000) can0 203#abcd", "(1.000000000) can0 2030#00",
    "(1.000000000) can0 203#000000000000000000", "(1.000000000) can1 203#00", "(1.0) can0 203#00",
    "quit now", "start 1.000000000 extra", "Scan 1.000000000",
])
def test_a_line_that_is_no_event_is_refused(line: str) -> None:
    with pytest.raises(LockstepError):
        parse_event(line)


@pytest.mark.parametrize("line", [
    "", ".x", "fire 1.000000000 t1 -", "fire 1.000000000 t1 - p1 extra", "gate 1.000000000 s 2",
    "gate 1.000000000 s", "reject 1.000000000 bad_crc", "reject 1.000000000 bad_crc 203#0",
    "fire 1.0 t1 - -", "(1.000000000) can0 203#0g", "hello",
])
def test_a_line_that_is_no_output_is_refused(line: str) -> None:
    with pytest.raises(LockstepError):
        parse_output(line)


def test_the_handshake_names_the_node_and_the_version() -> None:
    assert parse_handshake(lockstep.handshake("CV1")) == "CV1"
    for bad in ("plcnet-lockstep 2 R", "plcnet-lockstep 1", "plcnet-lockstep 1 R x", "hello 1 R", ""):
        with pytest.raises(LockstepError):
            parse_handshake(bad)


def test_a_frame_no_classic_standard_frame_cannot_be_written() -> None:
    for msg in (can.Message(arbitration_id=0x800, data=b"", is_extended_id=False),
                can.Message(arbitration_id=0x100, data=b"", is_extended_id=True)):
        with pytest.raises(LockstepError):
            lockstep.format_frame(0.0, msg)


# -- serve: the reference side -------------------------------------------------------------

@pytest.fixture(scope="module")
def paper() -> tuple[CellPlan, object]:
    loaded = load(CELL)
    return plan_for_design(loaded.design), loaded.database


class _Said(NullObserver):
    """What a controller did, as the protocol would write it."""

    def __init__(self, places: tuple[str, ...]) -> None:
        self.places = places
        self.lines: list[str] = []

    def firing(self, time: float, node: str, firing: Firing, gid: str | None) -> None:
        marking = tuple(p for p in self.places if p in firing.marking)
        self.lines.append(format_output(Fired(time, firing.transition, gid, marking)))

    def frame(self, time: float, node: str, direction: str, msg: can.Message) -> None:
        if direction == "tx":
            self.lines.append(format_output(Sent(time, msg)))

    def gate(self, time: float, node: str, signal: str, value: bool) -> None:
        self.lines.append(format_output(GateChanged(time, signal, value)))

    def rejected(self, time: float, node: str, msg: can.Message, reason: str, detail: str) -> None:
        self.lines.append(format_output(Rejected(time, reason, msg)))


def _script(plan: CellPlan, database: object, name: str) -> list[lockstep.Event]:
    """Two seconds of controller `name`: scans every cycle, heartbeats, a frame it reads with a
    bad checksum, a late scan, an operator reset, a silence and a resume."""
    me = plan.controller(name)
    probe = SteppedController(plan, name, database, NullObserver())  # type: ignore[arg-type]
    read_ids = sorted(f["can_id"] for f in probe.node.port.filters or ())
    probe.close()
    garbage = can.Message(arbitration_id=read_ids[0], data=bytes(8), is_extended_id=False)
    script: list[lockstep.Event] = [Start(0.0)]
    for k in range(200):
        t = k * me.cycle_s
        if k == 30:
            script.append(Deliver(t, garbage))
        if k == 120:
            script.append(Crash(t))
        if k == 150:
            script.append(Resume(t))
        timing = ScanTiming(0.002, 1, False) if k == 60 else ON_TIME
        script.append(Scan(t, reset=k == 90, timing=timing))
        if k % round(plan.heartbeat_s / me.cycle_s) == 0:
            script.append(Heartbeat(t))
        script.append(Advance(t + me.cycle_s / 2))
    return script


def _direct(stepped: SteppedController, event: lockstep.Event) -> None:
    """The event as a replay gives it to the controller."""
    if isinstance(event, Deliver):
        stepped.deliver([event.frame])
    elif isinstance(event, Scan):
        stepped.scan(event.at, reset=event.reset, timing=event.timing)
    elif isinstance(event, Heartbeat):
        stepped.heartbeat(event.at)
    elif isinstance(event, Advance):
        stepped.advance(event.until)
    elif isinstance(event, Crash):
        stepped.crash(event.at)
    elif isinstance(event, Resume):
        stepped.resume(event.at)


@pytest.mark.parametrize("name", ["system", "R"])
def test_serve_answers_with_what_the_stepped_controller_does(paper, name: str) -> None:
    plan, database = paper
    places = tuple(p.name for p in plan.controller(name).net.places)
    script = _script(plan, database, name)
    # Expected: the controller stepped directly, each event's outputs then the end of the answer.
    said = _Said(places)
    expected = [lockstep.handshake(name)]
    direct: SteppedController | None = None
    for event in script:
        if isinstance(event, Start):
            direct = SteppedController(plan, name, database, said, origin=event.at)  # type: ignore[arg-type]
        else:
            assert direct is not None
            _direct(direct, event)
        expected += [*said.lines, "."]
        said.lines.clear()
    assert direct is not None
    direct.close()
    assert any(line.startswith("reject ") for line in expected)
    assert sum(1 for line in expected if line.startswith("(")) > 10

    def build(at: float, observer: Observer) -> SteppedController:
        return SteppedController(plan, name, database, observer, origin=at)  # type: ignore[arg-type]

    out = io.StringIO()
    lines = [format_event(e) + "\n" for e in script] + ["quit\n", "scan 9.000000000\n"]
    assert serve(name, places, build, lines, out) == 0
    assert out.getvalue().splitlines() == expected  # nothing after quit


def test_serve_says_error_and_stops_on_a_line_it_cannot_take(paper) -> None:
    plan, database = paper

    def build(at: float, observer: Observer) -> SteppedController:
        return SteppedController(plan, "CV1", database, observer, origin=at)  # type: ignore[arg-type]

    for lines, why in ((["scan 0.000000000\n"], "before start"),
                       (["start 0.000000000\n", "scan 0.01\n"], "nine decimals"),
                       (["start 0.000000000\n", "start 0.000000000\n"], "a second start")):
        out = io.StringIO()
        assert serve("CV1", (), build, lines, out) == 1
        said = out.getvalue().splitlines()
        assert said[0] == "plcnet-lockstep 1 CV1"
        assert said[-1].startswith("error ") and why in said[-1]
    out = io.StringIO()
    assert serve("CV1", (), build, [], out) == 0  # the end of the input is a quit
    assert out.getvalue() == "plcnet-lockstep 1 CV1\n"


@pytest.mark.parametrize(("args", "said"), [
    ([str(CELL), "XX"], "no controller 'XX'"),
    ([str(ROOT / "cells" / "missing.yaml"), "R"], "missing.yaml"),
])
def test_the_reference_program_refuses_a_bad_cell_or_node_in_one_line(
    args: list[str], said: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert reference_main([*args, "--lockstep"]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1 and said in lines[0], err
    assert lines[0].startswith("plcnet.runtime.lockstep: ")
