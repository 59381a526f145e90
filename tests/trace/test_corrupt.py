"""A record that is all in the file but does not decode is an error naming the file, the topic and the
log time; never a cut. Damage is made by changing bytes inside a record's JSON after writing it."""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer
from trace_samples import START, chunk_layout

from plcnet.cli import main
from plcnet.trace import CorruptRecording, Recorder, TraceReader
from plcnet.trace.records import RECORD_TYPES, NetFiring, NetGate, TraceRecord, time_ns_of

REPO = Path(__file__).resolve().parents[2]
CELL = REPO / "cells" / "robot_cell.yaml"


def _firings(count: int = 8) -> list[NetFiring]:
    return [
        NetFiring(time_ns_of(START + 0.01 * i), "system", f"t{i}", None, i, (f"p{i}",)) for i in range(count)
    ]


def _write_plain(path: Path, records: list[TraceRecord], crcs: bool, chunk_size: int = 1 << 20) -> None:
    """Records in uncompressed chunks, with or without CRCs, by mcap's own writer."""
    with open(path, "wb") as file:
        writer = Writer(file, compression=CompressionType.NONE, enable_crcs=crcs, chunk_size=chunk_size)
        writer.start(profile="", library="test")
        channels = {}
        for kind in RECORD_TYPES:
            schema = writer.register_schema(kind.TOPIC.schema_name, "jsonschema", kind.TOPIC.schema_bytes())
            channels[kind] = writer.register_channel(kind.TOPIC.topic, "json", schema)
        for record in records:
            writer.add_message(channels[type(record)], record.time_ns, record.json_bytes(), record.time_ns)
        writer.finish()


def _replace_once(path: Path, old: bytes, new: bytes) -> None:
    """The same bytes with `old` (found once) replaced by `new` of the same length: the MCAP
    framing stays intact, only that record's JSON changes."""
    assert len(old) == len(new)
    data = path.read_bytes()
    assert data.count(old) == 1
    path.write_bytes(data.replace(old, new))


def _read_until_error(reader: TraceReader) -> tuple[list[str], CorruptRecording]:
    transitions: list[str] = []
    with pytest.raises(CorruptRecording) as caught:
        for record in reader.records(NetFiring):
            transitions.append(record.transition)
    assert reader.truncation is None
    return transitions, caught.value


def test_bad_json_in_a_record_names_the_topic_and_log_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad_json.mcap"
    _write_plain(path, list(_firings()), crcs=False)
    _replace_once(path, b'"transition":"t3"', b'"transition";"t3"')
    transitions, error = _read_until_error(TraceReader(path))
    assert transitions == ["t0", "t1", "t2"]  # everything before it is read
    stamp = time_ns_of(START + 0.03)
    assert (error.topic, error.log_time_ns) == ("/net/firings", stamp)
    line = str(error)
    assert line.startswith(f"{path}: corrupt record on /net/firings at log time {_time(stamp)}: Expecting")
    assert main(["trace", str(path)]) == 2
    out, err = capsys.readouterr()
    assert (out, err) == ("", f"plcnet trace: {line}\n")
    assert main(["trace", str(path), "--firings"]) == 2
    assert capsys.readouterr().err == f"plcnet trace: {line}\n"


@pytest.mark.parametrize(
    ("old", "new", "detail"),
    [
        (b'"transition":"t5"', b'"transition":5555', "field 'transition' is 5555, not a string"),
        (b'"controller":"system","transition":"t5"', b'"controllex":"system","transition":"t5"',
         "no field 'controller'"),
        (b'"scan":5,', b'"scan":"5', "Expecting"),
    ],
)
def test_a_wrong_or_missing_field_is_an_error_not_a_cut(
    tmp_path: Path, old: bytes, new: bytes, detail: str
) -> None:
    path = tmp_path / "wrong_field.mcap"
    _write_plain(path, list(_firings()), crcs=False)
    _replace_once(path, old, new)
    transitions, error = _read_until_error(TraceReader(path))
    assert transitions == ["t0", "t1", "t2", "t3", "t4"]
    assert error.topic == "/net/firings" and error.log_time_ns == time_ns_of(START + 0.05)
    assert f"at log time {_time(error.log_time_ns)}: {detail}" in str(error)


def _time(time_ns: int) -> str:
    return f"{time_ns // 10**9}.{time_ns % 10**9:09d} s"


def test_a_crc_mismatch_is_an_error_naming_the_chunk(tmp_path: Path) -> None:
    path = tmp_path / "crc.mcap"
    _write_plain(path, list(_firings()), crcs=True)
    _replace_once(path, b'"transition":"t3"', b'"transition":"t9"')  # valid JSON: only the CRC knows
    start = chunk_layout(path)[0].start
    transitions, error = _read_until_error(TraceReader(path))
    assert transitions == [] and error.offset == start
    first, last = time_ns_of(START), time_ns_of(START + 0.07)
    assert str(error).startswith(
        f"{path}: corrupt record at byte {start} (a chunk of log times {_time(first)} to {_time(last)}): "
        "crc validation failed in Chunk"
    )


def test_damage_in_the_recorders_compressed_chunks_is_an_error(tmp_path: Path) -> None:
    """The recorder's own files: JSON changed in an uncompressed one (the chunk CRC catches it), and
    bytes changed inside the zstd data of a compressed one."""
    plain = tmp_path / "plain.mcap"
    with Recorder(plain, compression=CompressionType.NONE, chunk_size=1024, encoding="json") as recorder:
        for i in range(200):
            recorder.record_gate("system", "s", i, log_time=START + i * 1e-3)
    _replace_once(plain, b'"value":150}', b'"value":151}')
    with pytest.raises(CorruptRecording, match="crc validation failed"):
        list(TraceReader(plain).records())
    packed = tmp_path / "packed.mcap"
    with Recorder(packed, chunk_size=1024, encoding="json") as recorder:  # a message per record
        for i in range(2000):
            recorder.record_gate("system", "s", i, log_time=START + i * 1e-3)
    layout = chunk_layout(packed)
    data = bytearray(packed.read_bytes())
    middle = (layout[3].start + layout[3].end) // 2
    data[middle] ^= 0xFF
    packed.write_bytes(bytes(data))
    reader = TraceReader(packed)
    values = []
    with pytest.raises(CorruptRecording, match=f"at byte {layout[3].start} "):
        values.extend(gate.value for gate in reader.records(NetGate))
    assert values == list(range(sum(chunk.messages for chunk in layout[:3])))


def test_a_cut_file_is_not_corrupt_and_a_corrupt_cut_file_is(tmp_path: Path) -> None:
    path = tmp_path / "chunks.mcap"
    _write_plain(path, list(_firings(60)), crcs=False, chunk_size=1024)
    layout = chunk_layout(path)
    assert len(layout) >= 4
    data = path.read_bytes()
    position = (layout[3].start + layout[3].end) // 2
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:position])
    reader = TraceReader(cut)
    kept = sum(chunk.messages for chunk in layout[:3])
    assert [f.transition for f in reader.records(NetFiring)] == [f"t{i}" for i in range(kept)]
    assert reader.truncation is not None and reader.truncation.cut_at == position
    assert reader.truncation.record_at == layout[3].start
    damaged = tmp_path / "damaged_cut.mcap"
    first_of_second = layout[0].messages
    damaged.write_bytes(data[:position])
    _replace_once(damaged, f'"transition":"t{first_of_second}"'.encode(),
                  f'"transition":"t{first_of_second}'.encode() + b"}")
    transitions, error = _read_until_error(TraceReader(damaged))
    assert transitions == [f"t{i}" for i in range(first_of_second)]
    assert (error.topic, error.log_time_ns) == ("/net/firings", time_ns_of(START + 0.01 * first_of_second))


# -- a run's recording on the command line ---------------------------------------------------


@pytest.fixture(scope="module")
def run_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("corrupt") / "run.mcap"
    code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "1", "--record", str(path), "--quiet"])
    assert code == 0
    return path


def test_replay_of_a_damaged_recording_is_exit_2_with_one_line(
    run_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    damaged = tmp_path / "damaged.mcap"
    shutil.copyfile(run_recording, damaged)
    layout = chunk_layout(damaged)
    data = bytearray(damaged.read_bytes())
    chunk = layout[-1]  # a short run's batches may fill one chunk
    middle = (chunk.start + chunk.end) // 2
    data[middle : middle + 8] = bytes(8)
    damaged.write_bytes(bytes(data))
    capsys.readouterr()
    playback = ["replay", str(damaged), "--bus", "virtual:corrupt-test", "--speed", "1000"]
    for argv in (["replay", str(damaged), "--verify"], playback):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"plcnet replay: {damaged}: corrupt record at byte {chunk.start} (")
        assert len(err.splitlines()) == 1


# Where a chunk record's fields lie (MCAP: opcode, record length, start and end time, uncompressed
# size and CRC, compression string, records length): the recorder's chunks are zstd-compressed.
CHUNK_FIELDS = {
    "uncompressed size, top byte": (1 + 8 + 8 + 8 + 7, 0x80),
    "compression name's length": (1 + 8 + 8 + 8 + 8 + 4, 0x01),
    "records length, fifth byte": (1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 4, 0x80),
    "records length, top byte": (1 + 8 + 8 + 8 + 8 + 4 + 4 + 4 + 7, 0x80),
}


@pytest.mark.parametrize("field", CHUNK_FIELDS)
def test_a_damaged_length_in_a_chunk_is_exit_2_with_one_line(
    run_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], field: str
) -> None:
    """A length field that claims more than the file holds (zstd or mcap would allocate it)."""
    chunk = chunk_layout(run_recording)[0]
    data = bytearray(run_recording.read_bytes())
    assert data[chunk.start + 1 + 8 + 8 + 8 + 8 + 4 + 4:][:4] == b"zstd"
    offset, xor = CHUNK_FIELDS[field]
    data[chunk.start + offset] ^= xor
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    for err in one_line_refusals(damaged, capsys):
        assert f"{damaged}: corrupt record at byte {chunk.start}" in err, err


def one_line_refusals(damaged: Path, capsys: pytest.CaptureFixture[str]) -> list[str]:
    """What `plcnet trace` and `plcnet replay --verify` print of the file: each exits 2 with one line."""
    errors = []
    for argv in (["trace", str(damaged)], ["replay", str(damaged), "--verify"]):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1, err
        errors.append(err)
    return errors


def test_a_chunk_whose_opcode_is_damaged_is_damage_not_a_shorter_recording(
    run_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """An unknown opcode is a record a reader must skip (MCAP); the summary's chunk index says a
    chunk was there, so its messages are not silently gone."""
    chunk = chunk_layout(run_recording)[-1]
    data = bytearray(run_recording.read_bytes())
    assert data[chunk.start] == 0x06
    data[chunk.start] ^= 0x8C
    damaged = tmp_path / "opcode.mcap"
    damaged.write_bytes(bytes(data))
    for err in one_line_refusals(damaged, capsys):
        assert f"{damaged}: corrupt record at byte {chunk.start} (a chunk of log times " in err, err
        assert "summary's index" in err, err


def test_messages_the_summary_counts_but_the_data_lacks_are_damage(tmp_path: Path) -> None:
    """Messages outside chunks (another writer's file): one whose opcode is damaged is skipped as
    unknown, and the summary's statistics, which count it, say the file is damaged."""
    path = tmp_path / "unchunked.mcap"
    with open(path, "wb") as file:
        writer = Writer(file, use_chunking=False, enable_crcs=False)
        writer.start(profile="", library="test")
        kind = NetFiring
        schema = writer.register_schema(kind.TOPIC.schema_name, "jsonschema", kind.TOPIC.schema_bytes())
        channel = writer.register_channel(kind.TOPIC.topic, "json", schema)
        for record in _firings():
            writer.add_message(channel, record.time_ns, record.json_bytes(), record.time_ns)
        writer.finish()
    assert [f.transition for f in TraceReader(path).records(NetFiring)] == [f"t{i}" for i in range(8)]
    data = bytearray(path.read_bytes())
    holding = data.index(b'"transition":"t5"')
    start = 8  # the records follow the magic, each an opcode and a length
    while True:
        end = start + 9 + int.from_bytes(data[start + 1:start + 9], "little")
        if data[start] == 0x05 and start < holding < end:
            break
        start = end
    data[start] = 0x85  # the message record holding t5: an opcode of the range readers skip
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptRecording, match="the data section holds 7 messages, its summary counts 8"):
        list(TraceReader(path).records(NetFiring))


def _footer(path: Path) -> tuple[int, int]:
    """(summary start, footer start) of a finished recording: its last 37 bytes are the footer
    record (opcode, length, two offsets and a CRC) and the closing magic."""
    data = path.read_bytes()
    footer = len(data) - 8 - 29
    assert data[footer] == 0x02
    return int.from_bytes(data[footer + 9:footer + 17], "little"), footer


def test_a_byte_changed_between_the_chunks_is_damage(
    run_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A chunk's message indexes follow it, covered by no chunk's CRC: the data section's CRC,
    which the recorder writes, finds the change."""
    chunk = chunk_layout(run_recording)[0]
    data = bytearray(run_recording.read_bytes())
    assert data[chunk.end] == 0x07  # a message index record
    data[chunk.end + 20] ^= 0x01
    damaged = tmp_path / "index.mcap"
    damaged.write_bytes(bytes(data))
    for err in one_line_refusals(damaged, capsys):
        assert "the data section fails its CRC" in err, err


def test_a_byte_changed_in_the_summary_or_the_footer_is_damage(
    run_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The summary repeats the schemas and channels and indexes the chunks: a change there is
    damage (its CRC in the footer), never an index taken as true; so is a footer that is gone."""
    summary, footer = _footer(run_recording)
    summary_crc = "the summary section fails its CRC"
    cases = {
        "summary": ((summary + footer) // 2, f"corrupt record at byte {summary}: {summary_crc}"),
        "footer's summary start": (footer + 9, summary_crc),
        "footer's opcode": (footer, f"corrupt record at byte {footer}: no footer record before the closing"),
    }
    for where, (offset, expected) in cases.items():
        data = bytearray(run_recording.read_bytes())
        data[offset] ^= 0x10
        damaged = tmp_path / "summary.mcap"
        damaged.write_bytes(bytes(data))
        for err in one_line_refusals(damaged, capsys):
            assert expected in err, (where, err)


def test_no_changed_byte_anywhere_in_a_recording_verifies(
    run_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Seeded places over the whole file (and its last records, byte by byte in steps), one bit
    flipped at each: `replay --verify` never exits 0 and says why in one line, 2 for damage, 1 for
    a mismatch or a file that reads as cut (its closing magic changed)."""
    size = run_recording.stat().st_size
    rng = random.Random(13)
    _, footer = _footer(run_recording)
    places = sorted({rng.randrange(size) for _ in range(16)} | set(range(footer - 40, size, 5)))
    for offset in places:
        data = bytearray(run_recording.read_bytes())
        data[offset] ^= 1 << rng.randrange(8)
        damaged = tmp_path / "flipped.mcap"
        damaged.write_bytes(bytes(data))
        capsys.readouterr()
        code = main(["replay", str(damaged), "--verify"])
        err = capsys.readouterr().err
        assert code in (1, 2), (offset, code, err)
        assert len(err.splitlines()) == 1, (offset, err)
        if code == 1:
            assert "truncated" in err or "divergence at" in err, (offset, err)


def test_a_record_whose_own_time_is_not_its_log_time_is_damage(tmp_path: Path) -> None:
    """A JSON record carries its time twice: in its message's log time, which orders the file, and
    in its own timestamp, which the replay compares; two that differ are damage, not one of them."""
    path = tmp_path / "times.mcap"
    firings = _firings()
    with open(path, "wb") as file:
        writer = Writer(file, compression=CompressionType.NONE)
        writer.start(profile="", library="test")
        kind = NetFiring
        schema = writer.register_schema(kind.TOPIC.schema_name, "jsonschema", kind.TOPIC.schema_bytes())
        channel = writer.register_channel(kind.TOPIC.topic, "json", schema)
        for index, record in enumerate(firings):
            log_time = record.time_ns + (5_000_000 if index == 4 else 0)
            writer.add_message(channel, log_time, record.json_bytes(), log_time)
        writer.finish()
    transitions, error = _read_until_error(TraceReader(path))
    assert transitions == ["t0", "t1", "t2", "t3"]
    assert error.topic == "/net/firings" and error.log_time_ns == firings[4].time_ns + 5_000_000
    assert "the record's own time" in str(error) and "is not its message's log time" in str(error)


def test_damage_after_what_it_changes_is_the_answer_not_a_divergence(
    run_recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A workpiece's JSON record later than its message: the reader stops there, the batches
    written after it (holding frames of earlier times) are never read, and the replay misses
    them first. `replay --verify` reads on after the divergence and says the file is damaged."""
    from plcnet.testing.tamper import tamper

    target = tmp_path / "moved.mcap"

    def later(message: dict) -> dict:
        stamp = dict(message["timestamp"])
        stamp["nsec"] = (stamp["nsec"] + 5_000_000) % 1_000_000_000
        return {**message, "timestamp": stamp}

    done = tamper(run_recording, target, "/cell/workpieces", later, nth=1)
    capsys.readouterr()
    assert main(["replay", str(target), "--verify"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1, err
    where = f"corrupt record on /cell/workpieces at log time {_time(done.time_ns)}"
    assert f"{where}: the record's own time" in err, err
