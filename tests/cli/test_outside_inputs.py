"""Damaged cell and net files as someone outside the project writes them: every one is one line on
stderr naming the file and the place, exit 2, never a traceback, a hang or a silently accepted value;
a net that is odd but well formed gets a verdict."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from pytest import CaptureFixture

from plcnet.cli import main
from plcnet.errors import InputError
from plcnet.yamldoc import MAX_VALUES, parse

ROOT = Path(__file__).resolve().parents[2]
CELL_TEXT = (ROOT / "cells" / "robot_cell.yaml").read_text().replace(
    "name: robot_cell\n", f"name: robot_cell\nlibrary: {ROOT / 'cells' / 'library'}\n"
)
BOMB_ANCHORS = "[" + ", ".join(
    ['&a ["x","x","x","x","x","x","x","x","x"]']
    + [f"&{b} [{', '.join(['*' + a] * 9)}]" for a, b in zip("abcdefgh", "bcdefghi", strict=True)]
) + "]"  # 9**9 values from ten short lines


def check(capsys: CaptureFixture[str], path: Path) -> tuple[int, str]:
    code = main(["check", str(path)])
    return code, capsys.readouterr().err


def write(tmp_path: Path, data: bytes | str, name: str = "cell.yaml") -> Path:
    path = tmp_path / name
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def test_the_undamaged_cell_passes(tmp_path: Path, capsys: CaptureFixture[str]) -> None:
    code, err = check(capsys, write(tmp_path, CELL_TEXT))
    assert (code, err) == (0, "")


def test_a_control_character_is_one_line_at_its_place(tmp_path: Path, capsys: CaptureFixture[str]) -> None:
    path = write(tmp_path, CELL_TEXT.replace("carries raw workpieces in", "carries r\x00w workpieces in"))
    line = next(i for i, text in enumerate(CELL_TEXT.splitlines(), 1) if "carries raw workpieces" in text)
    column = CELL_TEXT.splitlines()[line - 1].index("raw workpieces") + 2
    code, err = check(capsys, path)
    assert code == 2
    assert err == f"plcnet check: {path}:{line}:{column}: YAML error: character #x0000 is not allowed " \
                  "(control characters are not allowed)\n"


def test_a_byte_not_utf8_is_one_line_at_its_place(tmp_path: Path, capsys: CaptureFixture[str]) -> None:
    data = CELL_TEXT.replace("label: one robot", "label: \u00e4 one \udcff robot")
    path = write(tmp_path, data.encode(errors="surrogateescape"))
    line = next(i for i, text in enumerate(CELL_TEXT.splitlines(), 1) if text.startswith("label: one robot"))
    code, err = check(capsys, path)
    assert code == 2
    assert err == f"plcnet check: {path}:{line}:14: not UTF-8: byte 0xff (invalid start byte)\n"


@pytest.mark.parametrize(("tagged", "said"), [
    ("!int 4", "could not determine a constructor for the tag '!int'"),
    ("!!python/object/apply:os.getpid 4", "could not determine a constructor for the tag"),
    ('!!int "four"', "tag:yaml.org,2002:int cannot hold 'four'"),
    ('!!float "x"', "tag:yaml.org,2002:float cannot hold 'x'"),
])
def test_a_tag_the_safe_loader_cannot_make_is_one_line_at_its_place(
    tmp_path: Path, capsys: CaptureFixture[str], tagged: str, said: str
) -> None:
    assert CELL_TEXT.count("    node: 4\n") == 1
    path = write(tmp_path, CELL_TEXT.replace("    node: 4\n", f"    node: {tagged}\n"))
    line = next(i for i, text in enumerate(CELL_TEXT.splitlines(), 1) if text == "    node: 4")
    code, err = check(capsys, path)
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"plcnet check: {path}:{line}:11: {said}"), err


def test_a_merge_key_is_one_line_at_its_place(tmp_path: Path, capsys: CaptureFixture[str]) -> None:
    text = CELL_TEXT.replace("    node: 4\n", "    node: 4\n    <<: {label: merged}\n")
    code, err = check(capsys, write(tmp_path, text))
    assert code == 2 and "YAML merge keys (<<) are not supported" in err and err.count("\n") == 1, err


def test_an_empty_operation_list_names_the_file_and_line(tmp_path: Path, capsys: CaptureFixture[str]) -> None:
    head, _, _ = CELL_TEXT.partition("  operations:\n")
    path = write(tmp_path, head + "  operations: []\n")
    code, err = check(capsys, path)
    line = head.count("\n") + 1
    assert (code, err) == (2, f"plcnet check: {path}:{line}:15: the task has no operations\n")


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf", "1" + "0" * 400])
def test_a_timing_that_is_no_finite_number_is_refused(
    tmp_path: Path, capsys: CaptureFixture[str], value: str
) -> None:
    """A run with `move_s: .nan` made workpieces; one with `.inf` never ended."""
    path = write(tmp_path, CELL_TEXT.replace("move_s: 0.4", f"move_s: {value}"))
    code, err = check(capsys, path)
    assert code == 2 and err.count("\n") == 1
    assert f"{path}:" in err and ": expected a finite number, got " in err


def test_a_timing_longer_than_a_day_is_refused(tmp_path: Path, capsys: CaptureFixture[str]) -> None:
    """`retreat_s: 1.0e+30` was taken, and the run never finished."""
    text = CELL_TEXT.replace("retreat_s: 0.2", "retreat_s: 1.0e+30")
    path = write(tmp_path, text)
    code, err = check(capsys, path)
    line = text[:text.index("retreat_s: 1.0e+30")].count("\n") + 1
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"plcnet check: {path}:{line}:"), err
    assert "timing 'retreat_s' of 1e+30 s is longer than a day" in err
    assert check(capsys, write(tmp_path, CELL_TEXT.replace("retreat_s: 0.2", "retreat_s: 86400")))[0] == 0


@pytest.mark.parametrize("plan", ["drop: .nan", "delay: {p: .nan, s: 0.01}", "delay: {p: 0.01, s: .inf}",
                                  "delay: {p: 0.01, s: .nan}", "delay: {p: 0.01, s: 1" + "0" * 400 + "}"])
def test_a_fault_plan_number_that_is_no_finite_number_is_refused(
    tmp_path: Path, capsys: CaptureFixture[str], plan: str
) -> None:
    timings = "    timings: {carry_s: 1.0}\n"
    text = CELL_TEXT.replace(timings, f"{timings}    faults: {{{plan}}}\n", 1)
    code, err = check(capsys, write(tmp_path, text))
    assert code == 2 and err.count("\n") == 1
    assert "outside [0.0, " in err and "[rule fault-plan]" in err


def test_an_alias_bomb_is_refused_before_anything_walks_it(
    tmp_path: Path, capsys: CaptureFixture[str]
) -> None:
    """`node: *i` used to spell out 387 million values for its message: the command never ended."""
    text = CELL_TEXT.replace("label: one robot, one machining center, two conveyors",
                             f"label: {BOMB_ANCHORS}")
    path = write(tmp_path, text.replace("node: 3", "node: *i"))
    with pytest.raises(InputError, match=f"expand it to more than {MAX_VALUES:,} values"):
        parse(path.read_text(), str(path))
    code, err = check(capsys, path)
    assert code == 2 and err.startswith(f"plcnet check: {path}:") and err.count("\n") == 1


def test_aliases_that_expand_modestly_still_load() -> None:
    text = "a: &a [1, 2, 3]\nb: [*a, *a, *a]\n"
    assert parse(text, "x.yaml").value() == {"a": [1, 2, 3], "b": [[1, 2, 3]] * 3}


def test_an_alias_inside_itself_is_refused() -> None:
    with pytest.raises(InputError, match=r"x\.yaml:2:4: an alias that contains itself"):
        parse("name: x\na: &a [1, *a]\n", "x.yaml")


def test_a_list_where_a_number_belongs_is_named_without_building_it(
    tmp_path: Path, capsys: CaptureFixture[str]
) -> None:
    path = write(tmp_path, CELL_TEXT.replace("node: 3", "node: [3, 4]"))
    code, err = check(capsys, path)
    line = next(i for i, text in enumerate(CELL_TEXT.splitlines(), 1) if "node: 3" in text)
    assert (code, err) == (2, f"plcnet check: {path}:{line}:11: expected an integer, got a list\n")


EMPTY_PNML = """<?xml version="1.0"?>
<pnml xmlns="http://www.pnml.org/version-2009/grammar/pnml">
  <net id="n" type="http://www.pnml.org/version-2009/grammar/ptnet">{page}</net>
</pnml>
"""


@pytest.mark.parametrize(("name", "text"), [
    ("empty.pnml", EMPTY_PNML.format(page='<page id="p"/>')),
    ("no_transitions.pnml", EMPTY_PNML.format(
        page='<page id="p"><place id="a"><initialMarking><text>2</text></initialMarking></place></page>')),
    ("no_transitions.yaml", "name: x\nplaces: {a: {tokens: 1}}\ntransitions: {}\n"),
])
def test_a_net_without_transitions_gets_a_verdict(
    tmp_path: Path, capsys: CaptureFixture[str], name: str, text: str
) -> None:
    """Its invariants used to be an internal error (numpy's lexsort given no keys)."""
    path = write(tmp_path, text, name)
    code, err = check(capsys, path)
    assert (code, err) == (1, "")  # the initial marking is a deadlock


def test_an_arc_weight_no_integer_array_holds_is_refused(tmp_path: Path, capsys: CaptureFixture[str]) -> None:
    """On line 3, the transition's: its element has no children (an error there lost its line)."""
    weight = "<inscription><text>99999999999999999999</text></inscription>"
    arc = f'<arc id="x" source="a" target="t">{weight}</arc>'
    page = f'<page id="p"><place id="a"/><transition id="t"/>{arc}</page>'
    path = write(tmp_path, EMPTY_PNML.format(page=page), "heavy.pnml")
    code, err = check(capsys, path)
    assert (code, err) == (2, f"plcnet check: {path}:3: transition t: arc weight 99999999999999999999 to 'a' "
                              "(1 to 2147483647)\n")


def test_a_marking_no_integer_array_holds_is_refused(tmp_path: Path, capsys: CaptureFixture[str]) -> None:
    marking = "<initialMarking><text>4294967296</text></initialMarking>"
    page = f'<page id="p"><place id="a">{marking}</place></page>'
    path = write(tmp_path, EMPTY_PNML.format(page=page), "full.pnml")
    code, err = check(capsys, path)
    assert code == 2 and err.startswith(f"plcnet check: {path}:3: ")
    assert err.endswith("4294967296 tokens: at most 2147483647 in a place\n")


@pytest.mark.parametrize(("name", "code"), [("SIGTERM", 143), ("SIGINT", 130)])
def test_a_signal_before_the_command_takes_it_over_is_one_line(name: str, code: int) -> None:
    """The signal as it lands during the second of imports before `plcnet run` installs its
    handlers: SIGTERM used to kill it without a word, Ctrl-C to print an import's traceback."""
    script = (
        "import signal, sys, plcnet.cli as cli\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"  # as in a terminal, not a background job
        "build = cli.build_parser\n"
        f"cli.build_parser = lambda argv: (signal.raise_signal(signal.{name}), build(argv))[1]\n"
        "sys.exit(cli.main(sys.argv[1:]))\n"
    )
    argv = ["run", str(ROOT / "cells" / "robot_cell.yaml"), "--clock", "sim", "--workpieces", "1",
            "--no-record"]
    done = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True)
    assert (done.returncode, done.stderr, done.stdout) == (code, f"plcnet run: stopped by {name}\n", "")


@pytest.mark.parametrize(("name", "code"), [("SIGTERM", 143), ("SIGINT", 130)])
def test_two_signals_at_once_are_still_one_line(name: str, code: int) -> None:
    """A second Ctrl-C (or SIGTERM) while the first is being reported: it used to print two
    tracebacks. The second is sent from the first write to stderr, so it lands there every time."""
    script = (
        "import signal, sys, plcnet.cli as cli\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "class Err:\n"
        "    def __init__(self, stream): self.stream, self.sent = stream, False\n"
        "    def flush(self): self.stream.flush()\n"
        "    def write(self, text):\n"
        "        if not self.sent:\n"
        f"            self.sent = True; signal.raise_signal(signal.{name})\n"
        "        return self.stream.write(text)\n"
        "sys.stderr = Err(sys.stderr)\n"
        "build = cli.build_parser\n"
        f"cli.build_parser = lambda argv: (signal.raise_signal(signal.{name}), build(argv))[1]\n"
        "cli.console()\n"
    )
    argv = ["check", str(ROOT / "cells" / "paper" / "table1.yaml")]
    done = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True)
    assert (done.returncode, done.stderr, done.stdout) == (code, f"plcnet check: stopped by {name}\n", "")


@pytest.mark.parametrize("argv", [
    ["run", str(ROOT / "cells" / "robot_cell.yaml"), "--clock", "sim", "--no-record", "--duration", "nan"],
    ["emulate", str(ROOT / "cells" / "robot_cell.yaml"), "--no-record", "--duration", "nan"],
    ["fuzz", str(ROOT / "cells" / "robot_cell.yaml"), "--minutes", "nan"],
])
def test_a_nan_time_limit_is_refused(capsys: CaptureFixture[str], argv: list[str]) -> None:
    """`--duration nan` ran `run` for its workpieces and `emulate` for ever; `--minutes nan` fuzzed
    for ever."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and " nan: must " in err
