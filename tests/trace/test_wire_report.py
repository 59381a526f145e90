"""A timed wire's figures from a recording: per-identifier latency, load per window, arbitration.

Why: the figures that size a real bus (load at the cell's bitrate, how long a low-priority frame
waits, what a burst costs) come from the simulated wire's own record of each frame; they must
agree with the wire's totals and with a plain computation over the same frames.
"""

from __future__ import annotations

import json
import random
from itertools import accumulate
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from plcnet.cli import main
from plcnet.trace.codec import BINARY
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import NS_PER_S, WireTiming
from plcnet.trace.wire import wire_report

ROOT = Path(__file__).resolve().parents[2]
CELL = ROOT / "cells" / "robot_cell.yaml"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A recorded simulated run of the paper's cell on plcnet-sim at its 500 kbit/s."""
    path = tmp_path_factory.mktemp("wire") / "run.mcap"
    code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "2", "--quiet", "--record", str(path)])
    assert code == 0
    return path


def _record(end_ns: int, busy_ns: int, queued_ns: int, frame_id: int = 0x100, losses: int = 0) -> WireTiming:
    started = end_ns - busy_ns
    return WireTiming(end_ns, frame_id, False, None, queued_ns, started, busy_ns / NS_PER_S, losses, 0)


def test_load_is_the_wire_time_inside_each_window_split_at_its_edges() -> None:
    # 0.06 s busy in [0, 0.1), a frame across the edge: 0.02 s each side, nothing in [0.2, 0.3)
    records = [
        _record(60_000_000, 60_000_000, 0),
        _record(120_000_000, 40_000_000, 70_000_000),
        _record(310_000_000, 10_000_000, 300_000_000, frame_id=0x200, losses=3),
    ]
    report = wire_report(records)
    assert report is not None
    assert report.frames == 3 and report.losses == 3
    assert report.load_worst == pytest.approx(0.8)  # 0.06 + 0.02 in the first window
    # windows 0..3: 0.8, 0.2, 0.0, 0.1
    assert report.load_mean == pytest.approx((0.8 + 0.2 + 0.0 + 0.1) / 4)
    assert report.worst_window_s == 0.0
    assert report.by_id[False, 0x200].losses == 3
    assert report.by_id[False, 0x100].max_s == pytest.approx(0.06)


def test_generated_frames_match_a_plain_computation() -> None:
    rng = random.Random(5)
    records, t = [], 0
    for _ in range(2000):
        busy = rng.randrange(50_000, 300_000)
        start = t + rng.randrange(0, 400_000)
        queued = start - rng.randrange(0, 1_000_000)
        t = start + busy
        records.append(_record(t, busy, max(0, queued), frame_id=rng.choice((0x81, 0x202, 0x384))))
    report = wire_report(records, window_s=0.01)
    assert report is not None
    total_busy = sum(r.busy_s for r in records)
    first = records[0].started_ns
    windows = (records[-1].time_ns - 1) // 10_000_000 - first // 10_000_000 + 1
    assert report.load_mean * windows * 0.01 == pytest.approx(total_busy, rel=1e-6)
    for key, timing in report.by_id.items():
        mine = sorted(r.latency_ns for r in records if (r.extended, r.frame_id) == key)
        assert timing.frames == len(mine) and timing.max_s == mine[-1] / NS_PER_S
        assert mine[0] / NS_PER_S <= timing.p50_s <= timing.p99_s <= timing.max_s


def test_a_recording_without_wire_timing_has_no_report() -> None:
    assert wire_report([]) is None


def test_a_sim_recording_has_each_frames_wire_timing(recording: Path) -> None:
    path = recording
    reader = TraceReader(path)
    timings = list(reader.records(WireTiming))
    frames = list(reader.frames())
    assert 0 < len(frames) - len(timings) <= 10  # every frame but those still queued at the end
    report = wire_report(timings)
    assert report is not None and report.frames == len(timings)
    assert 0 < report.load_mean < report.load_worst < 1
    # at 500 kbit/s no frame is faster than its bits: 47 bits for an empty one
    assert min(t.p50_s for t in report.by_id.values()) >= 47 / 500_000
    assert report.losses > 0  # nodes that send together: the lower identifier goes first


def test_plcnet_trace_prints_the_wire_and_the_rounds(
    recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = recording
    capsys.readouterr()
    assert main(["trace", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    wire = summary["wire"]
    expected = wire_report(TraceReader(path).records(WireTiming))
    assert expected is not None
    assert wire["frames"] == expected.frames and wire["load_worst"] == expected.load_worst
    assert set(wire["latency"]) <= set(summary["frames_by_id"])
    fire = wire["latency"]["0x081"]  # SYS_Fire, the highest priority after the network's own
    heartbeat = wire["latency"]["0x705"]  # CV2's heartbeat, the lowest
    assert fire["max_s"] < heartbeat["max_s"] and heartbeat["losses"] > fire["losses"]
    rounds = summary["round_latency"]
    assert set(rounds) == set(summary["global_firings"])
    for gid, figures in rounds.items():
        assert 0 < figures["p50_s"] <= figures["max_s"], gid
        assert figures["firings"] >= summary["global_firings"][gid]  # every participant's part
    assert main(["trace", str(path)]) == 0
    text = capsys.readouterr().out
    assert "the simulated wire" in text and "SYS_Fire" in text and "last Report/Sync" in text


@settings(max_examples=100, deadline=None, derandomize=True)
@given(st.lists(st.tuples(
    st.lists(st.integers(0, 2**40), min_size=3, max_size=3).map(sorted), st.integers(0, 0x1FFFFFFF),
    st.booleans(), st.none() | st.sampled_from(["R", "MC"]), st.floats(0, 1), st.integers(0, 500),
    st.integers(0, 3),
), min_size=1, max_size=50))
def test_wire_timing_goes_through_its_binary_batch_unchanged(rows: list) -> None:
    records = [WireTiming(t[2], frame_id, ext, node, t[0], t[1], busy, losses, errors)
               for t, frame_id, ext, node, busy, losses, errors in rows]
    codec = BINARY[WireTiming]
    _log_time, data = codec.encode(records, list(range(len(records))))
    assert [record for _t, _s, record in codec.records(data)] == records


def test_a_standard_protobuf_decoder_reads_the_wire_timing(recording: Path) -> None:
    decoder = pytest.importorskip("mcap_protobuf.decoder", reason="pip install -e .[test]")
    path = recording
    theirs = []
    with open(path, "rb") as file:
        reader = make_reader(file, decoder_factories=[decoder.DecoderFactory()])
        for _schema, channel, _message, batch in reader.iter_decoded_messages(topics=["/can/wire"]):
            assert channel.message_encoding == "protobuf"
            times = list(accumulate(batch.time))
            rows = zip(times, batch.id, batch.waited, strict=True)
            theirs += [(t, frame_id, t - waited) for t, frame_id, waited in rows]
    ours = [(r.time_ns, r.frame_id, r.queued_ns) for r in TraceReader(path).records(WireTiming)]
    assert len(ours) > 500 and sorted(theirs) == sorted(ours)
