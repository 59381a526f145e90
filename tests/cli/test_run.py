"""`plcnet run` from the command line: a recorded run whose every frame decodes with the DBC."""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from plcnet.cli import main
from plcnet.trace.reader import TraceReader


def test_a_simulated_run_records_frames_that_cantools_decodes_completely(tmp_path: Path, capsys):
    recording = tmp_path / "run.mcap"
    code = main(["run", "cells/robot_cell.yaml", "--clock", "sim", "--workpieces", "2",
                 "--bus", "virtual:cli-run", "--record", str(recording)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "2 workpieces out" in out
    frames = list(TraceReader(recording).frames())
    assert len(frames) > 500
    log = tmp_path / "run.log"
    assert main(["trace", str(recording), "--export", str(log)]) == 0
    decoded = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", "dbc/robot_cell.dbc"],
        stdin=log.open(), capture_output=True, text=True, check=True,
    ).stdout.splitlines()
    assert len(decoded) == len(frames)
    undecoded = [line for line in decoded if "::" not in line]
    assert undecoded == []
    names = {line.split("::")[1].split("(")[0].strip() for line in decoded}
    # Every kind of frame a run puts on the bus is among them.
    for name in ("SYS_Fire", "CV1_Report", "R_Sync", "R_Command", "MC_Status", "CV2_Heartbeat"):
        assert name in names


def test_an_unknown_node_is_bad_input(capsys):
    assert main(["run", "cells/robot_cell.yaml", "--node", "R9", "--no-record"]) == 2
    assert "unknown node 'R9'" in capsys.readouterr().err


def test_a_missing_cell_file_is_bad_input(capsys):
    assert main(["run", "cells/nope.yaml", "--no-record"]) == 2
    assert "cells/nope.yaml" in capsys.readouterr().err


def test_a_simulated_hold_ends_the_run_with_exit_1(tmp_path: Path, capsys):
    """Nobody can reset a simulated cell, so its hold is the end of the run, on record."""
    cells = Path("cells").resolve()
    text = (cells / "robot_cell.yaml").read_text()
    text = text.replace("    timings: {move_s:", "    faults: {stall: [grip]}\n    timings: {move_s:", 1)
    cell = tmp_path / "stalling_cell.yaml"
    cell.write_text(text + f"library: {cells / 'library'}\n")
    recording = tmp_path / "stall.mcap"
    code = main(["run", str(cell), "--clock", "sim", "--bus", "virtual:cli-stall",
                 "--record", str(recording)])
    out = capsys.readouterr().out
    assert code == 1
    assert "HOLD: R fault stall" in out and "fault: R grip not done" in out
    kinds = [m.data["kind"] for m in TraceReader(recording).messages(["/cell/events"])]
    assert "fault" in kinds and "hold" in kinds


def test_a_net_file_is_not_a_cell(capsys):
    assert main(["run", "cells/paper/table1.yaml", "--no-record"]) == 2
    assert "this is a net file, not a cell file" in capsys.readouterr().err


def test_duration_counts_from_the_start_of_the_run_not_of_the_process(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """On the real clock building the nodes takes time (more on a loaded host): a node asked to run
    0.3 s runs 0.3 s, however long its build took."""
    from plcnet.cli import run as run_command

    built = run_command.build_run

    def slow_build(*args: object, **kwargs: object) -> object:
        made = built(*args, **kwargs)
        time.sleep(0.5)
        return made

    monkeypatch.setattr(run_command, "build_run", slow_build)
    cell = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
    assert main(["run", str(cell), "--node", "R", "--bus", "virtual:duration-test", "--duration", "0.3",
                 "--no-record", "--quiet", "--no-retain"]) == 0
    line = next(line for line in capsys.readouterr().out.splitlines() if " wall)" in line)
    wall = float(re.search(r"\((\d+\.\d+) s wall\)", line).group(1))  # type: ignore[union-attr]
    assert wall >= 0.29, line
