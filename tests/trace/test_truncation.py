"""A recording whose writer dies keeps every complete chunk: SIGKILL mid-run, cut files; damage in a
complete chunk is an error, never taken for a cut."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import pytest
from trace_samples import START, chunk_layout

from plcnet.cli import main
from plcnet.trace import CorruptRecording, Recorder, TraceReader
from plcnet.trace.records import CanFrame, NetFiring, NetGate

# Records gate values 0, 1, 2, ... forever; after every 500 it flushes and prints how many.
WRITER = textwrap.dedent(
    """
    import sys
    from plcnet.trace import Recorder
    recorder = Recorder(sys.argv[1], flush_interval_s=float(sys.argv[2]), chunk_size=64 * 1024)
    limit = int(sys.argv[3])
    i = 0
    while True:
        if i < limit:
            recorder.record_gate("system", "s", i, log_time=1_700_000_000 + i * 1e-3)
            i += 1
            if i % 500 == 0:
                recorder.flush()
                print(i, flush=True)
        else:
            if i == limit:
                print("idle", flush=True)
                i += 1
            import time
            time.sleep(0.01)
    """
)


def _start_writer(path: Path, flush_interval_s: float, limit: int) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), str(flush_interval_s), str(limit)],
        stdout=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )


def _kill(process: subprocess.Popen[str]) -> None:
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=10)
    assert process.returncode == -signal.SIGKILL


def _values(path: Path) -> tuple[list[int], TraceReader]:
    reader = TraceReader(path)
    return [message.data["value"] for message in reader.messages()], reader


def test_sigkill_mid_run_keeps_every_flushed_message(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    process = _start_writer(path, flush_interval_s=60.0, limit=10**9)
    try:
        assert process.stdout is not None
        flushed = [int(process.stdout.readline()) for _ in range(4)]
    finally:
        _kill(process)
    values, reader = _values(path)
    assert len(values) >= flushed[-1] == 2000
    assert values == list(range(len(values)))  # a gap-free prefix: nothing from a complete chunk lost
    size = path.stat().st_size
    assert reader.truncation is not None and reader.truncation.cut_at == size
    assert reader.truncation.record_at <= size
    expected = f"{path}: cut at byte {size} after {len(values)} messages ("
    assert reader.truncation.line().startswith(expected)


def test_idle_recorder_flushes_on_its_own(tmp_path: Path) -> None:
    """300 messages, never a flush call, then an idle bus: the background flush writes them."""
    path = tmp_path / "idle.mcap"
    process = _start_writer(path, flush_interval_s=0.05, limit=300)
    try:
        assert process.stdout is not None
        assert process.stdout.readline().strip() == "idle"
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and len(_values(path)[0]) < 300:
            time.sleep(0.05)
    finally:
        _kill(process)
    values, _ = _values(path)
    assert values == list(range(300))


def _many_chunks(path: Path) -> None:
    with Recorder(path, chunk_size=4096, encoding="json") as recorder:  # a message per record
        for i in range(4000):
            recorder.record_gate("system", "s", i, log_time=START + i * 1e-3)


def test_cut_files_keep_their_complete_chunks(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    _many_chunks(full)
    data = full.read_bytes()
    layout = chunk_layout(full)
    assert len(layout) > 10
    first_ns = int(START * 1e9)
    for k in (1, len(layout) // 2, len(layout) - 1):
        for position in (layout[k].start, (layout[k].start + layout[k].end) // 2, layout[k].end - 1):
            cut = tmp_path / f"cut_{k}_{position}.mcap"
            cut.write_bytes(data[:position])
            values, reader = _values(cut)
            kept = sum(chunk.messages for chunk in layout[:k])
            assert values == list(range(kept))
            end_ns = layout[k - 1].end_time_ns
            last_s = (end_ns - first_ns) / 1e9
            assert reader.truncation is not None
            assert reader.truncation.line() == (
                f"{cut}: cut at byte {position} after {kept} messages (last complete chunk ends "
                f"at t={end_ns // 10**9}.{end_ns % 10**9:09d} s, {last_s:.6f} s into the file)"
            )
            assert reader.truncation.record_at == layout[k].start  # the chunk the cut went through


def test_cut_inside_the_first_chunk_or_header(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    _many_chunks(full)
    data = full.read_bytes()
    for position in (4, 8, 20, chunk_layout(full)[0].end - 1):
        cut = tmp_path / f"cut_{position}.mcap"
        cut.write_bytes(data[:position])
        values, reader = _values(cut)
        assert values == []
        assert reader.truncation is not None
        expected = f"{cut}: cut at byte {position} after 0 messages (no complete chunk)"
        assert reader.truncation.line() == expected


def _damage(data: bytearray, start: int, end: int) -> None:
    middle = (start + end) // 2
    data[middle : middle + 16] = bytes(16)


def test_a_damaged_chunk_is_an_error_after_the_chunks_before_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    full = tmp_path / "full.mcap"
    _many_chunks(full)
    layout = chunk_layout(full)
    k = len(layout) // 2
    data = bytearray(full.read_bytes())
    _damage(data, layout[k].start, layout[k].end)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    values: list[int] = []
    reader = TraceReader(damaged)
    with pytest.raises(CorruptRecording) as caught:
        values.extend(message.data["value"] for message in reader.messages())
    assert values == list(range(sum(chunk.messages for chunk in layout[:k])))
    assert reader.truncation is None and caught.value.offset == layout[k].start
    line = str(caught.value)
    assert line.startswith(f"{damaged}: corrupt record at byte {layout[k].start} (a chunk of log times ")
    assert main(["trace", str(damaged)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == f"plcnet trace: {line}\n"


@pytest.mark.parametrize("cut_chunks", [1, 3])
def test_damage_in_a_cut_file_is_still_damage(tmp_path: Path, cut_chunks: int) -> None:
    """A killed writer's file (no summary) with a damaged complete chunk: an error, not a cut, also
    when the damaged chunk is the last complete one (cut right after it, or inside the next)."""
    full = tmp_path / "full.mcap"
    _many_chunks(full)
    layout = chunk_layout(full)
    k = len(layout) // 2
    data = bytearray(full.read_bytes())
    _damage(data, layout[k].start, layout[k].end)
    for end in (layout[k].end, layout[k + cut_chunks].start + 100):
        cut = tmp_path / f"cut_{end}.mcap"
        cut.write_bytes(bytes(data[:end]))
        reader = TraceReader(cut)
        with pytest.raises(CorruptRecording, match=r"crc|decompression error"):  # where zeros fell
            for _ in reader.records():
                pass
        assert reader.truncation is None


@pytest.mark.parametrize("fsync", [True, False])
def test_flush_writes_a_readable_prefix_while_recording(tmp_path: Path, fsync: bool) -> None:
    path = tmp_path / "live.mcap"
    with Recorder(path, flush_interval_s=60.0, fsync=fsync) as recorder:
        for i in range(100):
            recorder.record_gate("c", "s", i, log_time=START + i)
        assert _values(path)[0] == []  # still in the open chunk
        recorder.flush()
        assert _values(path)[0] == list(range(100))
        recorder.record_gate("c", "s", 100, log_time=START + 100)
    values, reader = _values(path)
    assert values == list(range(101)) and reader.truncation is None


def test_a_cut_file_holds_every_topic_up_to_one_moment(tmp_path: Path) -> None:
    """Frames, gates and inputs wait in batches while firings go out one message each: whichever
    chunk a cut goes through, the complete ones hold the first records written and nothing after,
    every topic alike (a batch in progress is written before its chunk closes)."""
    full = tmp_path / "mixed.mcap"
    written: list[tuple[str, int]] = []  # (topic, number within it), in write order
    with Recorder(full, chunk_size=2048) as recorder:
        for i in range(1500):
            stamp = START + i * 1e-3
            recorder.record_frame(
                can.Message(timestamp=stamp, arbitration_id=0x100 + i % 7, is_extended_id=False,
                            data=i.to_bytes(4, "big")), node="R")
            written.append(("/can/frames", i))
            if i % 3 == 0:
                recorder.record_gate("system", "R.done", i, log_time=stamp)
                written.append(("/net/gates", i))
            if i % 5 == 0:
                recorder.record_firing("R", f"t{i}", ["p"], log_time=stamp)
                written.append(("/net/firings", i))
    layout = chunk_layout(full)
    assert len(layout) > 10
    data = full.read_bytes()
    for k in range(1, len(layout)):
        cut = tmp_path / f"cut_{k}.mcap"
        cut.write_bytes(data[: (layout[k].start + layout[k].end) // 2])
        reader = TraceReader(cut)
        found = []
        for record in reader.records(CanFrame, NetGate, NetFiring):
            if isinstance(record, CanFrame):
                found.append(("/can/frames", int.from_bytes(record.frame.data, "big")))
            elif isinstance(record, NetGate):
                found.append(("/net/gates", record.value))
            else:
                found.append(("/net/firings", int(record.transition[1:])))
        assert reader.truncation is not None and found, k
        assert sorted(found, key=written.index) == written[: len(found)], k  # a prefix, none missing


def test_an_abandoned_recording_is_a_cut_file_with_every_record_written(tmp_path: Path) -> None:
    """`Recorder.abandon()` (a writer whose run died before it finished): no summary, so a reader
    finds a cut file, yet every record written before it is in a complete chunk."""
    path = tmp_path / "abandoned.mcap"
    recorder = Recorder(path, flush_interval_s=60.0)
    for i in range(1500):
        recorder.record_gate("system", "s", i, log_time=START + i * 1e-3)
    recorder.abandon()
    recorder.abandon()  # once is enough
    with pytest.raises(ValueError, match="closed"):
        recorder.record_gate("system", "s", 0, log_time=START)
    values, reader = _values(path)
    assert values == list(range(1500))
    assert reader.truncation is not None and reader.truncation.cut_at == path.stat().st_size
