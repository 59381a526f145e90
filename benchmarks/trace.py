"""Benchmark: recording and reading back CAN frames with plcnet's MCAP trace, against python-can's BLF.

Run: `python benchmarks/trace.py [--frames N] [--repeat R]`. On the same N frames (11-bit ids,
8 data bytes, three sender nodes, timestamps 100 µs apart), in one process, best of R runs:

- record: `Recorder.record_frame` frames/s (zstd chunks, background flush every 0.5 s with fsync,
  the configuration a run uses) against `can.BLFWriter`; target >= 18,000 frames/s (twice a
  saturated 1 Mbit/s bus); also frames/s when every frame is recorded with its decoded signals
  (two messages per frame, what the runtime writes);
- read: `TraceReader.messages()` messages/s (log-time order, JSON decoded), and `frames()` as
  python-can messages, against `can.BLFReader`; target >= 100,000 messages/s (replay).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import can

from plcnet.trace import Recorder, TraceReader

NODES = ("system", "R", "MC")
RECORD_TARGET = 18_000
READ_TARGET = 100_000


def make_frames(count: int) -> list[can.Message]:
    return [
        can.Message(
            timestamp=1_700_000_000.0 + i * 1e-4,
            arbitration_id=0x100 + i % 48,
            is_extended_id=False,
            data=(i & 0xFFFFFFFFFFFFFFFF).to_bytes(8, "little"),
            channel="vcan0",
            is_rx=i % 3 != 0,
        )
        for i in range(count)
    ]


def best_rate(count: int, repeat: int, work: Callable[[], object]) -> float:
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - start)
    return count / best


def _row(label: str, rate: float, baseline: float | None = None, target: float | None = None) -> None:
    line = f"  {label:<26} {rate:>10,.0f}"
    if baseline is not None:
        line += f"   {rate / baseline:5.2f}x BLF"
    if target is not None:
        line += f"   {rate / target:5.2f}x target"
    print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    frames = make_frames(args.frames)
    n = len(frames)
    with tempfile.TemporaryDirectory() as folder:
        mcap_path, blf_path, mixed_path = (
            Path(folder, "f.mcap"),
            Path(folder, "f.blf"),
            Path(folder, "m.mcap"),
        )

        def record_mcap() -> None:
            with Recorder(mcap_path) as recorder:
                for i, frame in enumerate(frames):
                    recorder.record_frame(frame, NODES[i % 3])

        def record_mixed() -> None:
            with Recorder(mixed_path) as recorder:
                for i, frame in enumerate(frames):
                    recorder.record_frame(frame, NODES[i % 3])
                    recorder.record_decoded(
                        "Status",
                        {"state": i % 7, "alive": i % 16, "crc": i % 256},
                        frame_id=frame.arbitration_id,
                        node=NODES[i % 3],
                        log_time=frame.timestamp,
                    )

        def record_blf() -> None:
            with can.BLFWriter(blf_path) as writer:
                for frame in frames:
                    writer.on_message_received(frame)

        def read_mcap() -> None:
            for _ in TraceReader(mcap_path).messages():
                pass

        def read_mcap_frames() -> None:
            for _ in TraceReader(mcap_path).frames():
                pass

        def read_blf() -> None:
            for _ in can.BLFReader(blf_path):
                pass

        def read_mixed() -> None:
            for _ in TraceReader(mixed_path).messages():
                pass

        rec = best_rate(n, args.repeat, record_mcap)
        blf = best_rate(n, args.repeat, record_blf)
        mixed = best_rate(n, args.repeat, record_mixed)
        read = best_rate(n, args.repeat, read_mcap)
        read_frames = best_rate(n, args.repeat, read_mcap_frames)
        read_blf_rate = best_rate(n, args.repeat, read_blf)
        read_mixed_rate = best_rate(2 * n, args.repeat, read_mixed)
        assert sum(1 for _ in TraceReader(mcap_path).frames()) == n
        assert sum(1 for _ in can.BLFReader(blf_path)) == n
        sizes = {p.name: p.stat().st_size for p in (mcap_path, blf_path, mixed_path)}

    print(f"{n} frames, best of {args.repeat}")
    print("record (frames/s)")
    _row("plcnet MCAP", rec, blf, RECORD_TARGET)
    _row("python-can BLF", blf)
    _row("MCAP frames + decoded", mixed, blf, RECORD_TARGET)
    print("read back (messages/s)")
    _row("plcnet MCAP, JSON", read, read_blf_rate, READ_TARGET)
    _row("plcnet MCAP, can.Message", read_frames, read_blf_rate)
    _row("MCAP frames + decoded", read_mixed_rate, read_blf_rate, READ_TARGET)
    _row("python-can BLF", read_blf_rate)
    mcap_kb, blf_kb, mixed_kb = (sizes[name] / 1024 for name in ("f.mcap", "f.blf", "m.mcap"))
    print(f"file size: MCAP {mcap_kb:,.0f} KiB, BLF {blf_kb:,.0f} KiB, MCAP with decoded {mixed_kb:,.0f} KiB")


if __name__ == "__main__":
    main()
