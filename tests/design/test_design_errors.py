"""Bad cell files and library nets: one-line errors with the file and the line; exit 2."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.design import refine
from plcnet.errors import InputError

ROOT = Path(__file__).resolve().parents[2]
PAPER = (ROOT / "cells" / "robot_cell.yaml").read_text(encoding="utf-8")


def write_cell(folder: Path, text: str) -> Path:
    path = folder / "cell.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def line_of(text: str, fragment: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), start=1) if fragment in line)


def refine_error(folder: Path, text: str) -> str:
    with pytest.raises(InputError) as caught:
        refine(load_cell(write_cell(folder, text)))
    message = str(caught.value)
    assert "\n" not in message
    return message


def test_unknown_subtask_names_the_operations_line(cell_dir):
    text = PAPER.replace("subtask: process,", "subtask: weld,")
    message = refine_error(cell_dir, text)
    assert re.match(rf".*cell\.yaml:{line_of(text, 'subtask: weld')}:\d+: unknown subtask 'weld'", message)
    assert "weld.yaml" in message


def test_impossible_role_binding_names_the_operation(cell_dir):
    text = PAPER.replace("to: S32, machines: [CV1, R, MC]", "to: S32, machines: [R, MC]")
    message = refine_error(cell_dir, text)
    assert f"cell.yaml:{line_of(text, 'name: load,')}:" in message
    assert "role binding impossible" in message and "no machine for role source" in message


def test_role_for_an_unknown_role_name(cell_dir):
    text = PAPER.replace("machines: [CV1, R, MC]}", "machines: [CV1, R, MC], roles: {driver: R}}")
    message = refine_error(cell_dir, text)
    assert "has no role 'driver'" in message and f"cell.yaml:{line_of(text, 'driver')}:" in message


def test_a_cycle_in_the_library_names_the_library_file_and_line(cell_dir):
    grip = cell_dir / "library" / "grip.yaml"
    grip.write_text(grip.read_text(encoding="utf-8").replace(
        "    command: {code: grip}\n", "    refine: pick\n"), encoding="utf-8")
    message = refine_error(cell_dir, PAPER)
    assert "a cycle in the library: pick -> grip -> pick" in message
    assert re.search(r"grip\.yaml:\d+:\d+:", message)


def test_a_command_outside_the_kinds_vocabulary(cell_dir):
    clamp = cell_dir / "library" / "clamp.yaml"
    text = clamp.read_text(encoding="utf-8")
    clamp.write_text(text.replace("code: clamp", "code: weld"), encoding="utf-8")
    message = refine_error(cell_dir, PAPER)
    assert f"clamp.yaml:{line_of(text, 'clamping:') + 1}:" in message  # the place's first line
    assert "machining_center MC has no command 'weld'" in message


def test_an_interlock_on_an_unknown_signal(cell_dir):
    pick = cell_dir / "library" / "pick.yaml"
    pick.write_text(pick.read_text(encoding="utf-8").replace('"{at.owner}.part_present"',
                                                             '"{at.owner}.door_open"'), encoding="utf-8")
    message = refine_error(cell_dir, PAPER)
    assert "pick.yaml:" in message and "reports no signal 'door_open'" in message


def test_positional_cycle_is_rejected_by_the_loader(tmp_path):
    text = PAPER.replace("from: S32, to: S41", "from: S32, to: S12")
    with pytest.raises(InputError) as caught:
        load_cell(write_cell(tmp_path, text))
    assert "a cycle in the positional states" in str(caught.value)


@pytest.mark.parametrize("command", ["design", "check", "graph"])
def test_command_line_exits_2_with_one_line(command, cell_dir, capsys):
    cell = write_cell(cell_dir, PAPER.replace("subtask: process,", "subtask: weld,"))
    argv = {"design": ["design", str(cell), "-o", str(cell_dir / "out")],
            "check": ["check", str(cell)],
            "graph": ["graph", str(cell), "--level", "detailed", "-o", str(cell_dir / "x.svg")]}[command]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "cell.yaml:" in err and "unknown subtask 'weld'" in err


@pytest.mark.parametrize(
    ("bus", "expected"),
    [("bus: {bitrate: 2000000}", "bitrate 2000000 outside 0..1000000"),
     ("bus: {bitrate: -1}", "bitrate -1 outside"),
     ("bus: {bitrate: fast}", "expected an integer"),
     ("bus: {speed: 500000}", "speed")],
)
def test_a_bad_bus_names_the_file_and_line(cell_dir, capsys, bus: str, expected: str) -> None:
    text = PAPER.replace("\nmachines:", f"\n{bus}\nmachines:", 1)
    path = write_cell(cell_dir, text)
    with pytest.raises(InputError) as caught:
        load_cell(path)
    message = str(caught.value)
    assert expected in message and "cell.yaml" in message and "\n" not in message
    assert f":{line_of(text, bus)}" in message
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and "\n" not in err and "Traceback" not in err


def test_the_bus_bitrate_is_read_and_zero_is_an_ideal_wire(cell_dir) -> None:
    assert load_cell(write_cell(cell_dir, PAPER)).bus.bitrate == 500_000
    text = PAPER.replace("\nmachines:", "\nbus: {bitrate: 0}\nmachines:", 1)
    assert load_cell(write_cell(cell_dir, text)).bus.bitrate == 0
