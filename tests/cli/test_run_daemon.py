"""`plcnet run` as a service: `--record-rotate` by size and by time, SIGTERM/SIGINT stop it cleanly.

Why: a daemon runs for weeks and is stopped by its service manager; each rotated file and the
file open at the stop must be a finished, self-contained recording (its own metadata and
attachments), and together the files must hold exactly what one file would have held.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from plcnet.cli import main
from plcnet.runtime.rotation import parse_rotation, part_path
from plcnet.trace.reader import TraceReader
from plcnet.trace.summary import summarise

ROOT = Path(__file__).resolve().parents[2]
CELL = ROOT / "cells" / "robot_cell.yaml"


def run_sim(tmp_path: Path, name: str, *extra: str) -> None:
    code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "2", "--quiet",
                 "--record", str(tmp_path / name), *extra])
    assert code == 0


def parts(tmp_path: Path, stem: str) -> list[Path]:
    return sorted(tmp_path.glob(f"{stem}-*.mcap"))


def frames_of(paths: list[Path]) -> list[tuple[float, int, bytes]]:
    return [(m.timestamp, m.arbitration_id, bytes(m.data)) for p in paths for m in TraceReader(p).frames()]


def firings_of(paths: list[Path]) -> list[tuple[float, str, str]]:
    rows = []
    for path in paths:
        for message in TraceReader(path).messages(["/net/firings"]):
            body = message.data
            rows.append((message.log_time, body["controller"], body["transition"]))
    return rows


def assert_self_contained(path: Path, index: int, spec: str) -> None:
    reader = TraceReader(path)
    assert reader.truncation is None, reader.truncation
    info = reader.metadata()["plcnet"]
    assert (info["cell"], info["part"], info["rotate"]) == ("robot_cell", str(index), spec)
    names = {a.name for a in reader.attachments()}
    assert any(n.endswith("robot_cell.yaml") for n in names) and any(n.endswith(".dbc") for n in names)
    nodes = {m.data["node"] for m in reader.messages(["/scan/stats"])}
    assert nodes == {"system", "CV1", "R", "MC", "CV2"}  # every file has the scan statistics so far


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The same simulated run recorded to one file."""
    folder = tmp_path_factory.mktemp("whole")
    run_sim(folder, "whole.mcap")
    return [folder / "whole.mcap"]


# a run of 2 workpieces records about 40 KB of data, and each part after the first begins with a
# snapshot of about 20 KB
@pytest.mark.parametrize("spec", ["25KB", "2s"])
def test_rotated_files_are_self_contained_and_hold_exactly_one_run(
    tmp_path: Path, whole: list[Path], spec: str
) -> None:
    run_sim(tmp_path, "rot.mcap", "--record-rotate", spec)
    files = parts(tmp_path, "rot")
    assert len(files) >= 3, files
    assert not (tmp_path / "rot.mcap").exists()
    for index, path in enumerate(files, start=1):
        assert path == part_path(tmp_path / "rot.mcap", index)
        assert_self_contained(path, index, spec)
    # the simulated clock makes both runs the same run: nothing lost or doubled at the seams
    assert frames_of(files) == frames_of(whole)
    assert firings_of(files) == firings_of(whole)
    rotation = parse_rotation(spec)
    for path in files[:-1]:
        reader = TraceReader(path)
        times = [m.log_time for m in reader.messages(["/can/frames"])]
        if rotation.max_seconds is not None:  # checked every 0.1 s of run time
            assert times[-1] - times[0] <= rotation.max_seconds + 0.1 + 1e-9
        else:
            assert path.stat().st_size >= rotation.max_bytes


@pytest.mark.parametrize(
    ("text", "expected"),
    [("64MB", (64_000_000, None)), ("512KiB", (524_288, None)), ("1h", (None, 3600.0)),
     ("30m", (None, 1800.0)), ("1.5s", (None, 1.5)), ("2d", (None, 172_800.0))],
)
def test_rotation_specs(text: str, expected: tuple[int | None, float | None]) -> None:
    rotation = parse_rotation(text)
    assert (rotation.max_bytes, rotation.max_seconds) == expected


@pytest.mark.parametrize("text", ["64", "MB", "3XB", "1KB", "0s", "1 h x"])
def test_bad_rotation_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str], text: str) -> None:
    assert main(["run", str(CELL), "--no-record", "--record-rotate", text]) == 2
    err = capsys.readouterr().err.strip()
    assert "--record-rotate" in err and "\n" not in err and "Traceback" not in err


def start_daemon(tmp_path: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "plcnet", "run", str(CELL), "--bus", f"virtual:daemon-{tmp_path.name}",
         "--clock", "real", "--workpieces", "0", "--quiet", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
    )


def wait_for(condition, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.05)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_daemon_and_finishes_every_rotated_file(tmp_path: Path, signum: int) -> None:
    daemon = start_daemon(tmp_path, "--record", "run.mcap", "--record-rotate", "1s")
    try:
        wait_for(lambda: len(parts(tmp_path, "run")) >= 3)  # two rotations on the real clock
    finally:
        daemon.send_signal(signum)
        out, err = daemon.communicate(timeout=20)
    assert daemon.returncode == 0, out + err
    assert f"stopped by {signal.Signals(signum).name}" in out and "Traceback" not in err
    files = parts(tmp_path, "run")
    assert f"recorded to {len(files)} files" in out
    for index, path in enumerate(files, start=1):
        assert_self_contained(path, index, "1s")
    # The signal may come right after a rotation: the last file may hold only the stop, every
    # file before it holds a whole second of the run.
    assert all(summarise(TraceReader(path)).frames > 0 for path in files[:-1])
    stops = [m.data for m in TraceReader(files[-1]).messages(["/cell/events"]) if m.data["kind"] == "stop"]
    assert stops, "the stop is on record in the last file"
