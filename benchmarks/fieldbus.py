"""Benchmark: the E2E codec against bare cantools, and python-can-remote between two processes.

Run: `python benchmarks/fieldbus.py [--seconds S] [--frames N]`. Prints frames per second of

- cantools: `Message.encode` (strict, as cantools defaults) then `Message.decode` of the same
  bytes, for every message of the paper's cell in turn (the baseline, no E2E, no can.Message);
- endpoint: `Endpoint.encode` (two cantools encodes, CRC-8, counter, a can.Message) then
  `Endpoint.decode` (id lookup, length, CRC and counter checks, cantools decode, choices to str),
  the same messages and values in the same process, with the ratio endpoint / cantools;
- remote: frames a sender process encodes and sends over python-can-remote, as delivered to a
  receiver (this process) through `BusPort.receive`, against the in-process virtual bus doing
  the same in this process (ratio remote / virtual).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from cantools.database.can import Database

from plcnet.cell import load_cell
from plcnet.fieldbus import BusPort, Endpoint, Frame, cell_database
from plcnet.testing.remote_bus import RemoteBusServer

ROBOT_CELL = Path(__file__).resolve().parents[1] / "cells" / "robot_cell.yaml"


def workload(database: Database) -> list[tuple[str, dict]]:
    """Every message of the cell with mid-range values (choices by name), E2E signals left out."""
    items = []
    for message in database.messages:
        signals: dict = {}
        for signal in message.signals:
            if signal.name in ("Counter", "CRC"):
                continue
            if signal.choices:
                signals[signal.name] = str(list(signal.choices.values())[-1])
            else:
                signals[signal.name] = signal.maximum // 2 if signal.scale == 1 else signal.maximum / 2
        items.append((message.name, signals))
    return items


def rate(step: Callable[[], int], seconds: float) -> float:
    """Frames per second of `step` (which handles some frames and returns how many)."""
    done, start = 0, time.perf_counter()
    deadline = start + seconds
    while time.perf_counter() < deadline:
        done += step()
    return done / (time.perf_counter() - start)


def bench_codec(database: Database, seconds: float) -> tuple[float, float]:
    items = workload(database)
    bare = [
        (database.get_message_by_name(name), {**signals, "Counter": 0, "CRC": 0}) for name, signals in items
    ]

    def cantools_step() -> int:
        for message, signals in bare:
            message.decode(message.encode(signals))
        return len(bare)

    sender, receiver = Endpoint(database), Endpoint(database)

    def endpoint_step() -> int:
        for name, signals in items:
            frame = receiver.decode(sender.encode(name, signals))
            assert isinstance(frame, Frame), frame
        return len(items)

    baseline = rate(cantools_step, seconds)
    ours = rate(endpoint_step, seconds)
    assert not receiver.rejected
    return baseline, ours


SENDER = """
import sys
from plcnet.cell import load_cell
from plcnet.fieldbus import BusPort, cell_database
spec, cell, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
with BusPort.open(cell_database(load_cell(cell)), "R", spec) as port:
    print("ready", flush=True)
    sys.stdin.readline()
    for i in range(count):
        port.send("R_Heartbeat", {"State": "run", "Lateness": (i % 1000) / 10, "Overruns": i % 256})
"""


def bench_remote(database: Database, frames: int) -> tuple[float, int]:
    """Delivered frames/s from a sender process to this one over python-can-remote, and losses."""
    with RemoteBusServer("bench") as spec, BusPort.open(database, "SYS", spec) as port:
        sender = subprocess.Popen(
            [sys.executable, "-c", SENDER, spec, str(ROBOT_CELL), str(frames)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        )
        assert sender.stdin is not None and sender.stdout is not None
        assert sender.stdout.readline().strip() == "ready"
        sender.stdin.write("go\n")
        sender.stdin.flush()
        received, first, last = 0, None, None
        deadline = time.monotonic() + 120
        while received < frames and time.monotonic() < deadline:
            msg = port.bus.recv(0.5)
            if msg is None:
                if sender.poll() is not None and port.bus.recv(1.0) is None:
                    break
                continue
            if isinstance(port.endpoint.decode(msg), Frame):
                received += 1
                last = time.perf_counter()
                first = first or last
        sender.wait(timeout=30)
        assert not port.endpoint.rejected, port.endpoint.rejected
    span = (last - first) if first and last and last > first else float("nan")
    return (received - 1) / span, frames - received


def bench_virtual(database: Database, frames: int) -> float:
    """The same sender/receiver work on the in-process virtual bus (one process, no thread)."""
    with (
        BusPort.open(database, "R", "virtual:bench") as sender,
        BusPort.open(database, "SYS", "virtual:bench") as receiver,
    ):
        start = time.perf_counter()
        received = 0
        for i in range(frames):
            sender.send("R_Heartbeat", {"State": "run", "Lateness": (i % 1000) / 10, "Overruns": i % 256})
            if i % 100 == 99:
                received += len(receiver.poll())
        received += len(receiver.poll())
        assert received == frames
        return frames / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="time per codec measurement")
    parser.add_argument("--frames", type=int, default=20000, help="frames sent for the bus measurements")
    args = parser.parse_args()
    database = cell_database(load_cell(ROBOT_CELL))
    print(f"cell {ROBOT_CELL.name}: {len(database.messages)} messages")

    baseline, ours = bench_codec(database, args.seconds)
    print(f"codec   cantools encode+decode          {baseline:10,.0f} frames/s")
    print(f"codec   endpoint encode+E2E+decode      {ours:10,.0f} frames/s   ratio {ours / baseline:.2f}")

    virtual = bench_virtual(database, args.frames)
    remote, lost = bench_remote(database, args.frames)
    print(f"bus     virtual, one process             {virtual:10,.0f} frames/s")
    print(
        f"bus     remote, two processes            {remote:10,.0f} frames/s   ratio {remote / virtual:.2f}"
        f"   lost {lost} of {args.frames}"
    )


if __name__ == "__main__":
    main()
