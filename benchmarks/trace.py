"""Benchmark: plcnet's MCAP recordings (protobuf batches) against python-can's BLF, and `plcnet trace`.

Run: `python benchmarks/trace.py [--frames N] [--repeat R] [--summary-frames N1,N2]`. In one
process, best of R runs, on the same N frames (11-bit ids, 8 data bytes, three sender nodes,
timestamps 100 µs apart), figures per 100k frames:

- size: the recording of the frames alone against the BLF file (target: at most 1.5× BLF); the
  other binary topics in proportion (100k records of each alone: decoded signals, gate changes,
  input images), each against the same in JSON (`encoding="json"`, the format of old recordings);
- the same on real traffic: the frames of a simulated run of the paper's cell (`--workpieces W`,
  cells/robot_cell.yaml), recorded alone and to BLF, in bytes;
- record: `Recorder.record_frame` frames/s (zstd chunks, background flush every 0.5 s with fsync,
  what a run uses) against `can.BLFWriter`, and against the recorder target (twice a saturated
  1 Mbit/s bus, 18,000 frames/s); with decoded signals too (two records per frame);
- read: `TraceReader.frames()` (python-can messages) against `can.BLFReader` (target: at least
  1×), `records()` and `messages()` (JSON, what tools outside plcnet read);
- summary: on a recording with a run's mix of topics, at two lengths, in a fresh process each (as
  `plcnet trace` runs; the benchmark's own heap would slow the collector): `summarise()` (what
  `plcnet trace FILE` prints) in records/s, best of R (target: 200,000 records/s), the whole
  `plcnet trace --json` command, start-up included, and its peak RSS (flat: the longer
  recording's peak about the shorter one's); the shorter recording in JSON, as recordings were
  before, is the baseline.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import can

from plcnet.cli import main as cli
from plcnet.trace import Recorder, TraceReader
from plcnet.trace.summary import summarise

CELL = Path(__file__).resolve().parents[1] / "cells" / "robot_cell.yaml"
NODES = ("system", "R", "MC")
PER = 100_000  # sizes and rates are given per 100k frames or records
SIZE_TARGET = 1.5  # at most this many times BLF's bytes
RECORD_TARGET = 18_000  # frames/s: twice a saturated 1 Mbit/s bus
SUMMARY_TARGET = 200_000  # records/s
START = 1_700_000_000.0
# In a fresh process: the whole `plcnet trace --json` once, the peak RSS after it (VmHWM, kB: not
# inherited from the benchmark's own process, as ru_maxrss is), then the best of R `summarise()`.
_COMMAND = """
import contextlib, io, sys, time
from plcnet.cli import main
from plcnet.trace import TraceReader
from plcnet.trace.summary import summarise
start = time.perf_counter()
with contextlib.redirect_stdout(io.StringIO()):
    code = main(["trace", sys.argv[1], "--json"])
whole = time.perf_counter() - start
peak = next(line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM:"))
best = float("inf")
for _ in range(int(sys.argv[2])):
    start = time.perf_counter()
    summarise(TraceReader(sys.argv[1]))
    best = min(best, time.perf_counter() - start)
print(code, whole, peak, best)
"""
_IDLE = """
import plcnet.cli, plcnet.trace.summary, plcnet.trace.reader
print(next(line.split()[1] for line in open("/proc/self/status") if line.startswith("VmHWM:")))
"""


def make_frames(count: int) -> list[can.Message]:
    return [
        can.Message(
            timestamp=START + i * 1e-4,
            arbitration_id=0x100 + i % 48,
            is_extended_id=False,
            data=(i & 0xFFFFFFFFFFFFFFFF).to_bytes(8, "little"),
            channel="vcan0",
            is_rx=i % 3 != 0,
        )
        for i in range(count)
    ]


def best_time(repeat: int, work: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - start)
    return best


def _status(i: int) -> dict[str, int]:
    return {"State": i % 7, "Alive": i % 16, "CRC": (i * 37) % 256}


def write_frames(path: Path, frames: list[can.Message], decoded: bool = False, **options: object) -> None:
    with Recorder(path, **options) as recorder:  # type: ignore[arg-type]
        for i, frame in enumerate(frames):
            recorder.record_frame(frame, NODES[i % 3])
            if decoded:
                recorder.record_decoded(
                    "R_Status", _status(i), frame_id=frame.arbitration_id, node=NODES[i % 3],
                    log_time=frame.timestamp,
                )


def write_topic(path: Path, topic: str, frames: list[can.Message], **options: object) -> None:
    """`len(frames)` records of one binary topic other than the frames."""
    with Recorder(path, **options) as recorder:  # type: ignore[arg-type]
        for i, frame in enumerate(frames):
            stamp = frame.timestamp
            if topic == "decoded":
                recorder.record_decoded("R_Status", _status(i), frame_id=frame.arbitration_id,
                                        node=NODES[i % 3], log_time=stamp)
            elif topic == "gates":
                recorder.record_gate(NODES[i % 3], f"{NODES[(i + 1) % 3]}.done", i % 2, log_time=stamp)
            else:  # an input image: the frames one scan read (1 to 3)
                recorder.record_inputs(NODES[i % 3], frames[i:i + 1 + i % 3], log_time=stamp)


def write_run_like(path: Path, frames: list[can.Message], **options: object) -> int:
    """A recording with a run's mix (as the paper's cell records it, per frame): the frame and its
    decoded signals, an input image every other frame, a gate change every fourth, a firing every
    twentieth, a device state every twentieth, now and then a workpiece, an event and scan
    statistics. Returns how many records it holds."""
    count = 0
    with Recorder(path, **options) as recorder:  # type: ignore[arg-type]
        for i, frame in enumerate(frames):
            node = NODES[i % 3]
            stamp = frame.timestamp
            recorder.record_frame(frame, node)
            recorder.record_decoded("R_Status", _status(i), frame_id=frame.arbitration_id, node=node,
                                    log_time=stamp)
            count += 2
            if i % 2 == 0:
                recorder.record_inputs(node, frames[i:i + 1 + i % 3], log_time=stamp)
                count += 1
            if i % 4 == 0:
                recorder.record_gate(node, f"{NODES[(i + 1) % 3]}.done", i % 2, log_time=stamp)
                count += 1
            if i % 20 == 0:
                recorder.record_firing(node, f"t{i % 9}", [f"p{i % 5}", "idle"], global_id="G1" if i % 60 == 0
                                       else None, scan=i, log_time=stamp)
                recorder.record_device_state(node, {"state": "busy", "position": i % 11}, log_time=stamp)
                count += 2
            if i % 500 == 0:
                recorder.record_workpiece(i // 500, f"S{i % 4 + 1}1", log_time=stamp)
                recorder.record_event("info", node, "a note", log_time=stamp)
                count += 2
            if i % 5000 == 0:
                recorder.record_scan_stats(node, cycle_s=0.01, scans=i, lateness_p50_s=1e-4,
                                           lateness_p99_s=5e-4, lateness_max_s=1e-3, overruns=0,
                                           log_time=stamp)
                count += 1
    return count


def _child(code: str, *args: str) -> list[str]:
    done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, check=True)
    return done.stdout.split()


def _ratio(value: float, baseline: float) -> str:
    return f"{value / baseline:6.2f}x"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=PER)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--workpieces", type=int, default=10, help="of the paper's cell's run")
    parser.add_argument("--summary-frames", default="100000,400000",
                        help="two lengths (frames) of the run-like recording the summary reads")
    args = parser.parse_args()
    frames = make_frames(args.frames)
    n = len(frames)
    scale = PER / n
    lengths = [int(text) for text in args.summary_frames.split(",")]
    with tempfile.TemporaryDirectory() as folder:
        def at(name: str) -> Path:
            return Path(folder, name)

        blf, mcap, mixed, json_mcap = at("f.blf"), at("f.mcap"), at("m.mcap"), at("j.mcap")

        def record_blf() -> None:
            with can.BLFWriter(blf) as writer:
                for frame in frames:
                    writer.on_message_received(frame)

        def read_blf() -> None:
            for _ in can.BLFReader(blf):
                pass

        def read_frames() -> None:
            for _ in TraceReader(mcap).frames():
                pass

        def read_records() -> None:
            for _ in TraceReader(mcap).records():
                pass

        def read_messages() -> None:
            for _ in TraceReader(mcap).messages():
                pass

        t_rec_blf = best_time(args.repeat, record_blf)
        t_rec = best_time(args.repeat, lambda: write_frames(mcap, frames))
        t_rec_json = best_time(args.repeat, lambda: write_frames(json_mcap, frames, encoding="json"))
        t_rec_mixed = best_time(args.repeat, lambda: write_frames(mixed, frames, decoded=True))
        t_read_blf = best_time(args.repeat, read_blf)
        t_read = best_time(args.repeat, read_frames)
        t_records = best_time(args.repeat, read_records)
        t_messages = best_time(args.repeat, read_messages)
        assert sum(1 for _ in TraceReader(mcap).frames()) == n == sum(1 for _ in can.BLFReader(blf))
        sizes = {"blf": blf.stat().st_size, "frames": mcap.stat().st_size,
                 "frames json": json_mcap.stat().st_size, "with decoded": mixed.stat().st_size}
        for topic in ("decoded", "gates", "inputs"):
            write_topic(at(f"{topic}.mcap"), topic, frames)
            write_topic(at(f"{topic}.json.mcap"), topic, frames, encoding="json")
            sizes[topic] = at(f"{topic}.mcap").stat().st_size
            sizes[f"{topic} json"] = at(f"{topic}.json.mcap").stat().st_size

        run_path, run_frames_path, run_blf = at("cell.mcap"), at("cell-frames.mcap"), at("cell.blf")
        command = ["run", str(CELL), "--clock", "sim", "--workpieces", str(args.workpieces), "--quiet",
                   "--record", str(run_path)]
        with contextlib.redirect_stdout(io.StringIO()):
            assert cli(command) == 0
        cell_frames = list(TraceReader(run_path).frames())
        write_frames(run_frames_path, cell_frames)
        with can.BLFWriter(run_blf) as writer:
            for frame in cell_frames:
                writer.on_message_received(frame)
        cell_sizes = (len(cell_frames), run_frames_path.stat().st_size, run_blf.stat().st_size)

        summaries = []
        idle_kb = int(_child(_IDLE)[0])
        for length in lengths:
            path = at(f"run{length}.mcap")
            records = write_run_like(path, make_frames(length))
            code, whole_s, rss_kb, seconds = _child(_COMMAND, str(path), str(args.repeat))
            assert code == "0", f"plcnet trace exited {code}"
            size = path.stat().st_size
            summaries.append((length, records, size, float(seconds), float(whole_s), int(rss_kb)))
        assert summarise(TraceReader(at(f"run{lengths[0]}.mcap"))).messages == summaries[0][1]
        json_path = at("run-json.mcap")  # the baseline: the same recording all in JSON, as before
        json_records = write_run_like(json_path, make_frames(lengths[0]), encoding="json")
        json_seconds = float(_child(_COMMAND, str(json_path), str(args.repeat))[3])

    print(f"{n:,} frames, best of {args.repeat}; sizes per {PER:,} frames (or records)")
    print("size (KiB)                        plcnet    vs BLF   vs JSON")

    def size_row(label: str, key: str) -> None:
        kib = sizes[key] * scale / 1024
        json_kib = sizes[f"{key} json"] * scale / 1024 if f"{key} json" in sizes else None
        line = f"  {label:<30} {kib:8,.0f}   {_ratio(sizes[key], sizes['blf'])}"
        if json_kib is not None:
            line += f"   {_ratio(sizes[key], sizes[f'{key} json'])}"
        print(line)

    print(f"  {'python-can BLF, frames':<30} {sizes['blf'] * scale / 1024:8,.0f}")
    size_row("frames", "frames")
    print(f"    target <= {SIZE_TARGET}x BLF: at {sizes['frames'] / sizes['blf'] / SIZE_TARGET:.2f} of it")
    size_row("frames + decoded signals", "with decoded")
    size_row("decoded signals alone", "decoded")
    size_row("gate changes alone", "gates")
    size_row("input images (1-3 frames)", "inputs")
    count, ours, theirs = cell_sizes
    print(f"  the paper's cell, {args.workpieces} workpieces: {count:,} frames, MCAP {ours / 1024:,.0f} KiB, "
          f"BLF {theirs / 1024:,.0f} KiB: {_ratio(ours, theirs)} BLF")

    def rate_row(label: str, seconds: float, blf_seconds: float, note: str = "") -> None:
        print(f"  {label:<30} {n / seconds:10,.0f}   {_ratio(blf_seconds, seconds)}{note}")

    print("record (frames/s)                     rate    vs BLF")
    print(f"  {'python-can BLF':<30} {n / t_rec_blf:10,.0f}")
    rate_row("plcnet MCAP", t_rec, t_rec_blf, f"   {n / t_rec / RECORD_TARGET:.2f}x target")
    rate_row("plcnet MCAP, all JSON", t_rec_json, t_rec_blf)
    rate_row("plcnet MCAP, frames + decoded", t_rec_mixed, t_rec_blf)
    print("read back (frames/s)                  rate    vs BLF")
    print(f"  {'python-can BLFReader':<30} {n / t_read_blf:10,.0f}")
    rate_row("frames() as can.Message", t_read, t_read_blf, "   target >= 1x")
    rate_row("records()", t_records, t_read_blf)
    rate_row("messages() as JSON", t_messages, t_read_blf)
    print(f"summary of a run-like recording (target {SUMMARY_TARGET:,} records/s), "
          f"idle process {idle_kb:,} kB")
    for length, records, size, seconds, whole_s, rss_kb in summaries:
        print(f"  {length:>9,} frames {records:>10,} records {size / 2**20:6.1f} MiB: summarise "
              f"{records / seconds:9,.0f}/s ({records / seconds / SUMMARY_TARGET:.2f}x target), "
              f"plcnet trace {records / whole_s:9,.0f}/s, peak RSS {rss_kb:,} kB")
    json_rate = json_records / json_seconds
    print(f"  {lengths[0]:>9,} frames, all JSON: summarise {json_rate:9,.0f}/s; "
          f"binary {summaries[0][1] / summaries[0][3] / json_rate:.2f}x that")
    short, long = summaries[0], summaries[-1]
    short_rss, long_rss = short[-1], long[-1]
    print(f"  peak RSS at {long[0] / short[0]:.0f}x the length: {long_rss / short_rss:.2f}x "
          f"(above the idle process's: {(long_rss - idle_kb) / max(1, short_rss - idle_kb):.2f}x)")


if __name__ == "__main__":
    main()
