"""Frames between two processes over python-can-remote arrive intact, in order, E2E-checked."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROBOT_CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
COUNT = 60

RECEIVER = """
import json, sys, time
from plcnet.cell import load_cell
from plcnet.fieldbus import BusPort, Frame, cell_database
spec, cell, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
with BusPort.open(cell_database(load_cell(cell)), "SYS", spec) as port:
    print("ready", flush=True)
    got, deadline = [], time.monotonic() + 30
    while len(got) < count and time.monotonic() < deadline:
        for item in port.receive():
            if isinstance(item, Frame):
                got.append([item.name, item.signals, item.counter, item.message.data.hex()])
            else:
                got.append(["rejected", item.reason, item.detail, item.message.data.hex()])
        time.sleep(0.001)
    print(json.dumps(got), flush=True)
"""

SENDER = """
import json, sys
from plcnet.cell import load_cell
from plcnet.fieldbus import BusPort, cell_database
spec, cell, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
sent = []
with BusPort.open(cell_database(load_cell(cell)), "R", spec) as port:
    for i in range(count):
        if i % 3 == 0:
            name, signals = "R_Report", {"GlobalId": 1 + i % 63, "State": "enabled", "Sequence": i, "Part": 2}
        elif i % 3 == 1:
            name, signals = "R_Heartbeat", {
                "State": "run", "Lateness": i / 10, "Overruns": i, "Reports": i, "Fires": 2 * i,
                "Starts": i % 16, "Fresh": i % 2}
        else:
            name, signals = "R_Fault", {"Node": 3, "Code": "interlock", "Detail": 1000 + i}
        msg = port.send(name, signals)
        sent.append([name, signals, msg.data.hex()])
print(json.dumps(sent), flush=True)
"""


def test_frames_cross_processes_over_python_can_remote(remote_bus: str):
    args = [remote_bus, str(ROBOT_CELL), str(COUNT)]
    receiver = subprocess.Popen(
        [sys.executable, "-c", RECEIVER, *args], stdout=subprocess.PIPE, text=True
    )
    try:
        assert receiver.stdout is not None
        assert receiver.stdout.readline().strip() == "ready"
        sender = subprocess.run(
            [sys.executable, "-c", SENDER, *args], capture_output=True, text=True, timeout=60, check=True
        )
        out, _ = receiver.communicate(timeout=60)
    finally:
        if receiver.poll() is None:
            receiver.kill()
            receiver.wait()
    sent = json.loads(sender.stdout)
    got = json.loads(out)
    assert len(got) == COUNT == len(sent)
    for index, (expected, received) in enumerate(zip(sent, got, strict=True)):
        name, signals, data = expected
        got_name, got_signals, counter, got_data = received
        assert got_name == name, received  # not "rejected", and in the order sent
        assert got_data == data
        assert counter == index // 3 % 16  # each message has its own counter
        assert got_signals == {key: pytest.approx(value) for key, value in signals.items()}
