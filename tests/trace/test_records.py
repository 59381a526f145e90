"""The typed records: JSON round trips, the schemas, strict reading, old recordings, event kinds."""

from __future__ import annotations

import ast
import copy
import json
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from cantools.database.can import Database
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from plcnet.runtime.recording import RecordingObserver
from plcnet.testing.hil import recorded_log
from plcnet.trace import Recorder, TraceReader
from plcnet.trace.records import (
    EVENT_KINDS,
    RECORD_BY_TOPIC,
    RECORD_TYPES,
    CanDecoded,
    CanFrame,
    CanRejected,
    CellEvent,
    Command,
    ControlInputs,
    DeviceState,
    EventKind,
    FrameFate,
    NetFiring,
    NetGate,
    RawFrame,
    RecordError,
    ScanStats,
    Snapshot,
    TraceRecord,
    WireTiming,
    Workpiece,
    WorkpieceStep,
)
from plcnet.trace.records.base import compact_json
from plcnet.trace.summary import summarise

PACKAGE = Path(__file__).resolve().parents[2] / "plcnet"
# Written by the recorder before the records existed (every topic; two events of kinds outside the
# first seven, stored as kind "info" with the kind in fields["what"]).
OLD_SAMPLE = Path(__file__).parent / "data" / "old_sample.mcap"

# -- strategies ------------------------------------------------------------------------------

names = st.text(max_size=10)
optional_names = st.none() | names
times = st.integers(min_value=0, max_value=2**62)
scalars = (
    st.none() | st.booleans() | st.integers(min_value=-(2**53), max_value=2**53)
    | st.floats(allow_nan=False, allow_infinity=False) | names
)
json_values = st.recursive(
    scalars, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(names, inner, max_size=3),
    max_leaves=6,
)
json_objects = st.dictionaries(names, json_values, max_size=4)
raw_frames = st.builds(
    RawFrame, times, st.integers(min_value=0, max_value=0x1FFFFFFF), st.booleans(), st.booleans(),
    st.booleans(), st.booleans(), st.booleans(), st.booleans(), st.integers(min_value=0, max_value=64),
    st.binary(max_size=64), st.none() | names | st.integers(min_value=0, max_value=99),
)
steps = st.builds(
    WorkpieceStep, names, optional_names, optional_names, st.lists(names, max_size=3).map(tuple),
    st.none() | st.integers(min_value=0, max_value=999), st.integers(min_value=1, max_value=99),
    st.booleans(),
)
commands = st.builds(Command, names, names, json_objects)
seconds = st.floats(min_value=0, max_value=1e6, allow_nan=False)
counts = st.integers(min_value=0, max_value=2**40)
event_fields = json_objects.filter(lambda fields: fields.get("what") not in EVENT_KINDS)
RECORDS: dict[type[TraceRecord], st.SearchStrategy[Any]] = {
    CanFrame: st.builds(CanFrame, raw_frames, optional_names, st.sampled_from(["rx", "tx"])),
    CanDecoded: st.builds(CanDecoded, times, st.integers(min_value=0, max_value=0x7FF), names, optional_names,
                          st.dictionaries(names, scalars, max_size=4)),
    CanRejected: st.builds(CanRejected, raw_frames, names, optional_names, names, names),
    NetFiring: st.builds(NetFiring, times, names, names, optional_names,
                         st.none() | st.integers(min_value=0, max_value=10**9),
                         st.lists(names, max_size=4).map(tuple), st.lists(commands, max_size=2).map(tuple)),
    NetGate: st.builds(NetGate, times, names, names, scalars),
    ScanStats: st.builds(ScanStats, times, names, seconds, counts, seconds, seconds, seconds, counts, counts),
    DeviceState: st.builds(DeviceState, times, names, json_objects),
    Workpiece: st.builds(Workpiece, times, names | st.integers(min_value=0, max_value=10**6), names,
                         st.none() | steps),
    CellEvent: st.builds(CellEvent, times, st.sampled_from(list(EventKind)), optional_names, names,
                         event_fields),
    ControlInputs: st.builds(ControlInputs, times, names, st.lists(raw_frames, max_size=3).map(tuple),
                             st.just(0.0) | st.floats(min_value=1e-9, max_value=1e4), st.integers(0, 9),
                             st.booleans(), st.booleans()),
    Snapshot: st.builds(Snapshot, times, counts, st.dictionaries(names, json_objects, max_size=2),
                        st.dictionaries(names, json_objects, max_size=2),
                        st.dictionaries(names, json_objects, max_size=2)),
}
RECORDS[WireTiming] = st.builds(
    lambda t, frame_id, extended, node, busy, losses, errors: WireTiming(
        t[2], frame_id, extended, node, t[0], t[1], busy, losses, errors),
    st.lists(times, min_size=3, max_size=3).map(sorted), st.integers(min_value=0, max_value=0x1FFFFFFF),
    st.booleans(), optional_names, st.floats(min_value=0, max_value=1), counts, counts,
)
RECORDS[FrameFate] = st.builds(
    lambda frame, node, fate, flip, late: FrameFate(
        frame, node, fate, bytes([frame.data[0] ^ flip]) + frame.data[1:] if fate == "corrupted" else None,
        frame.time_ns + late if fate in ("duplicated", "delayed") else None),
    raw_frames.filter(lambda frame: frame.data), optional_names,
    st.sampled_from(["lost", "corrupted", "duplicated", "delayed"]), st.integers(1, 255), counts,
)
any_record = st.one_of(*RECORDS.values())


def test_every_topic_has_a_strategy() -> None:
    assert set(RECORDS) == set(RECORD_TYPES)


@settings(max_examples=300, deadline=None)
@given(any_record)
def test_a_record_reads_back_from_the_json_it_writes(record: TraceRecord) -> None:
    written = record.json_bytes()
    assert written == compact_json(record.to_json()).encode()  # CanFrame's fast path: the same bytes
    data = json.loads(written)
    assert type(record).from_json(data) == record
    assert data["timestamp"]["sec"] * 1_000_000_000 + data["timestamp"]["nsec"] == record.time_ns


@settings(max_examples=200, deadline=None)
@given(RECORDS[CanFrame])
def test_the_recorders_frame_encoding_is_the_records_json(record: CanFrame) -> None:
    msg = record.to_message()
    back = CanFrame(RawFrame.from_message(msg, record.time_ns), record.node, record.direction)
    assert CanFrame.encode(msg, record.time_ns, record.node, record.direction) == back.json_bytes()
    if not record.frame.remote:  # python-can keeps no data in a remote frame
        assert back == record


@settings(max_examples=100, deadline=None)
@given(any_record)
def test_the_json_a_record_writes_keeps_to_its_schema(record: TraceRecord) -> None:
    jsonschema.Draft202012Validator(record.TOPIC.schema).validate(json.loads(record.json_bytes()))


# -- strict reading --------------------------------------------------------------------------


def _sample_json() -> list[tuple[type[TraceRecord], dict[str, Any]]]:
    """One JSON object of every topic, with every field it can have."""
    frame = RawFrame(1_500_000_000, 0x101, False, False, False, False, False, False, 2, b"\x01\x02", "vcan0")
    step = WorkpieceStep("load", "transfer", "S32", ("R",), None, 2, False)
    samples: list[TraceRecord] = [
        CanFrame(frame, "R", "tx"),
        CanDecoded(1, 0x101, "R_Status", "R", {"State": "done"}),
        CanRejected(frame, "MC", "R", "bad_checksum", "CRC 0x12 != 0x34"),
        NetFiring(1, "R", "r1", "G2", 7, ("p1",), (Command("MC", "clamp", {"force": 2}),)),
        NetGate(1, "R", "MC.done", True),
        ScanStats(1, "R", 0.01, 10, 0.0, 0.0, 0.0, 0, 0),
        DeviceState(1, "MC", {"State": "idle"}),
        Workpiece(1, 3, "S32", step),
        CellEvent(1, EventKind.FAULT, "MC", "stalled", {"code": 4}),
        ControlInputs(1, "R", (frame,)),
    ]
    return [(type(record), record.to_json()) for record in samples]


def _paths(data: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every key path into an object, through lists of objects too."""
    found = []
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    for key, value in items:
        found.append((*prefix, key))
        found += _paths(value, (*prefix, key))
    return found


def _at(data: Any, path: tuple[Any, ...]) -> tuple[Any, Any]:
    for key in path[:-1]:
        data = data[key]
    return data, path[-1]


# Fields whose JSON may hold anything (a device's state, an event's or command's details) or that a
# reader does without (a command's params, from recordings that had none; the operation makes a
# workpiece message a route step, and a move has no step fields).
FREE = ("state", "fields", "params", "signals")
MAY_GO = {"params", "operation"}


@pytest.mark.parametrize(("kind", "data"), _sample_json(), ids=[kind.__name__ for kind, _ in _sample_json()])
def test_a_missing_or_mistyped_field_is_a_record_error(kind: type[TraceRecord], data: dict[str, Any]) -> None:
    assert kind.from_json(data).to_json() == data
    checked = 0
    for path in _paths(data):
        inside_free = any(part in FREE for part in path[:-1])
        if inside_free or isinstance(path[-1], int):
            continue
        wrong = copy.deepcopy(data)
        parent, key = _at(wrong, path)
        parent[key] = [[]]
        with pytest.raises(RecordError):
            kind.from_json(wrong)
        if key not in MAY_GO:
            gone = copy.deepcopy(data)
            parent, key = _at(gone, path)
            del parent[key]
            with pytest.raises(RecordError):
                kind.from_json(gone)
        checked += 1
    assert checked >= 3


def test_values_out_of_range_are_record_errors() -> None:
    frame = dict(_sample_json()[0][1])
    for key, value in (("dlc", 65), ("id", -1), ("data", "no base64!"), ("direction", "up")):
        with pytest.raises(RecordError, match=key):
            CanFrame.from_json({**frame, key: value})
    with pytest.raises(RecordError, match="timestamp"):
        CanFrame.from_json({**frame, "timestamp": {"sec": 1, "nsec": 1_000_000_000}})
    with pytest.raises(RecordError, match="kind"):
        CellEvent.from_json({**CellEvent(1, EventKind.UP, None, "x", {}).to_json(), "kind": "explosion"})
    with pytest.raises(RecordError, match="not a JSON object"):
        NetGate.from_json([1, 2])


# -- recordings made before the records ------------------------------------------------------


def test_an_old_recording_reads_into_records_that_write_the_same_json() -> None:
    legacy = []
    seen = set()
    with open(OLD_SAMPLE, "rb") as file:
        for _schema, channel, message in make_reader(file).iter_messages(log_time_order=False):
            kind = RECORD_BY_TOPIC[channel.topic]
            data = json.loads(message.data)
            record = kind.from_json(data)
            seen.add(kind)
            assert record.time_ns == message.log_time
            if isinstance(record, CellEvent) and "what" in data["fields"]:
                legacy.append(record)
                assert (data["kind"], record.kind.value) == ("info", data["fields"]["what"])
                assert record.fields == {k: v for k, v in data["fields"].items() if k != "what"}
                continue
            assert record.json_bytes() == message.data
    # a part of a rotated recording begins with a snapshot; wire timing and fates are newer
    assert seen == set(RECORD_TYPES) - {Snapshot, WireTiming, FrameFate}
    assert [(event.kind, event.fields) for event in legacy] == [
        (EventKind.GLOBAL, {"gid": "G1"}), (EventKind.REFIRE, {}),
    ]


def test_the_schemas_are_those_of_old_recordings_the_event_kinds_grown() -> None:
    with open(OLD_SAMPLE, "rb") as file:
        summary = make_reader(file).get_summary()
    assert summary is not None
    for channel in summary.channels.values():
        old = json.loads(summary.schemas[channel.schema_id].data)
        new = RECORD_BY_TOPIC[channel.topic].TOPIC.schema
        if channel.topic == CellEvent.TOPIC.topic:
            old_kinds = old["properties"].pop("kind")["enum"]
            new = copy.deepcopy(new)
            new_kinds = new["properties"].pop("kind")["enum"]
            assert new_kinds[: len(old_kinds)] == old_kinds and len(new_kinds) > len(old_kinds)
        added = set(new["properties"]) - set(old["properties"])  # optional fields added later
        assert not added & set(new["required"]), channel.topic
        new = {**new, "properties": {k: v for k, v in new["properties"].items() if k not in added}}
        assert old == new, channel.topic


def test_an_old_recording_summarises_and_its_events_have_their_kinds() -> None:
    summary = summarise(TraceReader(OLD_SAMPLE))
    assert summary.truncated is None and summary.frames == 32 and summary.error_frames == 1
    assert summary.global_firings == {"G1": 2} and [f.text for f in summary.faults] == ["vice did not clamp"]
    assert [(r.workpiece, [s.operation for s in r.steps], r.left_s is not None) for r in summary.routes] == [
        ("1", ["carry_in", "carry_out"], True),
    ]
    kinds = [event.kind for event in recorded_log([OLD_SAMPLE]).events]
    assert kinds == ["start", "global", "refire", "fault", "info", "reset"]


# -- event kinds -----------------------------------------------------------------------------


def _logged_kinds() -> set[str]:
    """Every literal kind the source hands an observer: `....event(time, "kind", ...)`."""
    kinds = set()
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "event" and len(node.args) >= 2
                    and isinstance(node.args[1], ast.Constant) and isinstance(node.args[1].value, str)):
                kinds.add(node.args[1].value)
    return kinds


def test_every_kind_the_controllers_log_is_a_known_event_kind() -> None:
    kinds = _logged_kinds()
    assert {"start", "fault", "hold", "global", "refire"} <= kinds  # the scan finds the calls
    assert kinds - set(EVENT_KINDS) == set()


def test_an_unknown_kind_is_refused_not_hidden(tmp_path: Path) -> None:
    with Recorder(tmp_path / "kinds.mcap") as recorder:
        observer = RecordingObserver(recorder, Database(), {})
        with pytest.raises(ValueError, match="event kind must be one of"):
            observer.event(1.0, "explosion", "R", "boom")
        with pytest.raises(ValueError, match="would read back as a 'global' event"):
            recorder.record_event("info", "R", "smuggled", what="global")
        observer.event(2.0, "refire", "system", "G1 sent again to R")
    events = list(TraceReader(tmp_path / "kinds.mcap").records(CellEvent))
    assert [(e.kind, e.fields) for e in events] == [(EventKind.REFIRE, {})]
    with open(tmp_path / "kinds.mcap", "rb") as file:
        _, _, message = next(make_reader(file).iter_messages(topics=[CellEvent.TOPIC.topic]))
    assert json.loads(message.data)["kind"] == "refire"  # written as itself
