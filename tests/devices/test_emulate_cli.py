"""`plcnet emulate`: the machines alone on a bus, driven from another process; bad input exits 2."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from devicerig import CELL_FILE, Driver

from plcnet.cell.load import load_cell
from plcnet.cli import main
from plcnet.clock import RealClock, Scheduler
from plcnet.fieldbus import open_bus


def fast_cell(tmp_path: Path) -> Path:
    """The paper's cell with its robot ten times faster, so a real-clock test stays short."""
    text = CELL_FILE.read_text(encoding="utf-8").replace(
        "{move_s: 0.4, approach_s: 0.2, retreat_s: 0.2, grip_s: 0.1, release_s: 0.1}",
        "{move_s: 0.04, approach_s: 0.02, retreat_s: 0.02, grip_s: 0.01, release_s: 0.01}",
    ).replace("\nmachines:", f"\nlibrary: {CELL_FILE.parent / 'library'}\nmachines:", 1)
    path = tmp_path / "fast_cell.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_a_robot_emulated_in_another_process_is_driven_over_the_remote_bus(
    remote_bus: str, tmp_path: Path
) -> None:
    cell_file = fast_cell(tmp_path)
    process = subprocess.Popen(
        [sys.executable, "-m", "plcnet", "emulate", str(cell_file), "--bus", remote_bus,
         "--only", "R", "--clock", "real", "--quiet", "--record", str(tmp_path / "emulate.mcap")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    _wait_started(process)
    scheduler = Scheduler(RealClock())
    driver = Driver(load_cell(cell_file), scheduler, bus=open_bus(remote_bus))
    try:
        assert driver.run_until(lambda: "R" in driver.status, timeout=10), process.poll()
        moved = driver.do("R", "move", Target="S31", timeout=5)
        assert (moved["State"], moved["Position"]) == ("done", "S31")
        inside = driver.do("R", "approach", Target="S32", timeout=5)
        assert (inside["State"], inside["Position"]) == ("done", "S32")
        nothing = driver.do("R", "grip", timeout=5)  # no MC in that process, so no part in S32
        assert (nothing["State"], nothing["Error"]) == ("error", "no_part")
        driver.send("CV1", "carry_in")  # not emulated there: nobody answers
        back = driver.do("R", "retreat", timeout=5)
        assert (back["State"], back["Position"]) == ("done", "S31")
        assert "CV1" not in driver.status
    finally:
        driver.close()
        process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=20)
    assert process.returncode == 0, stderr
    summary = re.search(r"R: (\d+) sent, (\d+) accepted, (\d+) rejected", stderr)
    assert summary is not None, stderr
    # four R commands; CV1's command never reached R's check (its receive filter passes R's command)
    assert (int(summary.group(2)), int(summary.group(3))) == (4, 0)
    assert "Traceback" not in stderr


def test_sigint_also_stops_it_cleanly(tmp_path: Path) -> None:
    process = subprocess.Popen(
        [sys.executable, "-m", "plcnet", "emulate", str(CELL_FILE), "--bus", "virtual:sigint-test",
         "--quiet", "--record", str(tmp_path / "emulate.mcap")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        _wait_started(process)
    finally:
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=20)
    assert process.returncode == 0, stderr
    assert "stopped at" in stderr and "Traceback" not in stderr
    assert "CV1: " in stderr and "CV2: " in stderr
    assert "not properly shut down" not in stderr  # every bus was closed


def _wait_started(process: subprocess.Popen[str]) -> None:
    """Block until the emulator says it runs (its first line on stderr)."""
    assert process.stderr is not None
    line = process.stderr.readline()
    assert line.startswith("plcnet emulate: running"), line


def test_a_simulated_run_ends_after_its_duration(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert main(["emulate", str(CELL_FILE), "--bus", "virtual:cli-sim", "--clock", "sim",
                 "--duration", "2", "--record", str(tmp_path / "emulate.mcap")]) == 0
    stderr = capsys.readouterr().err
    assert "stopped at t=2.000s" in stderr
    assert re.search(r"CV1: 41 sent", stderr)  # 2 s / 50 ms status cycle, plus the one at t=0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--only", "CV1,X"], "unknown machine 'X'"),
        (["--only", ","], "names no machine"),
        (["--bus", "nonsense:x"], "unknown interface 'nonsense'"),
        (["--clock", "sim"], "needs --duration"),
        (["--duration", "-1"], "must be a number of seconds, 0 or more"),
    ],
)
def test_bad_input_exits_2_with_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["emulate", str(CELL_FILE), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_a_missing_cell_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", str(tmp_path / "nope.yaml"), "--clock", "sim", "--duration", "1"]) == 2
    assert "no such file" in capsys.readouterr().err
