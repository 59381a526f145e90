"""`plcnet keys`, `--keys` on run and replay: owner-only key files, never recorded, MACs verified."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from plcnet.cli import main

CELL = "cells/robot_cell.yaml"


@pytest.fixture(scope="module")
def keyed(tmp_path_factory) -> dict[str, Path]:
    """A key file, and a recorded sim run of the robot cell made with it."""
    folder = tmp_path_factory.mktemp("keys")
    key, record = folder / "cell.key", folder / "secured.mcap"
    assert main(["keys", CELL, "-o", str(key)]) == 0
    assert main(["run", CELL, "--clock", "sim", "--workpieces", "1", "--keys", str(key),
                 "--record", str(record), "--quiet"]) == 0
    return {"key": key, "record": record, "folder": folder}


def test_a_key_file_is_the_owners_alone_and_never_overwritten(keyed, capsys) -> None:
    key = keyed["key"]
    assert os.stat(key).st_mode & 0o777 == 0o600
    data = json.loads(key.read_text())
    assert data["cell"] == "robot_cell" and len(bytes.fromhex(data["key"])) == 16
    capsys.readouterr()
    assert main(["keys", CELL, "-o", str(key)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "never overwritten" in err and str(key) in err


def test_a_key_file_others_can_read_or_of_another_cell_is_refused(keyed, capsys) -> None:
    open_key = keyed["folder"] / "open.key"
    open_key.write_text(keyed["key"].read_text())
    open_key.chmod(0o644)
    capsys.readouterr()
    assert main(["run", CELL, "--clock", "sim", "--keys", str(open_key), "--no-record"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "open to others (mode 644)" in err and str(open_key) in err
    other = keyed["folder"] / "other.key"
    assert main(["keys", "cells/two_robot_cell.yaml", "-o", str(other)]) == 0
    capsys.readouterr()
    assert main(["run", CELL, "--clock", "sim", "--keys", str(other), "--no-record"]) == 2
    assert "key of cell 'two_robot_cell', not of 'robot_cell'" in capsys.readouterr().err


def test_without_keys_a_run_says_it_is_unauthenticated(capsys) -> None:
    assert main(["run", CELL, "--clock", "sim", "--workpieces", "1", "--no-record", "--quiet"]) == 0
    assert "unauthenticated" in capsys.readouterr().err


def test_the_key_is_not_in_the_recording_and_its_frames_are_secured(keyed) -> None:
    key = bytes.fromhex(json.loads(keyed["key"].read_text())["key"])
    data = keyed["record"].read_bytes()
    assert key not in data and key.hex().encode() not in data and key.hex().upper().encode() not in data
    from plcnet.trace.reader import TraceReader

    frames = list(TraceReader(keyed["record"]).frames())
    assert frames and all(f.is_fd and len(f.data) in (16, 20) for f in frames)


def test_replay_checks_the_macs_with_the_key_and_says_when_it_cannot(keyed, capsys) -> None:
    record = str(keyed["record"])
    capsys.readouterr()
    assert main(["replay", record, "--keys", str(keyed["key"])]) == 0
    out = capsys.readouterr().out
    assert "MACs of the frames sent checked with the key" in out and "match the recording" in out
    assert main(["replay", record]) == 0
    out = capsys.readouterr().out
    assert "MAC checks skipped (no --keys)" in out and "match the recording" in out
    wrong = keyed["folder"] / "wrong.key"
    assert main(["keys", CELL, "-o", str(wrong)]) == 0
    capsys.readouterr()
    assert main(["replay", record, "--keys", str(wrong)]) == 1  # its MACs are not the ones recorded
    assert "divergence" in capsys.readouterr().err


def test_generated_controllers_cannot_replay_a_secured_recording(keyed, capsys) -> None:
    capsys.readouterr()
    assert main(["replay", str(keyed["record"]), "--external", "R=/bin/true"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "generated controllers speak unauthenticated frames" in err
