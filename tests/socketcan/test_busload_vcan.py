"""plcnet's bits on the wire against can-utils `canbusload` on the same frames, on vcan0.

Why: the simulated wire predicts the real bus's load from each frame's bits, stuff bits included;
the engineer checks that prediction with the tool of the trade. A recorded simulated run of the
paper's cell (plcnet-sim, 500 kbit/s) is exported with `plcnet trace --export`, played onto vcan0
with `canplayer` while `canbusload -e` (exact stuff bits) counts, and the totals must agree:
frames exactly, bits within 2 % (the same frame layout: SOF to CRC stuffed, 13 trailer bits).
"""

from __future__ import annotations

import re
import signal
import subprocess
import time
from pathlib import Path

import pytest

from plcnet.cli import main
from plcnet.fieldbus.bits import frame_bits
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import WireTiming
from plcnet.trace.wire import wire_report

ROOT = Path(__file__).resolve().parents[2]
CELL = ROOT / "cells" / "robot_cell.yaml"
BITRATE = 500_000
LINE = re.compile(rf"vcan0@{BITRATE}\s+(\d+)\s+(\d+)\s+(\d+)\s+\d+%")

pytestmark = pytest.mark.socketcan


def test_canbusload_counts_the_bits_plcnet_predicts(vcan_channel: str, can_utils, tmp_path: Path) -> None:
    recording, log = tmp_path / "run.mcap", tmp_path / "run.log"
    run = ["run", str(CELL), "--clock", "sim", "--workpieces", "1", "--quiet", "--record", str(recording)]
    code = main(run)
    assert code == 0
    assert main(["trace", str(recording), "--export", str(log)]) == 0
    reader = TraceReader(recording)
    frames = list(reader.frames())
    predicted = sum(frame_bits(m) for m in frames)
    wire = wire_report(reader.records(WireTiming))
    assert wire is not None
    # the wire's own busy time is those bits at the bitrate (less the frames still queued at the end)
    assert 0 <= predicted - wire.busy_s * BITRATE <= 10 * 135

    meter = subprocess.Popen([can_utils("canbusload"), "-e", f"{vcan_channel}@{BITRATE}"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(1.5)  # listening before the first frame
        # at the recording's own pace (its simulated seconds): a faster replay overflows the
        # meter's socket in the guest and frames are lost before they are counted
        subprocess.run([can_utils("canplayer"), "-I", str(log)], check=True, timeout=120)
        time.sleep(2.5)  # canbusload prints a line a second: the last one with frames, then quiet
    finally:
        meter.send_signal(signal.SIGINT)
        out, err = meter.communicate(timeout=30)
    rows = [tuple(int(g) for g in m.groups()) for m in LINE.finditer(out)]
    assert rows, (out[-500:], err[-500:])
    counted_frames = sum(r[0] for r in rows)
    counted_bits = sum(r[1] for r in rows)
    print(f"{len(frames)} frames: plcnet {predicted} bits, canbusload -e {counted_bits} bits "
          f"({counted_bits / predicted - 1:+.3%})")
    assert counted_frames == len(frames)
    assert abs(counted_bits - predicted) <= 0.02 * predicted
