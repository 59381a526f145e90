"""What the wire did to a controller's frames is on record (`/can/fate`), and so is where a killed
controller came back (a `/snapshot` of part 0), and `replay --verify` re-executes such a run; a
fate or a restart's state that says other than what happened is a divergence."""

from __future__ import annotations

import base64
import re
from pathlib import Path
from typing import Any

import pytest
from fuzz_cells import PAPER_CELL

from plcnet.cli import main
from plcnet.fuzz.runner import prepare, run_schedule
from plcnet.fuzz.schedule import NOT_REPLAYED, Fault, Schedule
from plcnet.runtime.replay import verify_recording
from plcnet.testing.tamper import flip_base64_bit, tamper
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import RESTART_PART, ControlInputs, FrameFate, RawFrame, RecordError, Snapshot

FATE = FrameFate.TOPIC.topic
LINE = re.compile(r"divergence at t=(?P<t>[0-9.]+) s (?P<node>\S+) (?P<topic>\S+): expected .+, found .+")
FAULTS = (
    Fault("corrupt", "system", 1.0, 2.0, rate=0.3),
    Fault("duplicate", "R", 1.0, 2.0, rate=0.3),  # the copy at once
    Fault("duplicate", "MC", 1.0, 2.0, rate=0.3, amount=0.05),  # the copy 50 ms late
    Fault("delay", "CV1", 0.5, 3.0, rate=0.3, amount=0.05),
    Fault("drop", "CV2", 0.5, 3.0, rate=0.3),
    Fault("bus_off", "CV2", 3.6, 0.3),
    Fault("restart", "MC", 3.0, 0.5),
)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    target = prepare(PAPER_CELL, workpieces=1)
    path = tmp_path_factory.mktemp("fates") / "fates.mcap"
    outcome = run_schedule(target, Schedule(7, "mixed", target.horizon_s, FAULTS), path)
    return path, outcome


def _fates(path: Path) -> list[FrameFate]:
    return [r for r in TraceReader(path).records(FrameFate) if isinstance(r, FrameFate)]


def _read(path: Path) -> set[tuple[int, bytes]]:
    """Every frame (id and bytes) a controller's scan read."""
    return {(f.frame_id, f.data) for r in TraceReader(path).records(ControlInputs)
            if isinstance(r, ControlInputs) for f in r.frames}


def _read_corruption(path: Path) -> Any:
    """A `where` for a corrupted fate whose damaged copy a controller read (a reader that rejected it)."""
    read = _read(path)

    def where(message: dict[str, Any]) -> bool:
        carried = message["carried"]
        return message["fate"] == "corrupted" and (message["id"], base64.b64decode(carried)) in read

    return where


def _flip_last(data: str) -> str:
    """The highest bit of the last byte flipped (base64)."""
    return flip_base64_bit(data, 8 * len(base64.b64decode(data)) - 1)


def _diverges(path: Path) -> re.Match[str]:
    report = verify_recording(path)
    assert not report.ok
    match = LINE.search(report.lines()[0])
    assert match, report.lines()[0]
    return match


def test_every_fault_kind_replays() -> None:
    assert not NOT_REPLAYED
    assert Schedule(0, "mixed", 5.0, FAULTS).replayable


def test_a_run_with_every_controller_fault_is_verified(recorded: tuple[Path, Any]) -> None:
    path, outcome = recorded
    assert outcome.problems == () and outcome.verified is True
    injected = dict(outcome.injected)
    fates = _fates(path)
    kinds = [f.fate for f in fates]
    # One fate on record for each frame the injectors lost, damaged, repeated or held back.
    assert kinds.count("lost") == injected["dropped"] + injected["bus_off"] > 0
    assert kinds.count("corrupted") == injected["corrupted"] > 0
    assert kinds.count("duplicated") == injected["duplicated"] > 0
    assert kinds.count("delayed") == injected["delayed"] > 0
    late = [f for f in fates if f.fate == "duplicated" and f.at_ns != f.time_ns]
    assert late and all(f.node == "MC" for f in late)
    restarts = [r for r in TraceReader(path).records(Snapshot) if isinstance(r, Snapshot)]
    assert [(r.part, set(r.controllers)) for r in restarts] == [(RESTART_PART, {"MC"})]
    assert restarts[0].controllers["MC"]["state"]["firings"] > 0  # it came back from its state
    report = verify_recording(path)
    assert report.ok, report.lines()
    assert report.views.fates == len(fates)
    assert f"{len(fates)} fates of the wire (/can/fate) honoured" in report.lines()[0]


def test_damaged_bytes_no_reader_got_are_a_divergence(recorded: tuple[Path, Any], tmp_path: Path) -> None:
    path, _ = recorded
    copy = tmp_path / "other-bytes.mcap"
    done = tamper(path, copy, FATE, lambda m: {**m, "carried": _flip_last(m["carried"])},
                  where=_read_corruption(path))
    match = _diverges(copy)
    # A reader read the frame as the wire really carried it: no frame on record matches it.
    assert float(match["t"]) >= done.time_ns / 1e9 - 1e-9
    assert match["topic"] in ("/control/inputs", "/can/frames", "/can/wire")  # (its bits, its time)


def test_a_frame_said_lost_that_was_read_is_a_divergence(recorded: tuple[Path, Any], tmp_path: Path) -> None:
    path, _ = recorded
    copy = tmp_path / "said-lost.mcap"
    done = tamper(path, copy, FATE, lambda m: {**m, "fate": "lost", "at": None},
                  where=lambda m: m["fate"] == "delayed")
    match = _diverges(copy)
    assert match["topic"] in ("/control/inputs", "/can/frames", "/can/wire")  # (its bits, its time)
    assert float(match["t"]) > done.time_ns / 1e9  # where the delayed frame was read


def test_a_fate_of_a_frame_not_on_record_is_a_divergence(recorded: tuple[Path, Any], tmp_path: Path) -> None:
    path, _ = recorded
    copy = tmp_path / "no-such-frame.mcap"
    done = tamper(path, copy, FATE, lambda m: {**m, "data": flip_base64_bit(m["data"], 0)},
                  where=lambda m: m["fate"] == "lost", nth=1)
    match = _diverges(copy)
    assert (match["topic"], match["node"]) == (FATE, done.before["node"])
    assert abs(float(match["t"]) - done.time_ns / 1e9) < 1e-6


def test_a_damaged_frame_said_lost_is_a_divergence(recorded: tuple[Path, Any], tmp_path: Path) -> None:
    """Its readers read (and rejected) the damaged copy, which no frame on the wire now is."""
    path, _ = recorded
    copy = tmp_path / "twice.mcap"
    done = tamper(path, copy, FATE, lambda m: {**m, "fate": "lost", "carried": None},
                  where=_read_corruption(path))
    match = _diverges(copy)
    assert float(match["t"]) >= done.time_ns / 1e9 - 1e-9


def test_the_state_a_restart_came_back_with_is_verified(recorded: tuple[Path, Any], tmp_path: Path) -> None:
    path, _ = recorded
    copy = tmp_path / "restart-state.mcap"

    def a_report_further(message: dict[str, Any]) -> dict[str, Any]:
        """MC's Report counter one further: its next Report after the restart is another frame."""
        document = dict(message["controllers"]["MC"])
        state = document["state"]
        counters = {**state["counters"], "MC_Report": state["counters"]["MC_Report"] + 1}
        document["state"] = {**state, "counters": counters}
        return {**message, "controllers": {"MC": document}}

    done = tamper(path, copy, Snapshot.TOPIC.topic, a_report_further)
    match = _diverges(copy)
    assert match["node"] == "MC" and float(match["t"]) >= done.time_ns / 1e9 - 1e-9


def test_a_restart_of_a_running_controller_is_a_divergence(recorded: tuple[Path, Any],
                                                            tmp_path: Path) -> None:
    path, _ = recorded
    copy = tmp_path / "restart-other.mcap"
    # R said restarted where MC was (R never fell silent), with a state document of its own.
    tamper(path, copy, Snapshot.TOPIC.topic,
           lambda m: {**m, "controllers": {"R": {**m["controllers"]["MC"], "controller": "R"}}})
    match = _diverges(copy)
    assert (match["node"], match["topic"]) == ("R", "/snapshot")


def test_a_fate_record_says_only_what_its_kind_has() -> None:
    frame = RawFrame(5, 0x123, False, False, False, False, False, False, 2, b"\x01\x02", None)
    good = FrameFate(frame, "R", "corrupted", b"\x03\x02")
    assert FrameFate.from_json(good.to_json()) == good
    assert good.on_wire().data == b"\x03\x02"
    late = FrameFate(frame, "R", "delayed", at_ns=9)
    assert FrameFate.from_json(late.to_json()).on_wire().time_ns == 9
    bad = [
        {**good.to_json(), "carried": None},  # a corruption without its bytes
        {**good.to_json(), "carried": base64.b64encode(b"\x01\x02").decode()},  # the same bytes
        {**late.to_json(), "at": None},  # a delay without its delivery
        {**late.to_json(), "at": {"sec": 0, "nsec": 4}},  # on the wire before its send
        {**FrameFate(frame, "R", "lost").to_json(), "at": {"sec": 0, "nsec": 7}},
        {**late.to_json(), "fate": "vanished"},
    ]
    for data in bad:
        with pytest.raises(RecordError):
            FrameFate.from_json(data)


def test_a_restart_state_its_controller_cannot_load_is_bad_input(recorded: tuple[Path, Any], tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path, _ = recorded
    copy = tmp_path / "restart-unloadable.mcap"
    tamper(path, copy, Snapshot.TOPIC.topic,
           lambda m: {**m, "controllers": {"MC": {**m["controllers"]["MC"], "state": {"marking": 1}}}})
    assert main(["replay", str(copy), "--verify"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(copy) in err, err
    assert "/snapshot at t=3.500000 s (the restart of MC): the retained state does not fit" in err, err
