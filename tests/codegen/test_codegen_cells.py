"""Generated C controllers replayed against recordings of every shipped cell, of a generated cell and
of a run with faults, a hold and a reset, every controller of a run external at once.

Why: a generated controller may stand in for the designed one only if it does what the designed
one did on any cell the design accepts and on every path a controller takes: frames lost, doubled
and corrupted (rejected, answered by Resyncs), a controller that falls silent (the cell holds), its
return and the operator's reset. The paper's cell alone would leave the tables of other shapes
(two robots in one hop, several machining centres, a handover, generated names) untried.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest

from plcnet.cli import main
from plcnet.testing.cells import Limits, generate_cell, write_cell
from plcnet.testing.recorded import LOSSY_FIRMWARE, record_faults_hold_and_reset
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import CanRejected, CellEvent
from plcnet.trace.replay import RecordedRun

ROOT = Path(__file__).resolve().parents[2]
CELLS = ROOT / "cells"
GENERATED_SEED = 8  # 7 controllers, a robot sharing two hops by rotation, firmware faults on three machines


def _externals(recording: Path, programs: Path) -> list[str]:
    return [f"--external={node}={programs / node}" for node in RecordedRun(recording).nodes]


def _verified(recording: Path, programs: Path, capsys: pytest.CaptureFixture[str]) -> list[str]:
    """The replay's output lines; the verdict must be a match by external programs only."""
    capsys.readouterr()
    assert main(["replay", str(recording), "--verify", *_externals(recording, programs)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    nodes = ", ".join(RecordedRun(recording).nodes)
    assert f"({nodes} by external programs)" in out[-1], out[-1]
    assert out[-1].endswith("match the recording")
    assert re.search(r" [1-9][0-9]* firings match", out[-1]), out[-1]
    return out


def _recorded(cell: Path, path: Path) -> Path:
    assert main(["run", str(cell), "--clock", "sim", "--workpieces", "1", "--record", str(path),
                 "--quiet"]) == 0
    return path


def test_faults_a_hold_and_a_reset_replay_exactly_on_the_c_controllers(
    c_programs: Callable[[Path], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cell = CELLS / "robot_cell.yaml"
    recording = record_faults_hold_and_reset(cell, tmp_path / "faulty.mcap",
                                             firmware_faults={"MC": LOSSY_FIRMWARE}, silent="CV2")
    reader = TraceReader(recording)
    assert {"bad_crc", "repeated_counter"} <= {r.reason for r in reader.records(CanRejected)}
    kinds = {(e.kind.value, e.node) for e in reader.records(CellEvent)}
    assert {("crash", "CV2"), ("hold", "system"), ("recover", "CV2"), ("resume", "system")} <= kinds
    out = _verified(recording, c_programs(cell), capsys)
    assert re.search(r"[1-9][0-9]* rejections recomputed", out[0]), out[0]


@pytest.mark.parametrize("name", ["two_robot_cell", "two_step_line"])
def test_the_other_shipped_cells_replay_exactly_on_their_c_controllers(
    name: str, c_programs: Callable[[Path], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cell = CELLS / f"{name}.yaml"
    recording = _recorded(cell, tmp_path / f"{name}.mcap")
    assert len(RecordedRun(recording).nodes) >= 6
    _verified(recording, c_programs(cell), capsys)


def test_a_generated_cell_with_firmware_faults_replays_exactly_on_its_c_controllers(
    c_programs: Callable[[Path], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    generated = generate_cell(GENERATED_SEED, Limits())
    cell = write_cell(generated, tmp_path / "cell")
    recording = _recorded(cell, tmp_path / "generated.mcap")
    assert any(True for _ in TraceReader(recording).records(CanRejected))  # its faults took effect
    _verified(recording, c_programs(cell), capsys)
