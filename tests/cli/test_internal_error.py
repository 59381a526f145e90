"""A bug is not the user's mistake: exit 3 and one "internal error" line, the traceback on --debug."""

from __future__ import annotations

from pathlib import Path

import pytest

import plcnet.cli.tables as tables
from plcnet.cli import main
from plcnet.errors import EngineError, InputError, InternalError

TABLE1 = Path(__file__).resolve().parents[2] / "cells" / "paper" / "table1.yaml"


def broken(args: object) -> int:
    raise EngineError("net x: transition 't' is not fireable in marking {a}")


@pytest.mark.parametrize("debug", [False, True])
def test_an_internal_error_is_exit_3_with_the_traceback_only_on_debug(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], debug: bool
) -> None:
    monkeypatch.setattr(tables, "run", broken)
    code = main([*(["--debug"] if debug else []), "tables", str(TABLE1)])
    err = capsys.readouterr().err
    assert code == 3
    first = err.splitlines()[0]
    assert first.startswith("plcnet tables: internal error: EngineError: net x: transition 't'")
    assert ("Traceback (most recent call last)" in err) is debug
    if not debug:
        assert err.count("\n") == 1


def test_any_exception_escaping_a_command_is_an_internal_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def crash(args: object) -> int:
        return {}["missing"]

    monkeypatch.setattr(tables, "run", crash)
    monkeypatch.setenv("PLCNET_DEBUG", "1")
    assert main(["tables", str(TABLE1)]) == 3
    err = capsys.readouterr().err
    assert "internal error: KeyError" in err and "Traceback" in err


def test_an_internal_error_is_no_input_error() -> None:
    assert issubclass(EngineError, InternalError) and not issubclass(InternalError, InputError)
