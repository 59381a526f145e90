"""A bad command line is one line on stderr naming the command and what is wrong, and exit 2.

Why: every other bad input is one line and exit 2; argparse's own error is the usage and then the
error, which a script that runs plcnet and logs its first line of stderr would lose.
"""

from __future__ import annotations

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
