"""The tampering tool changes exactly the message it is asked to, and nothing else."""

from __future__ import annotations

import base64
from pathlib import Path

import pytest

from plcnet.runtime.launch import build_run, open_recording
from plcnet.testing.tamper import NothingToTamper, flip_base64_bit, tamper, tamper_attachment
from plcnet.trace.reader import TraceReader

CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("tamper") / "run.mcap"
    run, _plan = build_run(str(CELL), clock="sim")
    with open_recording(run, path, None, "sim"):
        run.run(workpieces=1)
        run.hold_and_stop()
    run.close()
    return path


def _messages(path: Path) -> list[tuple[str, int, object]]:
    return [(m.topic, m.log_time_ns, m.data) for m in TraceReader(path).messages()]


def test_flip_base64_bit_flips_one_bit() -> None:
    flipped = base64.b64decode(flip_base64_bit(base64.b64encode(bytes([0, 0x80])).decode(), 15))
    assert flipped == bytes([0, 0])


def test_one_message_changes_and_every_other_stays(recording: Path, tmp_path: Path) -> None:
    target = tmp_path / "changed.mcap"
    done = tamper(recording, target, "/can/frames", lambda m: {**m, "data": flip_base64_bit(m["data"])},
                  where=lambda m: m["direction"] == "tx", nth=3)
    before, after = _messages(recording), _messages(target)
    assert len(before) == len(after)
    changed = [i for i, (a, b) in enumerate(zip(before, after, strict=True)) if a != b]
    assert len(changed) == 1
    topic, time_ns, data = after[changed[0]]
    assert (topic, time_ns, data) == ("/can/frames", done.time_ns, done.after)
    assert TraceReader(target).metadata() == TraceReader(recording).metadata()
    names = [a.name for a in TraceReader(recording).attachments()]
    assert [a.name for a in TraceReader(target).attachments()] == names


def test_no_change_or_no_message_is_an_error(recording: Path, tmp_path: Path) -> None:
    with pytest.raises(NothingToTamper):
        tamper(recording, tmp_path / "same.mcap", "/can/frames", lambda m: m)
    with pytest.raises(NothingToTamper):
        tamper(recording, tmp_path / "none.mcap", "/no/such/topic", lambda m: m)


def test_an_attachment_is_replaced(recording: Path, tmp_path: Path) -> None:
    name = TraceReader(recording).attachments()[0].name
    tamper_attachment(recording, tmp_path / "att.mcap", name, lambda data: data + b"\n# changed\n")
    changed = {a.name: a.data for a in TraceReader(tmp_path / "att.mcap").attachments()}
    assert changed[name].endswith(b"# changed\n")
    assert _messages(tmp_path / "att.mcap") == _messages(recording)
