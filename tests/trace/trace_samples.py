"""A small recording with every topic, whose contents the tests know exactly; chunk layouts."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import can
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from plcnet.trace import Recorder

START = 1_700_000_000.0
NODES = ("system", "R", "MC")
# The paper's Table 2: fired transitions and the places marked after each firing.
TABLE2 = (
    ("1", ("1", "6")),
    ("2", ("2", "6", "7", "8")),
    ("3", ("3", "8")),
    ("1", ("1", "3", "6", "8")),
    ("4", ("1", "4", "6", "7", "8", "9")),
    ("5", ("1", "5", "6", "9")),
    ("2", ("2", "5", "6", "7", "8", "9")),
    ("6", ("2", "6", "7", "8")),
)


def sample_frames() -> list[can.Message]:
    """30 frames: 11-bit 8-byte from three nodes, a few extended and short ones, one remote."""
    frames = []
    for i in range(30):
        extended = i % 10 == 9
        size = 8 if i % 5 else 2
        frames.append(
            can.Message(
                timestamp=START + i * 0.01,
                arbitration_id=(0x18FF0000 + i) if extended else 0x100 + i % 3,
                is_extended_id=extended,
                data=bytes((i + k) % 256 for k in range(size)),
                channel="vcan0",
                is_rx=i % 3 != 0,
            )
        )
    frames.append(
        can.Message(
            timestamp=START + 0.305,
            arbitration_id=0x7FF,
            is_extended_id=False,
            is_remote_frame=True,
            channel="vcan0",
        )
    )
    return frames


def write_sample(path: Path, **recorder_options: object) -> list[can.Message]:
    frames = sample_frames()
    with Recorder(
        path,
        metadata={"cell": "paper-cell", "operator": "test"},
        attachments=[("cell.yaml", "application/yaml", b"machines: [R, MC]\n")],
        **recorder_options,
    ) as recorder:
        for i, frame in enumerate(frames):
            recorder.record_frame(frame, node=NODES[i % 3] if i < 30 else None)
        recorder.record_decoded(
            "RobotStatus", {"state": 2, "alive": 5}, frame_id=0x101, node="R", log_time=START + 0.011
        )
        recorder.record_rejected(
            can.Message(timestamp=START + 0.05, arbitration_id=0x555, is_extended_id=False, data=b"\x01"),
            node="MC",
            reason="unknown_id",
            detail="no DBC message with id 0x555",
        )
        for reason in ("bad_checksum", "bad_checksum"):
            recorder.record_rejected(
                frames[4],
                node="R",
                reason=reason,
                detail="CRC 0x12 != 0x34",
                sender="system",
                log_time=START + 0.06,
            )
        for step, (transition, marking) in enumerate(TABLE2):
            gid = "G1" if transition == "2" else None
            at = START + 0.02 * (step + 1)
            recorder.record_firing(
                "system", f"t{transition}", [f"p{p}" for p in marking], global_id=gid, log_time=at
            )
            if gid:
                recorder.record_firing("R", "r_load", ["r2"], global_id=gid, log_time=at)
        recorder.record_gate("system", "R.ready", 1, log_time=START + 0.015)
        recorder.record_scan_stats(
            "R",
            cycle_s=0.01,
            scans=10,
            lateness_p50_s=1e-4,
            lateness_p99_s=5e-4,
            lateness_max_s=9e-4,
            overruns=0,
            log_time=START + 0.1,
        )
        recorder.record_scan_stats(
            "R",
            cycle_s=0.01,
            scans=30,
            lateness_p50_s=2e-4,
            lateness_p99_s=8e-4,
            lateness_max_s=3e-3,
            overruns=2,
            log_time=START + 0.3,
        )
        recorder.record_device_state("MC", {"vice": "clamped", "spindle": False}, log_time=START + 0.12)
        recorder.record_workpiece("wp1", "S21", log_time=START + 0.1)
        recorder.record_workpiece("wp1", "S41", log_time=START + 0.2)
        recorder.record_workpiece(2, "S11", log_time=START + 0.25)
        recorder.record_event("fault", "MC", "vice did not clamp", code=7, log_time=START + 0.21)
        recorder.record_event("hold", None, "cell on hold: MC fault", log_time=START + 0.22)
        recorder.record_event("reset", "system", "operator reset", log_time=START + 0.26)
        recorder.record_inputs("R", frames[:2], log_time=START + 0.27)
    return frames


@dataclass(frozen=True)
class ChunkInfo:
    start: int
    end: int
    messages: int
    end_time_ns: int


def chunk_layout(path: Path) -> list[ChunkInfo]:
    """Each chunk's byte range, message count and last log time, as mcap's own reader sees them."""
    with open(path, "rb") as file:
        summary = make_reader(file).get_summary()
        assert summary is not None
        layout = []
        for index in summary.chunk_indexes:
            file.seek(index.chunk_start_offset + 1 + 8)
            chunk = Chunk.read(ReadDataStream(file))
            count = sum(isinstance(record, Message) for record in breakup_chunk(chunk))
            layout.append(
                ChunkInfo(
                    index.chunk_start_offset,
                    index.chunk_start_offset + index.chunk_length,
                    count,
                    index.message_end_time,
                )
            )
    return layout


def cut_inside_data(source: Path, target: Path) -> int:
    """Write `target`: `source` cut inside its middle chunk, as a writer killed there leaves it
    (half of the file would cut only the summary of a recording whose batches compress well).
    Returns the size of the cut file."""
    layout = chunk_layout(source)
    assert len(layout) >= 2, f"{source}: {len(layout)} chunk(s), too few to cut between"
    middle = layout[len(layout) // 2]
    size = (middle.start + middle.end) // 2
    target.write_bytes(source.read_bytes()[:size])
    return size
