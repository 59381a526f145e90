"""A simulated run's recording written by a forked process: the same records as one written in
the run's process, its errors the same one line, and a killed run's file a cut one that verifies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from plcnet.errors import InputError, InternalError
from plcnet.runtime.launch import build_run, open_recording
from plcnet.runtime.recorder_process import RecorderProcess, recorder_process_fits
from plcnet.runtime.replay import verify_recording
from plcnet.trace import TraceReader
from plcnet.trace.recorder import Recorder
from plcnet.trace.records import NetGate
from plcnet.trace.replay import WALL_START

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "cells" / "robot_cell.yaml"
TWO_ROBOTS = ROOT / "cells" / "two_robot_cell.yaml"


def _record(cell: Path, path: Path, workpieces: int, process: bool | None) -> type:
    run, _plan = build_run(cell, bus=None, clock="sim")
    with run, open_recording(run, path, None, "sim", process=process) as recording:
        assert recording is not None
        kind = type(recording.recorder)
        run.start()
        run.run(stop=lambda: run.workpieces_out >= workpieces or run.holding)
        run.hold_and_stop()
        recording.finish(run)
    return kind


@pytest.mark.parametrize("cell", [PAPER, TWO_ROBOTS], ids=["paper", "two_robots"])
def test_a_recorder_process_writes_what_the_run_process_would(cell: Path, tmp_path: Path) -> None:
    here, there = tmp_path / "here.mcap", tmp_path / "there.mcap"
    assert _record(cell, here, 2, process=False) is Recorder
    assert _record(cell, there, 2, process=True) is RecorderProcess
    ours, theirs = TraceReader(here), TraceReader(there)
    records = list(ours.records())
    assert len(records) > 1000
    assert list(theirs.records()) == records
    a, b = ours.metadata()["plcnet"], theirs.metadata()["plcnet"]
    unlike = {key for key in a | b if a.get(key) != b.get(key)}
    assert unlike == {WALL_START}  # two runs, two starts
    assert [(item.name, item.data, item.log_time_ns) for item in theirs.attachments()] == [
        (item.name, item.data, item.log_time_ns) for item in ours.attachments()]
    assert theirs.truncation is None
    report = verify_recording(there)
    assert report.divergence is None and report.truncation is None, report.lines()


def test_only_a_simulated_run_with_nothing_from_outside_forks_its_recorder() -> None:
    if threading.active_count() > 1:  # what an earlier test left running: it would be copied held
        assert not recorder_process_fits(realtime=False, monitored=False)
        return
    assert recorder_process_fits(realtime=False, monitored=False)
    assert not recorder_process_fits(realtime=True, monitored=False)  # a daemon keeps its recorder
    assert not recorder_process_fits(realtime=False, monitored=True)  # a monitor's thread records too
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert not recorder_process_fits(realtime=False, monitored=False)
    finally:
        stop.set()
        other.join()


def test_a_simulated_run_forks_its_recorder_where_it_can(tmp_path: Path) -> None:
    kind = _record(PAPER, tmp_path / "run.mcap", 1, process=None)
    fits = recorder_process_fits(realtime=False, monitored=False)
    assert kind is (RecorderProcess if fits else Recorder)


def test_a_file_the_recorder_process_cannot_write_is_the_same_one_line(tmp_path: Path) -> None:
    folder = tmp_path / "a-folder.mcap"
    folder.mkdir()
    messages = []
    for process in (False, True):
        run, _plan = build_run(PAPER, bus=None, clock="sim")
        opening = open_recording(run, folder, None, "sim", process=process)
        with run, pytest.raises(InputError) as caught, opening:
            pass
        messages.append(str(caught.value))
    assert messages[0] == messages[1]
    assert messages[0].startswith(f"{folder}: cannot write the recording")


def test_a_killed_run_leaves_a_cut_file_of_what_it_handed_over(tmp_path: Path) -> None:
    """SIGKILL of `plcnet run --clock sim`: its recorder process writes what it was handed into
    complete chunks and leaves the file without a summary, which verifies as a cut recording."""
    path = tmp_path / "killed.mcap"
    process = subprocess.Popen(
        [sys.executable, "-m", "plcnet", "run", str(PAPER), "--clock", "sim", "--workpieces", "100000",
         "--record", str(path)],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, cwd=ROOT,
    )
    try:
        deadline = time.monotonic() + 60
        while (not path.exists() or path.stat().st_size < 400_000) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert path.exists() and path.stat().st_size >= 400_000  # past its attachments (about 130 kB)
    finally:
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)
    assert process.stdout is not None
    process.stdout.read()  # its end: the recorder process, which holds the pipe too, has ended
    reader = TraceReader(path)
    assert sum(1 for _ in reader.records()) > 1000
    assert reader.truncation is not None and reader.truncation.cut_at == path.stat().st_size
    report = verify_recording(path)
    assert report.divergence is None, report.lines()
    assert report.truncation is not None
    assert sum(counts.firings for counts in report.counts.values()) > 0


def test_a_stop_sent_to_the_whole_process_group_finishes_the_file(tmp_path: Path) -> None:
    """SIGTERM to `plcnet run`'s process group (what a service manager sends): the run stops as it
    stops on its own, and its recorder process, which ignores the signal, finishes the file."""
    path = tmp_path / "stopped.mcap"
    process = subprocess.Popen(
        [sys.executable, "-m", "plcnet", "run", str(PAPER), "--clock", "sim", "--workpieces", "100000",
         "--record", str(path), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, cwd=ROOT,
        start_new_session=True, text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while (not path.exists() or path.stat().st_size < 400_000) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        os.killpg(process.pid, signal.SIGTERM)
        _out, err = process.communicate(timeout=60)
    assert process.returncode in (0, 1), err
    reader = TraceReader(path)
    assert sum(1 for _ in reader.records()) > 1000
    assert reader.truncation is None
    report = verify_recording(path)
    assert report.divergence is None and report.truncation is None, report.lines()


def test_a_bug_in_the_recorder_process_is_an_internal_error_at_close(tmp_path: Path) -> None:
    """The child stops at what it cannot record, keeps what it recorded before (a cut file), and
    the run hears of it when it closes: a bug of plcnet's (exit 3), not the user's file."""
    path = tmp_path / "run.mcap"
    run, _plan = build_run(PAPER, bus=None, clock="sim")
    with run:
        process = RecorderProcess(path, database=run.database, places={}, metadata={"cell": "x"},
                                  clock=run.scheduler.now)
        for value in range(300):
            process.gate(value * 0.01, "system", "s", bool(value % 2))
        process.write(object())  # type: ignore[arg-type]  # no topic has it
        process.gate(5.0, "system", "s", True)
        with pytest.raises(InternalError, match="the recorder process failed: AttributeError"):
            process.close()
        process.close()  # once is enough
    reader = TraceReader(path)
    gates = [record for record in reader.records() if isinstance(record, NetGate)]
    assert [record.value for record in gates] == [bool(v % 2) for v in range(300)]
    assert reader.truncation is not None
