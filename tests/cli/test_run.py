"""`plcnet run` from the command line: a recorded run whose every frame decodes with the DBC."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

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
