"""One bit or value changed in one message of a recording is found by `replay --verify` at its time.

The recording is the paper's cell on the simulated clock (two workpieces, emulated devices, so the
replay re-executes the devices too), in protobuf batches and in JSON. Each case changes one
message of one kind, somewhere in the middle of the run, with `plcnet.testing.tamper`, and expects
exit 1 with one line naming that message's time and node, and the topic the change shows on. The
snapshot a rotated recording's second part begins with is changed in a copy of the parts, verified
as a chain. The untouched copies verify.
"""

from __future__ import annotations

import base64
import functools
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from plcnet.cli import main
from plcnet.runtime import launch
from plcnet.testing.tamper import flip_base64_bit, tamper, tamper_metadata
from plcnet.trace.reader import TraceReader
from plcnet.trace.recorder import TRACE_FORMAT as JSON_FORMAT
from plcnet.trace.recorder import Recorder

CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
CONTROLLERS = ("system", "CV1", "R", "MC", "CV2")
LINE = re.compile(r"divergence at t=(?P<t>[0-9.]+) s (?P<node>\S+) (?P<topic>\S+): expected .+, found .+")


@pytest.fixture(scope="module", params=["batched", "json"])
def recording(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two workpieces, recorded as `plcnet run` records (busy topics in protobuf batches), or with
    every topic in JSON as older recordings are."""
    path = tmp_path_factory.mktemp("tampered") / "paper.mcap"
    with pytest.MonkeyPatch.context() as patch:
        if request.param == "json":
            patch.setattr(launch, "Recorder", functools.partial(Recorder, encoding="json"))
        code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "2", "--record", str(path),
                     "--quiet"])
    assert code == 0
    formats = {info.get("trace_format") for info in TraceReader(path).metadata().values()}
    assert (JSON_FORMAT in formats) == (request.param == "json"), formats
    return path


@pytest.fixture(scope="module")
def rotated(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Six workpieces of the paper's cell in 20 s parts: two parts."""
    path = tmp_path_factory.mktemp("rotated") / "paper.mcap"
    code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "6", "--record", str(path),
                 "--record-rotate", "20s", "--quiet"])
    assert code == 0
    parts = sorted(path.parent.glob("paper-*.mcap"))
    assert len(parts) == 2, parts
    return parts


def _flip_frame(message: dict[str, Any]) -> dict[str, Any]:
    """The highest bit of the last byte: a bit no CRC check of a receiver sees before the verify."""
    data = message["data"]
    last = 8 * len(base64.b64decode(data)) - 1
    return {**message, "data": flip_base64_bit(data, last)}


def _flip_input(message: dict[str, Any]) -> dict[str, Any]:
    frames = list(message["frames"])
    frames[0] = _flip_frame(frames[0])
    return {**message, "frames": frames}


def _bump_counter(message: dict[str, Any]) -> dict[str, Any]:
    signals = dict(message["signals"])
    signals["Counter"] = (signals["Counter"] + 1) % 16
    return {**message, "signals": signals}


def _negate_gate(message: dict[str, Any]) -> dict[str, Any]:
    return {**message, "value": not message["value"]}


def _drop_a_place(message: dict[str, Any]) -> dict[str, Any]:
    return {**message, "marking": message["marking"][1:]}


def _next_seq(message: dict[str, Any]) -> dict[str, Any]:
    """A device state reporting the sequence number of a command it has not had."""
    return {**message, "state": {**message["state"], "Seq": message["state"]["Seq"] + 1}}


def _elsewhere(message: dict[str, Any]) -> dict[str, Any]:
    return {**message, "position": message["position"] + "X"}


def _one_more_loss(message: dict[str, Any]) -> dict[str, Any]:
    """A frame that lost arbitration once more than it did on the wire."""
    return {**message, "losses": message["losses"] + 1}


def _other_words(message: dict[str, Any]) -> dict[str, Any]:
    """An event that says something else than its controller logged."""
    return {**message, "text": message["text"] + " twice"}


def _one_more_firing(message: dict[str, Any]) -> dict[str, Any]:
    """The machining center's retained state in the snapshot, one firing further than it was."""
    controllers = dict(message["controllers"])
    document = dict(controllers["MC"])
    document["state"] = {**document["state"], "firings": document["state"]["firings"] + 1}
    controllers["MC"] = document
    return {**message, "controllers": controllers}


@dataclass(frozen=True)
class Case:
    """One kind of message changed: where, how, and on which topic the change shows first (a
    device's frame on /can/frames, where its re-execution sent another)."""

    topic: str
    where: Callable[[Any], bool]
    change: Callable[[Any], Any]
    node: Callable[[Any], str]
    shows_on: tuple[str, ...]
    nth: int = 20  # which of the matching messages


CASES = {
    "frame a controller sent": Case(
        "/can/frames", lambda m: m["direction"] == "tx" and m["node"] in CONTROLLERS, _flip_frame,
        lambda m: m["node"], ("/can/frames",)),
    "frame a device sent": Case(
        "/can/frames", lambda m: m["direction"] == "tx" and m["node"].endswith("_DEV"), _flip_frame,
        lambda m: m["node"], ("/can/frames",)),
    "raw input frame": Case(
        "/control/inputs", lambda m: m["node"] == "MC" and len(m["frames"]) > 0, _flip_input,
        lambda m: m["node"], ("/control/inputs",)),
    "decoded signal": Case(
        "/can/decoded", lambda m: "Counter" in m["signals"], _bump_counter,
        lambda m: m["node"], ("/can/decoded",)),
    "gate": Case(
        "/net/gates", lambda m: isinstance(m["value"], bool), _negate_gate,
        lambda m: m["controller"], ("/net/gates",)),
    "firing": Case(
        "/net/firings", lambda m: len(m["marking"]) > 0, _drop_a_place,
        lambda m: m["controller"], ("/net/firings",)),
    "device state": Case(
        "/device/state", lambda m: "Seq" in m["state"], _next_seq,
        lambda m: m["machine"], ("/device/state",)),
    "workpiece": Case(
        "/cell/workpieces", lambda m: True, _elsewhere, lambda m: "plant", ("/cell/workpieces",)),
    "wire timing": Case(
        "/can/wire", lambda m: m.get("node") in ("SYS", "R", "MC"), _one_more_loss,
        lambda m: m["node"], ("/can/wire",)),
    "event": Case(
        "/cell/events", lambda m: m["node"] in CONTROLLERS and m["kind"] == "global", _other_words,
        lambda m: m["node"], ("/cell/events",), nth=2),
}


def test_the_untouched_recording_verifies_with_its_devices_re_executed(
    recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    assert main(["replay", str(recording), "--verify"]) == 0
    devices = [line for line in capsys.readouterr().out.splitlines() if "_DEV re-executed: " in line]
    assert len(devices) == 1, devices
    counts = re.search(r"re-executed: (\d+) frames? they sent .*, (\d+) device states? and (\d+) workpiece",
                       devices[0])
    assert counts is not None and all(int(n) > 0 for n in counts.groups()), devices[0]


@pytest.mark.parametrize("kind", sorted(CASES))
def test_one_changed_message_is_caught_at_its_time(
    kind: str, recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    case = CASES[kind]
    target = tmp_path / "tampered.mcap"
    done = tamper(recording, target, case.topic, case.change, where=case.where, nth=case.nth)
    capsys.readouterr()
    assert main(["replay", str(target), "--verify"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    found = LINE.search(err[0])
    assert found is not None, err[0]
    assert found["t"] == f"{done.time_ns / 1e9:.6f}", (kind, err[0])
    assert found["node"] == case.node(done.before), (kind, err[0])
    assert found["topic"] in case.shows_on, (kind, err[0])


def _line(capsys: pytest.CaptureFixture[str]) -> re.Match[str]:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    found = LINE.search(err[0])
    assert found is not None, err[0]
    return found


def test_the_untouched_rotated_parts_verify_as_a_chain(rotated: list[Path]) -> None:
    assert main(["replay", "--verify", str(rotated[0].parent)]) == 0


def _one_more_status(message: dict[str, Any]) -> dict[str, Any]:
    """The machining center's emulated device in the snapshot, one Status further than it was."""
    devices = dict(message["devices"])
    machines = dict(devices["devices"])
    machines["MC"] = {**machines["MC"], "published": machines["MC"]["published"] + 1}
    devices["devices"] = machines
    return {**message, "devices": devices}


@pytest.mark.parametrize(("change", "node"), [(_one_more_firing, "MC"), (_one_more_status, "MC_DEV")],
                         ids=["a controller's state", "a device's state"])
def test_a_changed_snapshot_is_caught_at_its_time(
    change: Callable[[Any], Any], node: str, rotated: list[Path], tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """The second part alone re-executes from whatever its snapshot says; the chain finds that it
    is not where the first part's re-execution (controllers and devices) ended."""
    shutil.copy(rotated[0], tmp_path / rotated[0].name)
    done = tamper(rotated[1], tmp_path / rotated[1].name, "/snapshot", change)
    capsys.readouterr()
    assert main(["replay", "--verify", str(tmp_path)]) == 1
    found = _line(capsys)
    assert (found["t"], found["node"], found["topic"]) == (f"{done.time_ns / 1e9:.6f}", node, "/snapshot")


METADATA_CHANGES = {
    "clock": ("xyz", "metadata clock 'xyz' is none this plcnet writes (sim, real)"),
    "retain": ("on!", "metadata retain 'on!' is none this plcnet writes (on, off)"),
    "trace_format": ("plcnet-trace/9", "metadata trace_format 'plcnet-trace/9' is none this plcnet writes"),
    "counter_gap": ("99", "metadata counter_gap '99' is not a whole number from 1 to 15"),
    "heartbeat_s": ("0.2", "metadata heartbeat_s 0.2 is not the attached cell's heartbeat (0.1 s)"),
    "emulation": ('{"machines": ["CV1", "R", "MC", "CV9"], "cycle_s": 0.002, "faults": {}}',
                  "metadata 'emulation' is not an emulation this plcnet rebuilds"),
}


@pytest.mark.parametrize("key", sorted(METADATA_CHANGES))
def test_a_changed_run_metadata_value_is_one_line_naming_it(
    key: str, recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The values a replay acts on are checked against what this plcnet writes and, where the
    attached files say it too, against them: exit 2 with one line (the controllers' buses, open
    by then, are closed without a word)."""
    value, said = METADATA_CHANGES[key]
    target = tmp_path / "changed.mcap"
    tamper_metadata(recording, target, "plcnet", lambda values: {**values, key: value})
    capsys.readouterr()
    assert main(["replay", str(target), "--verify"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{target}: {said}" in err[0], err
