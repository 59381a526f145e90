"""Each workpiece's route in a recording (`/cell/workpieces`) and in `plcnet trace`; global firings
counted once per round, through the coordinator or direct."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import pytest
from cantools.database.can import Database

from plcnet.cell.load import load_cell
from plcnet.cli import main
from plcnet.devices.plant import Plant
from plcnet.runtime.recording import RecordingObserver
from plcnet.testing.hil import expected_route
from plcnet.trace import Recorder, TraceReader
from plcnet.trace.records import CanDecoded, Workpiece, WorkpieceStep
from plcnet.trace.records.cell import CELL_WORKPIECES

CELLS = Path(__file__).resolve().parents[1] / "data" / "cells"
TWO_MC = CELLS / "two_machining_centers.yaml"
WORKPIECES = 3


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("routes") / "two_mc.mcap"
    code = main(["run", str(TWO_MC), "--clock", "sim", "--workpieces", str(WORKPIECES),
                 "--record", str(path)])
    assert code == 0
    return path


def _trace(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    capsys.readouterr()
    assert main(["trace", *argv]) == 0
    return capsys.readouterr().out


def _steps(path: Path) -> dict[str | int, list[WorkpieceStep]]:
    steps: dict[str | int, list[WorkpieceStep]] = {}
    for record in TraceReader(path).records(Workpiece):
        if record.step is not None:
            steps.setdefault(record.workpiece, []).append(record.step)
    return steps


def test_the_recording_alone_tells_each_parts_route(recording: Path) -> None:
    expected = list(expected_route(load_cell(TWO_MC)))
    steps = _steps(recording)
    finished = [wid for wid, items in steps.items() if items[-1].left]
    assert len(finished) >= WORKPIECES
    for wid in finished:
        items = steps[wid]
        assert [(s.operation, s.machines, s.workplace, s.program) for s in items] == expected
        assert [s.step for s in items] == list(range(1, len(expected) + 1))
        assert [s.left for s in items] == [False] * (len(expected) - 1) + [True]
        assert [s.subtask for s in items][:3] == ["carry_in", "transfer", "process"]
    records = TraceReader(recording).records(Workpiece)
    stamps = [r.time_ns for r in records if r.step is not None and r.workpiece == 1]
    assert len(stamps) == len(expected) and stamps == sorted(stamps)


def test_every_workpiece_message_validates_against_the_recorded_schema(recording: Path) -> None:
    from mcap.reader import make_reader

    with open(recording, "rb") as file:
        reader = make_reader(file)
        seen = {"move": 0, "step": 0}
        for schema, _channel, message in reader.iter_messages(topics=[CELL_WORKPIECES.topic]):
            validator = jsonschema.Draft202012Validator(json.loads(schema.data))
            data = json.loads(message.data)
            validator.validate(data)
            seen["step" if "operation" in data else "move"] += 1
    assert seen["move"] > 0 and seen["step"] > 0
    # a move as recorded before route steps existed is still valid
    jsonschema.Draft202012Validator(CELL_WORKPIECES.schema).validate(
        {"timestamp": {"sec": 1, "nsec": 0}, "workpiece": 1, "position": "S12"}
    )


def test_plcnet_trace_prints_one_route_line_per_workpiece(
    recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = _trace(capsys, str(recording))
    t = r"(\d+\.\d\d)"
    one = re.compile(
        rf"^  #1 in {t}  carry_in@S12 {t}  load1@S32 {t}  process1\(MC1,p0\) {t}  move12@S52 {t}"
        rf"  process2\(MC2,p0\) {t}  unload@S41 {t}  carry_out@S41 {t}  out {t}$"
    )
    line = next(line for line in out.splitlines() if line.startswith("  #1 "))
    match = one.match(line)
    assert match, line
    times = [float(x) for x in match.groups()]
    assert times == sorted(times) and times[0] == times[1] and times[-1] == times[-2]
    data = json.loads(_trace(capsys, str(recording), "--json"))
    route = data["routes"]["1"]
    assert [s["time_s"] for s in route["steps"]] == pytest.approx(times[1:-1], abs=0.006)
    assert route["left_s"] == pytest.approx(times[-1], abs=0.006)
    # every workpiece the recording saw has a line; one still in the cell ends where it is
    lines = [line for line in out.splitlines() if line.startswith("  #")]
    assert len(lines) == len(data["routes"]) == len(data["workpieces"])
    for line, (wid, position) in zip(lines, data["workpieces"].items(), strict=True):
        assert line.startswith(f"  #{wid} in ")
        assert line.endswith(f"at {position}") or re.search(r"  out \d+\.\d\d$", line)


def test_global_firings_count_each_round_once_coordinator_and_direct(
    recording: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = json.loads(_trace(capsys, str(recording), "--json"))
    # independent evidence on the bus: one Fire per coordinated round, one request per direct one
    fires = requests = 0
    for decoded in TraceReader(recording).records(CanDecoded):
        name, signals = decoded.name, decoded.signals
        fires += name.endswith("_Fire")
        requests += name.endswith("_Sync") and signals.get("Kind") == "request"
    rounds = data["global_rounds"]
    assert (rounds["coordinator"], rounds["direct"]) == (fires, requests)
    assert rounds["total"] == fires + requests == sum(data["global_firings"].values())
    assert requests > 0  # two_mc has machine-to-machine synchronizations
    out = _trace(capsys, str(recording))
    assert f"global firings {fires + requests} (coordinator {fires}, direct {requests})" in out.splitlines()


def test_many_workpieces_a_bounded_number_of_lines_all_in_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Parts made by the plant, recorded through its listener, with their carry_in steps."""
    cell = load_cell(TWO_MC)
    path = tmp_path / "many.mcap"
    with Recorder(path) as recorder:
        observer = RecordingObserver(recorder, Database(), {})
        plant = Plant(cell)
        plant.listeners.append(observer.workpiece)
        for i in range(25):
            part = plant.create_part("S12", float(i))
            plant.move_part(part, f"R{i}", i + 0.5)
            plant.parts.pop(part.id)  # out of the way of the next one (not a plant event)
    out = _trace(capsys, str(path))
    lines = [line for line in out.splitlines() if line.startswith("  #")]
    assert len(lines) == 20
    assert lines[0] == "  #1 in 0.00  carry_in@S12 0.00  at R0"
    assert "  ... 5 more workpieces (--json lists every route)" in out.splitlines()
    data = json.loads(_trace(capsys, str(path), "--json"))
    assert len(data["routes"]) == 25
    assert data["routes"]["25"]["steps"] == [{
        "operation": "carry_in", "subtask": "carry_in", "workplace": "S12", "machines": ["CV1"],
        "program": None, "time_s": 24.0,
    }]


def test_direct_and_coordinated_rounds_from_the_participants(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "rounds.mcap"
    with Recorder(path) as recorder:
        for k in range(3):  # G1: system + R, three rounds
            for node in ("system", "R"):
                recorder.record_firing(node, "G1", [], global_id="G1", log_time=1.0 + k)
        for k in range(2):  # G7: R and MC alone, two rounds
            for node in ("R", "MC"):
                recorder.record_firing(node, "G7", [], global_id="G7", log_time=5.0 + k)
        for node in ("CV1", "R", "MC"):  # G8: three machines, through the coordinator
            recorder.record_firing(node, "G8", [], global_id="G8", log_time=8.0)
    out = _trace(capsys, str(path))
    assert "global firings 6 (coordinator 4, direct 2)" in out.splitlines()
    assert "  G1 3, G7 2, G8 1" in out.splitlines()


def test_trace_help_describes_the_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["trace", "--help"])
    assert stop.value.code == 0
    out = capsys.readouterr().out
    assert "what a recording holds" in out
    assert "global firings N (coordinator N1, direct N2)" in out
    assert "route" in out and "--json" in out
