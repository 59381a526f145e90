"""What a controller or an emulated device cannot do mid-run is a fault of that node, never an
exception out of the run: the cell holds, the node keeps answering, the fault (with the exception
behind it) is on record, and `plcnet run` prints its summary, closes its recording and exits 1."""

from __future__ import annotations

import json
import uuid
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from internal_cells import BAD_PROGRAM, plan_with_program
from runtime_cells import ROBOT_CELL

from plcnet.cell.model import MachineKind
from plcnet.cli import main
from plcnet.cli.keys import UNAUTHENTICATED
from plcnet.control.node import NodeState
from plcnet.devices.emulator import FIRMWARE
from plcnet.devices.firmware import Action
from plcnet.devices.machining_center import MachiningCenter
from plcnet.errors import InputError
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.trace.reader import TraceReader

ENCODE_FAULT = f"cannot encode MC_Command: Program {BAD_PROGRAM} > 255"
UNTIL_S = 60.0  # simulated seconds; the paper's cell loads its first part in about 3


def private_bus() -> str:
    return f"virtual:internal-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def bad_run() -> Iterator[CellRun]:
    """The paper's cell whose MC is told to run program 4711, on the simulated clock."""
    with CellRun(plan_with_program(), bus=private_bus(), clock="sim", keep_frames=True) as run:
        yield run


def run_to_hold(run: CellRun) -> None:
    run.run(until=UNTIL_S, stop=lambda: run.holding)
    assert run.holding, "the cell never held"


def events(path: Path) -> list[dict[str, Any]]:
    return [m.data for m in TraceReader(path).messages(["/cell/events"])]


def heartbeat_states(run: CellRun, sender: str, since: float) -> list[str]:
    name = f"{sender}_Heartbeat"
    message = run.database.get_message_by_name(name)
    return [
        str(message.decode(msg.data)["State"])
        for time, _, msg in run.log.frames
        if time > since and msg.arbitration_id == message.frame_id
    ]


# -- a frame the controller cannot encode -------------------------------------------------------


def test_a_command_that_cannot_be_encoded_is_an_internal_fault_and_a_hold(bad_run: CellRun, tmp_path: Path):
    record = tmp_path / "bad.mcap"
    with open_recording(bad_run, record, bad_run.bus_spec, "sim") as recording:
        run_to_hold(bad_run)
        mc = bad_run.machine("MC")
        assert mc.state is NodeState.FAULT
        assert mc.faults == [ENCODE_FAULT]
        (fault,) = bad_run.log.events_of("fault")
        fields = dict(fault.fields)
        assert (fault.node, fault.text, fields["code"]) == ("MC", ENCODE_FAULT, "internal")
        # The bug stays findable: the exception's type and message, and where it was raised.
        assert fields["error"].startswith("InputError: MC_Command: cannot encode")
        assert str(BAD_PROGRAM) in fields["error"]
        assert "Traceback" in fields["traceback"] and "encode" in fields["traceback"]
        assert bad_run.system is not None and bad_run.system.hold_reason == "MC fault internal"
        # The part is in the vice, unprocessed; nothing else went wrong.
        assert [wp.location for wp in bad_run.emulator.plant.parts.values()] == ["S32"]
        assert [n for n, node in bad_run.controllers.items() if node.faults] == ["MC"]

        # Held, the MC controller keeps answering (heartbeats with State fault) and does not fault
        # again: no fault storm, however long the cell stays held.
        held_at = bad_run.scheduler.now()
        bad_run.run(until=held_at + 5.0)
        beats = heartbeat_states(bad_run, "MC", held_at)
        assert len(beats) >= 40 and set(beats) == {"fault"}
        assert len(bad_run.log.events_of("fault")) == 1
        assert bad_run.machine("MC").faults == [ENCODE_FAULT]
        bad_run.hold_and_stop()
        recording.finish(bad_run)
    kinds = [(e["kind"], e["node"]) for e in events(record) if e["kind"] in ("fault", "hold")]
    assert kinds == [("fault", "MC"), ("hold", "system")]
    (recorded,) = [e for e in events(record) if e["kind"] == "fault"]
    assert recorded["text"] == ENCODE_FAULT and recorded["fields"]["code"] == "internal"
    assert "Traceback" in recorded["fields"]["traceback"]


def test_a_fault_frame_that_cannot_be_sent_either_is_recorded_once_without_recursion(
    bad_run: CellRun,
):
    mc = bad_run.machine("MC")
    encode = mc.port.endpoint.encode
    calls: list[str] = []

    def no_fault_frames(name: str, *args: Any, **kwargs: Any) -> Any:
        calls.append(name)
        if name == "MC_Fault":
            raise InputError("MC_Fault: cannot encode: the bus driver refuses it")
        return encode(name, *args, **kwargs)

    mc.port.endpoint.encode = no_fault_frames  # type: ignore[method-assign]
    # The Fault frame is lost, but the heartbeat says "fault": the cell holds all the same.
    run_to_hold(bad_run)
    bad_run.run(until=bad_run.scheduler.now() + 3.0)
    assert mc.faults == [ENCODE_FAULT]
    assert len(bad_run.log.events_of("fault")) == 1
    (info,) = [e for e in bad_run.log.events_of("info") if e.node == "MC"]
    assert info.text == "in fault: cannot encode MC_Fault: InputError: MC_Fault: cannot encode: " \
                        "the bus driver refuses it"
    assert dict(info.fields)["what"] == "internal"
    assert calls.count("MC_Fault") == 1
    assert bad_run.system.hold_reason == "MC reports fault in its heartbeat"


# -- an exception in a scan or a heartbeat ----------------------------------------------------


def test_an_exception_in_a_scan_is_an_internal_fault_naming_it_and_it_does_not_storm(
    monkeypatch: pytest.MonkeyPatch,
):
    with CellRun(plan_with_program(0), bus=private_bus(), clock="sim", keep_frames=True) as run:
        robot = run.machine("R")
        scan = robot.scan

        def failing_scan(now: float, frames: list) -> None:
            if now >= 2.0:
                raise KeyError("S99")
            scan(now, frames)

        monkeypatch.setattr(robot, "scan", failing_scan)
        run_to_hold(run)
        assert robot.faults == ["scan failed: KeyError: 'S99'"]
        (fault,) = run.log.events_of("fault")
        assert dict(fault.fields)["error"] == "KeyError: 'S99'"
        assert "failing_scan" in dict(fault.fields)["traceback"]
        assert run.system.hold_reason == "R fault internal"
        held_at = run.scheduler.now()
        run.run(until=held_at + 3.0)  # every scan still fails: recorded once, heartbeats go on
        assert len(run.log.events_of("fault")) == 1 and not run.log.events_of("info")
        assert set(heartbeat_states(run, "R", held_at)) == {"fault"}


def test_an_exception_in_the_system_controller_holds_the_cell(monkeypatch: pytest.MonkeyPatch):
    with CellRun(plan_with_program(0), bus=private_bus(), clock="sim") as run:
        system = run.system
        assert system is not None

        def failing_arbitration(ready: list[str]) -> list[str]:
            raise ZeroDivisionError("division by zero")

        monkeypatch.setattr(system, "_arbitrate", failing_arbitration)
        run_to_hold(run)
        assert system.state is NodeState.FAULT
        assert system.faults == ["scan failed: ZeroDivisionError: division by zero"]
        assert system.hold_reason == "system fault internal: scan failed: ZeroDivisionError: division by zero"
        assert run.log.firings == []  # the coordinator never fired anything


def test_an_exception_in_a_heartbeat_is_an_internal_fault(monkeypatch: pytest.MonkeyPatch):
    with CellRun(plan_with_program(0), bus=private_bus(), clock="sim") as run:
        conveyor = run.machine("CV2")
        counts = conveyor.heartbeat_counts

        def failing_counts() -> dict[str, int]:
            if run.scheduler.now() >= 1.0:
                raise OverflowError("counter overflow")
            return counts()

        monkeypatch.setattr(conveyor, "heartbeat_counts", failing_counts)
        run_to_hold(run)
        assert conveyor.faults == ["heartbeat failed: OverflowError: counter overflow"]
        assert run.system.hold_reason == "CV2 fault internal"


# -- an exception in emulated firmware ---------------------------------------------------------


class ViceSensorLost(MachiningCenter):
    """A machining center whose clamp never finishes: the vice sensor's driver raises."""

    def plan(self, code: str, signals: Any) -> Any:
        planned = super().plan(code, signals)
        if code == "clamp" and isinstance(planned, Action):
            def finish() -> None:
                raise RuntimeError("vice sensor lost")
            return replace(planned, finish=finish)
        return planned


class UnknownProgram(MachiningCenter):
    """A machining center whose command handling raises on `process`."""

    def plan(self, code: str, signals: Any) -> Any:
        if code == "process":
            raise LookupError(f"no program {signals.get('Program')}")
        return super().plan(code, signals)


@pytest.mark.parametrize(
    ("firmware", "failure"),
    [
        (ViceSensorLost, "clamp finishing: RuntimeError: vice sensor lost"),
        (UnknownProgram, "command process #2: LookupError: no program 0"),
    ],
    ids=["in a finishing action", "in a command"],
)
def test_firmware_that_raises_latches_internal_and_the_cell_holds(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, firmware: type, failure: str
):
    monkeypatch.setitem(FIRMWARE, MachineKind.MACHINING_CENTER, firmware)
    record = tmp_path / "firmware.mcap"
    run = CellRun(plan_with_program(0), bus=private_bus(), clock="sim")
    with run, open_recording(run, record, run.bus_spec, "sim"):
        run_to_hold(run)
        device = run.emulator.firmware("MC")
        assert (device.state.value, device.error.value) == ("fault", "internal")
        assert device.failure == failure
        assert run.emulator.failures() == {"MC": failure}
        assert run.machine("MC").faults == ["MC device fault: internal"]
        assert run.system.hold_reason == "MC fault internal"
        # Latched: the device keeps publishing its fault, and is heard.
        published = run.emulator.nodes["MC"].published
        run.run(until=run.scheduler.now() + 1.0)
        assert run.emulator.nodes["MC"].published > published
        assert run.machine("MC").status["MC"]["Error"] == "internal"
        run.hold_and_stop()
    recorded = [e for e in events(record) if e["kind"] in ("fault", "hold")]
    assert [(e["kind"], e["node"]) for e in recorded] == [
        ("fault", "MC_DEV"), ("fault", "MC"), ("hold", "system")]
    device_fault = recorded[0]
    assert device_fault["text"] == f"MC firmware failed: {failure}"
    assert device_fault["fields"]["code"] == "internal"
    assert "Traceback" in device_fault["fields"]["traceback"]
    assert recorded[1]["fields"]["code"] == "internal"


def test_a_reset_clears_the_firmware_internal_fault(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setitem(FIRMWARE, MachineKind.MACHINING_CENTER, UnknownProgram)
    with CellRun(plan_with_program(0), bus=private_bus(), clock="sim") as run:
        run_to_hold(run)
        device = run.emulator.firmware("MC")
        device.command({"Code": "reset", "Seq": 200})
        assert (device.state.value, device.error.value, device.failure) == ("done", "none", None)


# -- plcnet run ---------------------------------------------------------------------------------


def cli_cell(tmp_path: Path) -> Path:
    """A copy of the paper's cell saying program 4711 (the run below is built past the loader)."""
    text = ROBOT_CELL.read_text().replace(
        "machines: [MC]}", f"machines: [MC], params: {{program: {BAD_PROGRAM}}}}}", 1)
    assert str(BAD_PROGRAM) in text
    path = tmp_path / "bad_program.yaml"
    path.write_text(text + f"library: {ROBOT_CELL.parent / 'library'}\n")
    return path


@pytest.fixture
def past_the_loader(monkeypatch: pytest.MonkeyPatch) -> None:
    """`plcnet run` builds the cell from the patched plan instead of refusing the file."""

    def build_run(cell_path: str, **kwargs: Any) -> tuple[CellRun, Any]:
        plan = plan_with_program()
        return CellRun(plan, **kwargs), plan

    monkeypatch.setattr("plcnet.cli.run.build_run", build_run)


def test_plcnet_run_exits_1_with_the_summary_and_a_clean_recording(
    past_the_loader: None, tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    record = tmp_path / "run.mcap"
    code = main(["run", str(cli_cell(tmp_path)), "--clock", "sim", "--bus", private_bus(),
                 "--record", str(record)])
    out, err = capsys.readouterr()
    assert code == 1, out + err
    assert "Traceback" not in out + err and err == f"plcnet run: {UNAUTHENTICATED}\n"  # nothing else
    assert "cell robot_cell: 0 workpieces out" in out
    assert "HOLD: MC fault internal" in out
    assert f"fault: {ENCODE_FAULT}" in out
    assert f"recorded to {record}" in out

    assert main(["trace", str(record), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert [(f["node"], f["text"]) for f in summary["faults"]] == [("MC", ENCODE_FAULT)]
    assert [h["node"] for h in summary["holds"]] == ["system"]
    assert summary["truncated"] in (None, False)


def test_plcnet_run_exits_1_when_something_outside_the_nodes_fails_mid_run(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    import plcnet.cli.run as cli_run

    real_build = cli_run.build_run

    def build_run(cell_path: str, **kwargs: Any) -> tuple[CellRun, Any]:
        run, plan = real_build(cell_path, **kwargs)

        def broken_timer() -> None:
            raise InputError("a timer's bad value")  # not bad input once the run has started

        run.scheduler.after(2.0, broken_timer, "broken")
        return run, plan

    monkeypatch.setattr(cli_run, "build_run", build_run)
    record = tmp_path / "failed.mcap"
    code = main(["run", str(ROBOT_CELL), "--clock", "sim", "--bus", private_bus(),
                 "--record", str(record)])
    out, err = capsys.readouterr()
    assert code == 1, out + err
    assert "Traceback" not in out + err
    assert "run failed: InputError: a timer's bad value" in out
    (fault,) = [e for e in events(record) if e["kind"] == "fault"]
    assert fault["node"] == "run" and fault["fields"]["code"] == "internal"
    assert "broken_timer" in fault["fields"]["traceback"]


def test_bad_input_before_the_run_is_still_exit_2(capsys: pytest.CaptureFixture[str]):
    assert main(["run", str(ROBOT_CELL), "--clock", "sim", "--workpieces", "-1", "--no-record"]) == 2
    assert "--workpieces -1" in capsys.readouterr().err


class BlindVice(MachiningCenter):
    """A machining center whose sensors' driver raises once it has published its first Status."""

    reads = 0

    def flags(self) -> dict[str, Any]:
        BlindVice.reads += 1
        if BlindVice.reads > 1:
            raise OSError("sensor bus timeout")
        return super().flags()


def test_plcnet_emulate_records_a_firmware_failure_and_exits_1(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    monkeypatch.setitem(FIRMWARE, MachineKind.MACHINING_CENTER, BlindVice)
    record = tmp_path / "emulate.mcap"
    code = main(["emulate", str(ROBOT_CELL), "--bus", private_bus(), "--only", "MC", "--clock", "sim",
                 "--duration", "0.5", "--record", str(record)])
    err = capsys.readouterr().err
    assert code == 1
    assert "plcnet emulate: MC firmware failed: " in err and "OSError: sensor bus timeout" in err
    faults = [e for e in events(record) if e["kind"] == "fault"]
    assert [(e["node"], e["fields"]["code"]) for e in faults] == [("MC_DEV", "internal")]
    assert "Traceback" in faults[0]["fields"]["traceback"]
