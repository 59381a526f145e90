"""A recording opens in MCAP implementations other than plcnet's reader: pymcap-cli (small-mcap), and
mcap's own reader with the standard protobuf decoder (`mcap-protobuf-support`), as Foxglove reads it.

The binary topics are protobuf batches whose schema is a `FileDescriptorSet`: a standard decoder
builds their classes from the schema stored in the file alone and reads every record plcnet wrote.
pymcap-cli's `cat` decodes JSON and ROS only, so it reads a recording written all in JSON.

pymcap-cli and mcap-protobuf-support are in the `test` extra (`pip install -e .[test]`); the tests
skip only where they are absent.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections import defaultdict
from itertools import accumulate
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from trace_samples import sample_frames, write_sample

from plcnet.trace import TraceReader
from plcnet.trace.records import CanDecoded, CanFrame, ControlInputs, NetGate

PYMCAP = shutil.which("pymcap-cli", path=f"{Path(sys.executable).parent}:{os.environ.get('PATH', '')}")
needs_pymcap = pytest.mark.skipif(PYMCAP is None, reason="pymcap-cli not installed (pip install -e .[test])")
BINARY_TOPICS = {kind.TOPIC.topic for kind in (CanFrame, CanDecoded, NetGate, ControlInputs)}


def _pymcap(*args: str) -> subprocess.CompletedProcess[str]:
    assert PYMCAP is not None
    return subprocess.run(
        [PYMCAP, *args], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL
    )


@needs_pymcap
def test_pymcap_doctor_finds_no_error_or_warning(sample: Path) -> None:
    result = _pymcap("doctor", "--format", "jsonl", str(sample))
    records = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    summary = next(record for record in records if record["type"] == "summary")
    problems = [r for r in records if r["type"] == "finding" and r["severity"] in ("error", "warning")]
    assert problems == [] and result.returncode == 0, result.stdout + result.stderr
    with open(sample, "rb") as file:
        statistics = make_reader(file).get_summary().statistics  # type: ignore[union-attr]
    assert statistics is not None and statistics.message_count < 56  # 56 records, the busy ones in batches
    assert (summary["errors"], summary["warnings"], summary["messages"]) == (0, 0, statistics.message_count)


@needs_pymcap
def test_pymcap_cat_decodes_the_same_messages(tmp_path: Path) -> None:
    sample = tmp_path / "json.mcap"
    write_sample(sample, encoding="json")
    result = _pymcap("cat", str(sample))
    assert result.returncode == 0, result.stderr
    theirs = sorted(
        (record["log_time"], record["topic"], json.dumps(record["message"], sort_keys=True))
        for record in map(json.loads, result.stdout.splitlines())
    )
    ours = sorted(
        (message.log_time_ns, message.topic, json.dumps(message.data, sort_keys=True))
        for message in TraceReader(sample).messages()
    )
    assert len(ours) == 56 and theirs == ours


def _by_standard_decoder(path: Path) -> dict[str, list[tuple[Any, ...]]]:
    """Every record of the binary topics as (time, and what identifies it), decoded by
    mcap-protobuf-support from the schemas in the file."""
    decoder = pytest.importorskip("mcap_protobuf.decoder", reason="pip install -e .[test]")
    found: dict[str, list[tuple[Any, ...]]] = defaultdict(list)
    with open(path, "rb") as file:
        reader = make_reader(file, decoder_factories=[decoder.DecoderFactory()])
        decoded = reader.iter_decoded_messages(topics=sorted(BINARY_TOPICS), log_time_order=False)
        for schema, channel, message, batch in decoded:
            if channel.message_encoding != "protobuf":
                continue
            assert schema is not None and schema.encoding == "protobuf"
            times = list(accumulate(batch.time))
            assert min(times) == message.log_time  # a batch is logged at its earliest record
            strings = list(batch.strings)
            if channel.topic == CanFrame.TOPIC.topic:
                data, at = bytes(batch.data), 0
                columns = zip(times, batch.id, batch.size, batch.node, strict=True)
                for time_ns, frame_id, size, node in columns:
                    name = None if node == 0 else strings[node - 1]
                    found[channel.topic].append((time_ns, frame_id, data[at:at + size], name))
                    at += size
            elif channel.topic == CanDecoded.TOPIC.topic:
                for time_ns, frame_id, name in zip(times, batch.id, batch.name, strict=True):
                    found[channel.topic].append((time_ns, frame_id, strings[name]))
            elif channel.topic == NetGate.TOPIC.topic:
                for time_ns, controller, signal in zip(times, batch.controller, batch.signal, strict=True):
                    found[channel.topic].append((time_ns, strings[controller], strings[signal]))
            elif channel.topic == ControlInputs.TOPIC.topic:
                for time_ns, node, count in zip(times, batch.node, batch.frames, strict=True):
                    found[channel.topic].append((time_ns, strings[node], count))
    return found


def _by_plcnet(path: Path) -> dict[str, list[tuple[Any, ...]]]:
    found: dict[str, list[tuple[Any, ...]]] = defaultdict(list)
    for record in TraceReader(path).records(CanFrame, CanDecoded, NetGate, ControlInputs):
        topic = type(record).TOPIC.topic
        if isinstance(record, CanFrame):
            frame = record.frame
            found[topic].append((frame.time_ns, frame.frame_id, frame.data, record.node))
        elif isinstance(record, CanDecoded):
            found[topic].append((record.time_ns, record.frame_id, record.name))
        elif isinstance(record, NetGate):
            found[topic].append((record.time_ns, record.controller, record.signal))
        else:
            found[topic].append((record.time_ns, record.node, len(record.frames)))
    return found


def test_a_standard_protobuf_decoder_reads_every_binary_record_from_the_schema_alone(sample: Path) -> None:
    theirs, ours = _by_standard_decoder(sample), _by_plcnet(sample)
    assert set(theirs) == BINARY_TOPICS
    assert {topic: sorted(rows) for topic, rows in theirs.items()} == {
        topic: sorted(rows) for topic, rows in ours.items()
    }
    assert len(theirs[CanFrame.TOPIC.topic]) == len(sample_frames())


def test_batches_of_a_long_recording_decode_alike(tmp_path: Path) -> None:
    """Many batches (a small chunk size makes small batches): each decodes on its own."""
    path = tmp_path / "long.mcap"
    write_sample(path, chunk_size=256)
    with open(path, "rb") as file:
        summary = make_reader(file).get_summary()
    assert summary is not None and summary.statistics is not None
    frames = next(cid for cid, channel in summary.channels.items() if channel.topic == CanFrame.TOPIC.topic)
    theirs, ours = _by_standard_decoder(path), _by_plcnet(path)
    assert {topic: sorted(rows) for topic, rows in theirs.items()} == {
        topic: sorted(rows) for topic, rows in ours.items()
    }
    assert summary.statistics.channel_message_counts[frames] > 1  # the frames in more than one batch
