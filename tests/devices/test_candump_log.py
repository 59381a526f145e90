"""The devices' traffic, logged in candump format, decodes completely with the cell's DBC file."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import can
from devicerig import PAPER_SEQUENCE, Rig

REPO = Path(__file__).resolve().parents[2]


def test_candump_log_of_a_workpiece_decodes_with_cantools(rig: Rig, tmp_path: Path) -> None:
    log = tmp_path / "cell.log"
    monitor = can.Bus(interface="virtual", channel=rig.channel)
    writer = can.io.CanutilsLogWriter(log, channel="vcan0")
    logged = 0

    def record() -> None:
        nonlocal logged
        while (msg := monitor.recv(0)) is not None:
            writer.on_message_received(msg)
            logged += 1

    task = rig.scheduler.every(0.001, record, "recorder")
    try:
        results = rig.run_sequence(PAPER_SEQUENCE)
        rig.driver.settle(0.1)
    finally:
        task.cancel()
        record()
        writer.stop()
        monitor.shutdown()
    assert all(s["State"] == "done" for s in results)
    lines = log.read_text().splitlines()
    assert len(lines) == logged > 500

    decoded = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(REPO / "dbc" / "robot_cell.dbc")],
        input="\n".join(lines) + "\n", capture_output=True, text=True, check=True, timeout=60,
    ).stdout
    headers = [line for line in decoded.splitlines() if line.startswith("(")]
    assert len(headers) == len(lines)
    names = [re.search(r" :: (\w+)\(\w+: ", line) for line in headers]
    undecoded = [h for h, n in zip(headers, names, strict=True) if n is None]
    assert undecoded == []
    seen = {n.group(1) for n in names if n is not None}
    assert seen == {f"{m}_{msg}" for m in rig.cell.machine_names for msg in ("Command", "Status")}
    assert "State: done" in decoded and "Code: carry_out" in decoded and "Position: S41" in decoded
