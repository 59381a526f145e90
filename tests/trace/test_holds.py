"""`plcnet trace`: hold intervals and the frames per second by kind during them and outside them.

Recordings of the paper's cell on the simulated clock (a crashed node, an injected stall) and a
small hand-made one for the rules at the edges. Every expectation is counted here from the
recording's raw frames (TraceReader), each frame's kind from its message name in the run's own
DBC (fieldbus names), against the run's own log of holds and resumes where there is one.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can
import cantools
import pytest

from plcnet.cell.load import load_cell
from plcnet.cli import main
from plcnet.fieldbus import SYSTEM_NODE, Function, cell_database, messages_by_id, parse_message_name
from plcnet.testing.hilcell import start_cell
from plcnet.trace.reader import TraceReader
from plcnet.trace.recorder import Recorder
from plcnet.trace.records import NS_PER_S, CanFrame, CellEvent, EventKind, RawFrame, time_ns_of
from plcnet.trace.summary import summarise

ROOT = Path(__file__).resolve().parents[2]
ROBOT_CELL = ROOT / "cells" / "robot_cell.yaml"
KINDS = ("heartbeat", "status", "coordinator", "report", "command", "other")
OF_FUNCTION = {Function.HEARTBEAT: "heartbeat", Function.STATUS: "status", Function.REPORT: "report",
               Function.COMMAND: "command"}
FROM_COORDINATOR = (Function.FIRE, Function.RELEASE, Function.RESYNC)


def robot_cell_database() -> cantools.database.can.Database:
    return cell_database(load_cell(ROBOT_CELL))


def kind_of(names: dict[int, str], frame: RawFrame) -> str:
    """What a frame is, by its message's name."""
    if frame.error or frame.extended or frame.frame_id not in names:
        return "other"
    parsed = parse_message_name(names[frame.frame_id])
    if parsed is None:
        return "other"
    if parsed.function in FROM_COORDINATOR:
        return "coordinator" if parsed.owner == SYSTEM_NODE else "other"
    return OF_FUNCTION.get(parsed.function, "other")


@dataclass(frozen=True)
class Span:
    start_ns: int
    end_ns: int | None  # None: to the end of the recording, its last message included


def counted(path: Path, names: dict[int, str], spans: list[Span]) -> tuple[list[Counter[str]], Counter[str]]:
    """Frames by kind in each span, and in all the recording."""
    inside: list[Counter[str]] = [Counter() for _ in spans]
    every: Counter[str] = Counter()
    for record in TraceReader(path).records(CanFrame):
        kind = kind_of(names, record.frame)
        every[kind] += 1
        for span, counts in zip(spans, inside, strict=True):
            if span.start_ns <= record.time_ns and (span.end_ns is None or record.time_ns < span.end_ns):
                counts[kind] += 1
    return inside, every


def trace_json(path: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    assert main(["trace", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)["bus_in_holds"]


def trace_text(path: Path, capsys: pytest.CaptureFixture[str]) -> list[str]:
    assert main(["trace", str(path)]) == 0
    return capsys.readouterr().out.splitlines()


def assert_rates(part: dict, counts: Counter[str], seconds: float) -> None:
    """Counts as counted here, rates over `seconds` (none over no time at all)."""
    assert part["duration_s"] == pytest.approx(seconds, abs=1e-9)
    assert part["frames"] == {**{kind: counts[kind] for kind in KINDS}, "total": sum(counts.values())}
    for kind, count in (*((kind, counts[kind]) for kind in KINDS), ("total", sum(counts.values()))):
        expected = None if seconds == 0 else pytest.approx(count / seconds)
        assert part["frames_per_s"][kind] == expected, kind


# -- a crashed robot, a second node silent in the same hold, a reset, a second hold to the end --


@dataclass(frozen=True)
class HeldRun:
    path: Path
    names: dict[int, str]
    holds: list[tuple[float, str]]  # the run's own log: (time, reason)
    resumes: list[float]


@pytest.fixture(scope="module")
def held_run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[HeldRun]:
    path = tmp_path_factory.mktemp("holds") / "held.mcap"
    cell = start_cell(ROBOT_CELL, record=path)
    try:
        assert cell.run_until(lambda: cell.now >= 3.0, 10.0)
        cell.crash("R")
        assert cell.run_until(cell.holding, 2.0)
        cell.run_for(1.0)
        cell.crash("MC")  # silent too while the cell holds: a second reason, the same hold
        cell.run_for(1.5)
        cell.resume("R")
        cell.resume("MC")
        cell.run_for(1.0)
        cell.reset()
        assert cell.run_until(lambda: not cell.holding(), 3.0)
        cell.run_for(3.0)
        cell.crash("CV2")
        assert cell.run_until(cell.holding, 2.0)
        cell.run_for(1.0)
        holds = [(e.time, e.text) for e in cell.log.events_of("hold")]
        resumes = [e.time for e in cell.log.events_of("resume")]
        names = {frame_id: m.name for frame_id, m in messages_by_id(cell.run.database).items()}
    finally:
        cell.close()
    yield HeldRun(path, names, holds, resumes)


def test_each_hold_runs_from_its_first_hold_event_to_its_resume_or_the_end(
    held_run: HeldRun, capsys: pytest.CaptureFixture[str]
) -> None:
    (r_down, r_why), (mc_down, mc_why), (cv2_down, cv2_why) = held_run.holds
    (resumed,) = held_run.resumes
    assert r_down < mc_down < resumed < cv2_down
    reader = TraceReader(held_run.path)
    for _ in reader.records(CanFrame):
        pass
    start_ns, last_ns = reader.log_times
    start_s, end_s = start_ns / NS_PER_S, last_ns / NS_PER_S
    report = trace_json(held_run.path, capsys)
    assert report["kinds_from"] == "dbc/robot_cell.generated.dbc"
    first, second = report["intervals"]
    assert first["start_s"] == pytest.approx(r_down - start_s)
    assert first["end_s"] == pytest.approx(resumed - start_s)
    assert first["reason"] == r_why and r_why.startswith("R silent")
    assert first["reasons"] == [r_why, mc_why] and mc_why.startswith("MC silent")
    assert first["until"] == "resume"
    assert second["start_s"] == pytest.approx(cv2_down - start_s)
    assert second["end_s"] == pytest.approx(end_s - start_s)
    assert second["reasons"] == [cv2_why] and cv2_why.startswith("CV2 silent")
    assert second["until"] == "end of recording"
    assert {first["node"], second["node"]} == {"system"}


def test_frames_per_second_by_kind_in_each_hold_and_while_running(
    held_run: HeldRun, capsys: pytest.CaptureFixture[str]
) -> None:
    (r_down, _), _, (cv2_down, _) = held_run.holds
    (resumed,) = held_run.resumes
    reader = TraceReader(held_run.path)
    for _ in reader.records(CellEvent):
        pass
    start_ns, last_ns = reader.log_times
    spans = [Span(time_ns_of(r_down), time_ns_of(resumed)), Span(time_ns_of(cv2_down), None)]
    (first, second), every = counted(held_run.path, held_run.names, spans)
    lengths = [(span.end_ns or last_ns) - span.start_ns for span in spans]
    lengths = [length / NS_PER_S for length in lengths]
    report = trace_json(held_run.path, capsys)
    for part, counts, seconds in zip(report["intervals"], (first, second), lengths, strict=True):
        assert_rates(part, counts, seconds)
    assert_rates(report["holding"], first + second, sum(lengths))
    assert_rates(report["running"], every - first - second, (last_ns - start_ns) / NS_PER_S - sum(lengths))
    # What the comparison is for: the coordinator fires nothing while the cell holds, and it does
    # while it runs; heartbeats and device Status go on.
    fires = {fid for fid, name in held_run.names.items() if name == f"{SYSTEM_NODE}_Fire"}
    frames = list(TraceReader(held_run.path).records(CanFrame))
    held = [f for f in frames if any(
        s.start_ns <= f.time_ns and (s.end_ns is None or f.time_ns < s.end_ns) for s in spans)]
    assert not any(f.frame.frame_id in fires for f in held)
    assert report["running"]["frames"]["coordinator"] > 0
    assert report["holding"]["frames"]["heartbeat"] > 0 and report["holding"]["frames"]["status"] > 0


def test_the_text_summary_has_a_row_per_hold_and_running_beside_them(
    held_run: HeldRun, capsys: pytest.CaptureFixture[str]
) -> None:
    report = trace_json(held_run.path, capsys)
    lines = trace_text(held_run.path, capsys)
    at = lines.index("bus during holds: frames/s in this recording, coordinator = its Fire, Release, Resync "
                     "(kinds from dbc/robot_cell.generated.dbc)")
    header, first, second, holding, running = lines[at + 1: at + 6]
    assert header.split() == ["from", "s", "length", "s", "total", *KINDS]

    def numbers(part: dict) -> list[str]:
        return [f"{part['duration_s']:.3f}"] + [
            f"{part['frames_per_s'][kind]:.1f}" for kind in ("total", *KINDS)]

    one, two = report["intervals"]
    assert first.split()[:11] == ["hold", "1", f"{one['start_s']:.3f}", *numbers(one)]
    assert first.endswith(f"  {one['reason']} (+1 more)")
    assert second.split()[:11] == ["hold", "2", f"{two['start_s']:.3f}", *numbers(two)]
    assert second.endswith(f"  {two['reason']}, still holding at the end")
    assert holding.split() == ["holding", *numbers(report["holding"])]
    assert running.split() == ["running", *numbers(report["running"])]


# -- `plcnet run` on the simulated clock ends at a hold ---------------------------------------


def test_a_simulated_run_ends_at_its_hold_an_interval_of_no_length_without_rates(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Nobody resets a simulated cell, so `plcnet run` stops at the hold: the frames sent at its
    instant are counted in it, and it has no rate (no time); the run before it has."""
    text = ROBOT_CELL.read_text()
    text = text.replace("    timings: {move_s:", "    faults: {stall: [grip]}\n    timings: {move_s:", 1)
    cell = tmp_path / "stalling_cell.yaml"
    cell.write_text(text + f"library: {ROBOT_CELL.parent / 'library'}\n")
    path = tmp_path / "stall.mcap"
    assert main(["run", str(cell), "--clock", "sim", "--bus", "virtual:holds-stall", "--record", str(path),
                 "--quiet"]) == 1
    capsys.readouterr()
    reader = TraceReader(path)
    hold_events = [e for e in reader.records(CellEvent) if e.kind is EventKind.HOLD]
    start_ns, last_ns = reader.log_times
    assert hold_events and not any(e.kind is EventKind.RESUME for e in TraceReader(path).records(CellEvent))
    names = {fid: m.name for fid, m in messages_by_id(robot_cell_database()).items()}
    (inside,), every = counted(path, names, [Span(hold_events[0].time_ns, None)])
    report = trace_json(path, capsys)
    (hold,) = report["intervals"]
    assert hold["reasons"] == [e.text for e in hold_events] and "R fault stall" in hold["reason"]
    assert hold["until"] == "end of recording"
    assert hold["start_s"] == pytest.approx((hold_events[0].time_ns - start_ns) / NS_PER_S)
    assert hold["end_s"] == pytest.approx((last_ns - start_ns) / NS_PER_S)
    assert last_ns == hold_events[0].time_ns
    assert sum(inside.values()) > 0
    assert_rates(hold, inside, 0.0)
    assert_rates(report["running"], every - inside, (hold_events[0].time_ns - start_ns) / NS_PER_S)
    row = next(line for line in trace_text(path, capsys) if line.startswith("  hold 1 "))
    assert row.split()[3:11] == ["0.000", *["-"] * 7]


def test_a_recording_without_holds_says_none(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "clean.mcap"
    assert main(["run", str(ROBOT_CELL), "--clock", "sim", "--workpieces", "1", "--bus", "virtual:holds-none",
                 "--record", str(path), "--quiet"]) == 0
    capsys.readouterr()
    reader = TraceReader(path)
    assert not any(e.kind in (EventKind.HOLD, EventKind.RESUME) for e in reader.records(CellEvent))
    start_ns, last_ns = reader.log_times
    names = {fid: m.name for fid, m in messages_by_id(robot_cell_database()).items()}
    _, every = counted(path, names, [])
    report = trace_json(path, capsys)
    assert report["intervals"] == []
    assert report["holding"]["duration_s"] == 0 and report["holding"]["frames"]["total"] == 0
    assert set(report["holding"]["frames_per_s"].values()) == {None}
    assert_rates(report["running"], every, (last_ns - start_ns) / NS_PER_S)
    assert "bus during holds: no hold recorded" in trace_text(path, capsys)


# -- the rules at the edges, on a recording made by hand --------------------------------------

START = 100.0


def _frame(database: cantools.database.can.Database, name: str, at: float) -> can.Message:
    message = database.get_message_by_name(name)
    return can.Message(timestamp=START + at, arbitration_id=message.frame_id, is_extended_id=False,
                       data=bytes(message.length))


def write_edges(path: Path, metadata: dict[str, str] | None = None, dbc: bytes | None = None) -> None:
    """Frames at the very instant of a hold and of its resume, a second hold event inside a hold,
    a refused reset and a resume outside any hold (neither ends or starts one), a 29-bit and an
    error frame, and a hold still open at the last message."""
    db = robot_cell_database()
    dbc = db.as_dbc_string().encode() if dbc is None else dbc
    steps: list[tuple[str, object]] = [
        ("frame", _frame(db, "R_Heartbeat", 0.0)), ("frame", _frame(db, "SYS_Fire", 0.2)),
        ("frame", _frame(db, "R_Command", 0.4)),
        ("frame", _frame(db, "R_Report", 1.0)), ("frame", _frame(db, "MC_Status", 1.0)),
        ("event", ("hold", "R silent", 1.0)),
        ("frame", _frame(db, "SYS_Heartbeat", 1.0)),
        ("event", ("hold", "MC fault", 1.5)), ("frame", _frame(db, "R_Heartbeat", 1.5)),
        ("event", ("reset", "reset refused: nodes still down or faulted", 2.0)),
        ("frame", _frame(db, "MC_Status", 2.5)),
        ("frame", can.Message(timestamp=START + 2.5, arbitration_id=0x18FF0001, data=b"\x01")),
        ("frame", can.Message(timestamp=START + 2.6, is_error_frame=True)),
        ("frame", _frame(db, "SYS_Heartbeat", 3.0)),
        ("event", ("resume", "hold cleared, cell resumes", 3.0)),
        ("frame", _frame(db, "SYS_Fire", 3.0)),
        ("event", ("resume", "hold cleared, cell resumes", 3.5)), ("frame", _frame(db, "R_Sync", 3.5)),
        ("event", ("hold", "CV2 silent", 4.0)), ("frame", _frame(db, "SYS_Heartbeat", 4.0)),
        ("frame", _frame(db, "R_Heartbeat", 5.0)),
    ]
    with Recorder(path, metadata={"cell": "robot_cell", **(metadata or {})},
                  attachments=[("dbc/robot_cell.generated.dbc", "text/x-dbc", dbc)]) as recorder:
        for what, item in steps:
            if what == "frame":
                assert isinstance(item, can.Message)
                recorder.record_frame(item, node="test")
            else:
                kind, text, at = item  # type: ignore[misc]
                recorder.record_event(kind, "system", text, log_time=START + at)


def test_the_edges_of_a_hold(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "edges.mcap"
    write_edges(path)
    report = trace_json(path, capsys)
    first, second = report["intervals"]
    assert (first["start_s"], first["end_s"], first["until"]) == (1.0, 3.0, "resume")
    assert first["reasons"] == ["R silent", "MC fault"]
    # At the hold's instant: the report and status before its event count in it; at the resume's
    # instant the heartbeat before its event counts as running.
    assert_rates(first, Counter(heartbeat=2, status=2, report=1, other=2), 2.0)
    assert (second["start_s"], second["end_s"], second["until"]) == (4.0, 5.0, "end of recording")
    assert_rates(second, Counter(heartbeat=2), 1.0)
    assert_rates(report["holding"], Counter(heartbeat=4, status=2, report=1, other=2), 3.0)
    assert_rates(report["running"], Counter(heartbeat=2, coordinator=2, command=1, other=1), 2.0)


def test_without_kinds_every_frame_is_other(tmp_path: Path) -> None:
    path = tmp_path / "edges.mcap"
    write_edges(path)
    report = summarise(TraceReader(path)).hold_report
    assert report is not None and report.kinds_from is None
    assert report.holding.frames == {**dict.fromkeys(KINDS, 0), "other": 9}
    assert report.running.frames == {**dict.fromkeys(KINDS, 0), "other": 6}


def test_a_recording_of_a_process_without_the_system_controller_says_why_it_has_no_holds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "machines.mcap"
    with Recorder(path, metadata={"cell": "robot_cell", "nodes": "R,MC"}) as recorder:
        recorder.record_frame(can.Message(timestamp=START, arbitration_id=1, is_extended_id=False), node="R")
    lines = trace_text(path, capsys)
    assert ("bus during holds: no hold recorded (this process does not run the system controller, "
            "which records holds)") in lines


def test_a_damaged_cell_dbc_attachment_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad_dbc.mcap"
    write_edges(path, dbc=b"BO_ nonsense\n")
    assert main(["trace", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert len(err.splitlines()) == 1
    assert f"{path}: attachment dbc/robot_cell.generated.dbc: cannot load DBC" in err
