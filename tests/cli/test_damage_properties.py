"""Seeded, bounded properties of damaged input: a cell file changed anywhere (a line gone or
doubled, a value replaced by another type, a stray byte, a cut) loads or is one line naming the
file; a recording cut, bit-flipped or zeroed anywhere is summarised, or is one line naming it."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pytest import CaptureFixture

from plcnet.cell import parse_cell
from plcnet.cli import main
from plcnet.errors import InputError
from plcnet.rulebook import checked

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "cells" / "library"
CELL_TEXT = (ROOT / "cells" / "robot_cell.yaml").read_text()
LINES = CELL_TEXT.splitlines(keepends=True)
ODD_VALUES = [".nan", "-.inf", "[1, 2]", "{}", "{a: 1}", "''", "~", "-1", "0", "99999999999999999999",
              "1e400", "ZZ9", "S11", "MC", "load", "yes", "*nowhere", "&a [*a]", "\t", "'\x00'", "é"]
SETTINGS = settings(max_examples=60, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


@st.composite
def damaged_cells(draw: st.DrawFn) -> str:
    line = draw(st.integers(0, len(LINES) - 1))
    kind = draw(st.sampled_from(["drop", "double", "value", "byte", "cut"]))
    lines = list(LINES)
    if kind == "drop":
        del lines[line]
    elif kind == "double":
        lines.insert(line, lines[line])
    elif kind == "value":
        key, colon, _ = lines[line].partition(": ")
        if colon:
            lines[line] = f"{key}: {draw(st.sampled_from(ODD_VALUES))}\n"
    text = "".join(lines)
    position = draw(st.integers(0, len(text)))
    if kind == "byte":
        stray = draw(st.sampled_from(["\x00", "\t", "\x1b", "\ufeff", "\udcff"]))
        text = text[:position] + stray + text[position:]
    elif kind == "cut":
        text = text[:position]
    return text


@SETTINGS
@given(damaged_cells())
def test_a_damaged_cell_loads_or_is_one_line_naming_the_file(text: str) -> None:
    try:
        checked(parse_cell(text, "cell.yaml"), LIBRARY)
    except InputError as exc:
        message = str(exc)
        assert message.startswith("cell.yaml") and "\n" not in message, message


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    path = tmp_path_factory.mktemp("damage") / "run.mcap"
    assert main(["run", str(ROOT / "cells" / "robot_cell.yaml"), "--clock", "sim", "--workpieces", "1",
                 "--quiet", "--record", str(path)]) == 0
    return path.read_bytes()


@st.composite
def damage(draw: st.DrawFn, size: int) -> tuple[str, int, int]:
    kind = draw(st.sampled_from(["cut", "flip", "zeros"]))
    return kind, draw(st.integers(0, size - 1)), draw(st.integers(1, 4096))


@SETTINGS.__class__(SETTINGS, max_examples=25)
@given(data=st.data())
def test_a_damaged_recording_is_read_or_one_line_naming_it(
    recording: bytes, tmp_path: Path, capsys: CaptureFixture[str], data: st.DataObject
) -> None:
    kind, at, length = data.draw(damage(len(recording)))
    damaged = bytearray(recording)
    if kind == "cut":
        del damaged[at:]
    elif kind == "flip":
        damaged[at] ^= 1 << (length % 8)
    else:
        damaged[at:at + length] = bytes(len(damaged[at:at + length]))
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(damaged))
    capsys.readouterr()
    code = main(["trace", str(path)])
    err = capsys.readouterr().err
    assert code in (0, 1, 2), err
    if code:
        assert err.count("\n") == 1 and str(path) in err, err
    if kind == "cut" and code == 1:
        assert "cut at byte" in err


def test_a_changed_attachment_is_damage_not_another_cell(
    recording: bytes, tmp_path: Path, capsys: CaptureFixture[str]
) -> None:
    """The attached cell file with one timing changed: its record's CRC says so (mcap's reader
    checks no attachment CRC, and the replay rebuilt the cell from whatever the file held)."""
    assert recording.count(b"carry_s: 1.0}") == 2  # CV1's and CV2's, in the cell file attached as it is
    path = tmp_path / "changed.mcap"
    path.write_bytes(recording.replace(b"carry_s: 1.0}", b"carry_s: 9.0}", 1))
    for argv in (["trace", str(path)], ["replay", str(path), "--verify"]):
        capsys.readouterr()
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.endswith(": attachment 'cells/robot_cell.yaml' fails its CRC\n"), err
        assert err.count("\n") == 1 and f"{path}: corrupt record at byte " in err
