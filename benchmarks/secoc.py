"""Benchmark: what authenticating every frame (plcnet.fieldbus.secoc) costs the bus and the CPU.

Run: `python benchmarks/secoc.py [--workpieces N] [--frames N]`.

1. The paper's cell (cells/robot_cell.yaml) on the simulated clock and timed wire (plcnet-sim, at
   the cell's bit rate), N workpieces, three ways in one process: unauthenticated classic CAN
   (the baseline), secured CAN FD at the nominal rate throughout, and secured CAN FD with the
   data phase switched to the data bit rate the cell file gives (BRS): the same cell with
   `bus: {data_bitrate: 2000000}` unless `--cell` names one that has its own. For each: frames,
   bus load (wire busy time over the run
   time), every frame's latency from being queued to its last bit (median, p99, max), the Fire
   frames' latency on their own (how fast the coordinator's decision reaches the participants),
   the run's simulated time for the N workpieces, and the ratios against the baseline. The
   firing sequences are checked equal (authentication must not change what the cell does).
2. The CPU cost per frame: encoding and decoding N frames of a Fire and a device Status through an
   Endpoint, unsecured and secured (CMAC-AES-128 from `cryptography`), in microseconds per frame,
   with the secured/unsecured ratio.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from plcnet.cell import load_cell
from plcnet.cell.model import Cell
from plcnet.fieldbus import Endpoint, Frame, cell_database
from plcnet.fieldbus.secoc import Authenticator
from plcnet.fieldbus.simbus import WireFrame
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_cell

CELL = Path(__file__).resolve().parents[1] / "cells" / "robot_cell.yaml"
KEY = bytes(range(16))
DATA_BITRATE = 2_000_000  # the data phase of the FD row, where the cell file gives none


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def fd_cell(path: Path, folder: Path) -> Cell:
    """The cell with a CAN FD data phase: as its file says, or the file with
    `bus: {bitrate: B, data_bitrate: 2000000}` added (its library where the file's is)."""
    cell = load_cell(path)
    if cell.bus.data_bitrate is not None:
        return cell
    if "\nbus:" in "\n" + path.read_text(encoding="utf-8"):
        raise SystemExit(f"{path}: give its bus a data_bitrate for the FD row")
    library = (path.parent / cell.library).resolve()
    text = path.read_text(encoding="utf-8").replace(
        "\nmachines:", f"\nbus: {{bitrate: {cell.bus.bitrate}, data_bitrate: {DATA_BITRATE}}}\n"
        f"library: {library}\nmachines:", 1)
    copy = folder / path.name
    copy.write_text(text, encoding="utf-8")
    return load_cell(copy)


def bus_run(cell: Cell, workpieces: int, key: bytes | None) -> dict:
    """The cell secured with `key` (or not) on its simulated wire; the wire's data phase and the
    nodes' bit rate switch are the cell file's (`bus: {data_bitrate}`)."""
    plan = plan_for_cell(cell)
    latencies: list[float] = []
    fires: list[float] = []
    fire_ids = {m.frame_id for m in cell_database(plan.cell).messages if m.name.endswith("_Fire")}

    def arrived(frame: WireFrame) -> None:
        latency = frame.timestamp - frame.queued_at
        latencies.append(latency)
        if frame.arbitration_id in fire_ids:
            fires.append(latency)

    with CellRun(plan, bus=None, clock="sim", key=key, keep_frames=False) as run:
        wire = run.sim_wire
        assert wire is not None and wire.data_bitrate == cell.bus.data_bitrate
        wire.on_arrival.append(arrived)
        started = time.perf_counter()
        run.run(workpieces=workpieces, until=workpieces * 60.0)
        wall = time.perf_counter() - started
        run.hold_and_stop()
        stats = wire.stats
        sim = run.scheduler.now()
        sequence = [(f.node, f.transition, f.gid) for f in run.log.firings]
        out = run.workpieces_out
    return {
        "frames": stats.frames, "load": stats.busy_s / sim, "sim_s": sim, "wall_s": wall, "out": out,
        "p50": statistics.median(latencies), "p99": _percentile(latencies, 0.99), "max": max(latencies),
        "fire_p50": statistics.median(fires), "fire_max": max(fires), "sequence": sequence,
    }


def cpu_per_frame(frames: int) -> list[tuple[str, float, float]]:
    database = cell_database(load_cell(CELL))
    rows = []
    for name, sender, signals in (("SYS_Fire", "SYS", {"GlobalId": 2, "Sequence": 1}),
                                  ("R_Status", "R_DEV", {"State": "busy", "Seq": 3, "Moving": 1})):
        costs = []
        for secured in (False, True):
            tx, rx = Endpoint(database, sender), Endpoint(database, None, counter_gap=15)
            if secured:
                tx.secure(Authenticator(KEY))
                rx.secure(Authenticator(KEY))
            started = time.perf_counter()
            for _ in range(frames):
                msg = tx.encode(name, signals)
            encode = (time.perf_counter() - started) / frames
            sent = [tx.encode(name, signals) for _ in range(frames)]
            started = time.perf_counter()
            for msg in sent:
                assert isinstance(rx.decode(msg), Frame)
            decode = (time.perf_counter() - started) / frames
            costs.append((encode, decode))
        (pe, pd), (se, sd) = costs
        rows.append((name, pe * 1e6, pd * 1e6))
        rows.append((f"{name} secured", se * 1e6, sd * 1e6))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workpieces", type=int, default=10)
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--cell", type=Path, default=CELL, help="the cell file (default: the paper's)")
    args = parser.parse_args()
    nominal = load_cell(args.cell)
    # The nominal rows without a data phase, even where the cell file gives one.
    nominal = replace(nominal, bus=replace(nominal.bus, data_bitrate=None))
    with tempfile.TemporaryDirectory() as folder:
        fast = fd_cell(args.cell, Path(folder))
        data_bitrate = fast.bus.data_bitrate or 0
        print(f"{nominal.name}, {args.workpieces} workpieces, simulated wire at "
              f"{nominal.bus.bitrate // 1000} kbit/s, the FD row's data phase at {data_bitrate / 1e6:g} "
              f"Mbit/s (the cell file's bus: {{data_bitrate}})")
        runs = {
            "classic, unauthenticated": bus_run(nominal, args.workpieces, None),
            "secured CAN FD, nominal rate": bus_run(nominal, args.workpieces, KEY),
            f"secured CAN FD, BRS {data_bitrate / 1e6:g} Mbit/s": bus_run(fast, args.workpieces, KEY),
        }
    base = runs["classic, unauthenticated"]
    print(f"{'':34} {'frames':>7} {'load':>7} {'lat p50':>9} {'p99':>9} {'max':>9} {'Fire p50':>9} "
          f"{'Fire max':>9} {'sim s':>7}  ratios (load, p50, Fire p50, sim time)")
    for label, r in runs.items():
        print(f"{label:34} {r['frames']:7d} {r['load'] * 100:6.2f}% {r['p50'] * 1e3:7.3f}ms "
              f"{r['p99'] * 1e3:7.3f}ms {r['max'] * 1e3:7.3f}ms {r['fire_p50'] * 1e3:7.3f}ms "
              f"{r['fire_max'] * 1e3:7.3f}ms {r['sim_s']:7.2f}  {r['load'] / base['load']:.2f}x "
              f"{r['p50'] / base['p50']:.2f}x {r['fire_p50'] / base['fire_p50']:.2f}x "
              f"{r['sim_s'] / base['sim_s']:.3f}x")
        assert r["out"] >= args.workpieces
        assert r["sequence"] == base["sequence"], f"{label}: the firing sequence changed"
    print("firing sequences: equal in all three runs")
    print(f"\nCPU per frame, {args.frames} frames each (µs): encode, decode (with every check)")
    rows = cpu_per_frame(args.frames)
    for index, (name, encode, decode) in enumerate(rows):
        ratio = ""
        if index % 2:
            _, plain_encode, plain_decode = rows[index - 1]
            ratio = f"   {encode / plain_encode:.1f}x, {decode / plain_decode:.1f}x the unsecured"
        print(f"  {name:18} {encode:7.2f} {decode:7.2f}{ratio}")


if __name__ == "__main__":
    main()
