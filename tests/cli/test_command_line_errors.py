"""A bad command line is one line on stderr naming the command and what is wrong, and exit 2.

Why: every other bad input is one line and exit 2; argparse's own error is the usage and then the
error, which a script that runs plcnet and logs its first line of stderr would lose.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from plcnet.cli import main

CELL = "cells/robot_cell.yaml"


@pytest.mark.parametrize(("argv", "says"), [
    (["run"], "plcnet run: the following arguments are required: cell"),
    (["run", CELL, "--clock", "moon"], "plcnet run: argument --clock: invalid choice: 'moon'"),
    (["fuzz", CELL, "--seeds", "x"], "plcnet fuzz: argument --seeds: invalid int value: 'x'"),
    (["replay"], "plcnet replay: the following arguments are required: FILE"),
    (["frobnicate"], "plcnet: argument COMMAND: invalid choice: 'frobnicate'"),
    (["run", CELL, "--bogus"], "plcnet: unrecognized arguments: --bogus"),
])
def test_a_bad_command_line_is_one_line_and_exit_2(
    argv: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(says), err
    assert err.rstrip().endswith("--help)")


def test_help_still_prints_the_usage(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stopped:
        main(["run", "--help"])
    assert stopped.value.code == 0
    assert capsys.readouterr().out.startswith("usage: plcnet run")


@pytest.mark.parametrize(("argv", "says"), [
    (["--emulate", ","], "--emulate ',' names no machine"),
    (["--node", "system", "--node", "system", "--duration", "1"], "--node system given twice"),
    (["--emulate", "R,CV1,R"], "--emulate names R twice"),
    (["--record", "x.mcap", "--no-record"], "--record x.mcap and --no-record contradict each other"),
    (["--node", "R"], "--clock sim with no machine here needs --duration"),
    (["--duration", "nan"], "--duration nan: must be a number of seconds, 0 or more"),
    (["--record", "/dev/full"], "/dev/full: cannot write the recording: No space left on device"),
    (["--record", "{file}/x.mcap"], "cannot write the recording: {file} is a file, not a folder"),
])
def test_a_run_that_cannot_do_what_it_is_asked_says_so_in_one_line(
    argv: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before anything runs: a simulated run with no machine would never end, a recording that
    cannot be written is refused (a full disk, a file where its folder must be), not an internal
    error."""
    file = tmp_path / "a-file"
    file.write_text("")
    argv = [arg.replace("{file}", str(file)) for arg in argv]
    assert main(["run", CELL, "--clock", "sim", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says.replace("{file}", str(file)) in err[0], err
