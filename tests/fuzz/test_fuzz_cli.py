"""`plcnet fuzz` on the command line: a run from its seed, a part of its schedule, the exhaustive
patterns of one round, a failure's report and exit code, and bad input as one line, exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzz_cells import PAPER_CELL
from test_fuzz_broken_rules import act_on_repeated_fires

from plcnet.cli import main


def fuzz(capsys: pytest.CaptureFixture[str], *words: str) -> tuple[int, str, str]:
    code = main(["fuzz", *words])
    out, err = capsys.readouterr()
    return code, out, err


def test_one_seed_prints_its_schedule_and_passes(capsys, tmp_path: Path) -> None:
    code, out, err = fuzz(capsys, str(PAPER_CELL), "--seed", "3", "--workpieces", "1", "-o", str(tmp_path))
    assert (code, err) == (0, "")
    lines = out.splitlines()
    assert lines[0] == "robot_cell seed 3: 1 fault"
    assert lines[1] == "  fault [0] CV1 device frames corrupt p=0.942 at 1.140-1.521 s"  # a burst
    assert lines[2].startswith("passed every invariant and replay --verify: 1 workpieces out")
    assert lines[3].startswith("faults injected: ")


def test_keep_runs_part_of_a_window(capsys, tmp_path: Path) -> None:
    code, out, _ = fuzz(capsys, str(PAPER_CELL), "--seed", "1", "--workpieces", "1", "--keep", "0@0.5-1",
                        "-o", str(tmp_path))
    assert code == 0, out
    assert out.splitlines()[1] == "  fault [0] CV1 frames delay p=0.853, 256 ms at 4.159-4.346 s"
    code, _, err = fuzz(capsys, str(PAPER_CELL), "--seed", "1", "--keep", "0@0.5-0.2", "-o", str(tmp_path))
    assert code == 2 and "--keep '0@0.5-0.2': window '0.5-0.2' of fault 0" in err


def test_keep_none_runs_the_seed_without_its_faults(capsys, tmp_path: Path) -> None:
    code, out, _ = fuzz(capsys, str(PAPER_CELL), "--seed", "4", "--keep", "none", "--workpieces", "1",
                        "-o", str(tmp_path))
    assert code == 0
    assert out.splitlines()[0] == "robot_cell seed 4: 0 faults"
    assert "faults injected: 0" in out


def test_a_failing_seed_exits_1_with_its_reproducers(capsys, monkeypatch, tmp_path: Path) -> None:
    act_on_repeated_fires(monkeypatch)
    code, out, _ = fuzz(capsys, str(PAPER_CELL), "--seeds", "5", "--faults", "rounds", "--workpieces", "1",
                        "--no-shrink", "-o", str(tmp_path))
    assert code == 1
    assert f"reproduce: plcnet fuzz {PAPER_CELL} --seed 4 --faults rounds --workpieces 1" in out
    assert "shrunk" not in out  # (the shrinking: test_fuzz_broken_rules)
    assert "5 run(s), 1 failed" in out
    assert [p.name for p in tmp_path.glob("*.mcap")] == ["robot_cell-seed4.mcap"]


def test_exhaustive_says_how_many_patterns_a_round_has(capsys) -> None:
    code, out, _ = fuzz(capsys, str(PAPER_CELL), "--exhaustive", "--round", "G1", "--workpieces", "1")
    assert code == 0
    assert "robot_cell G1: 8 patterns of its round" in out
    assert "8 passed" in out


@pytest.mark.parametrize(("words", "message"), [
    (["--faults", "storm"], "--faults 'storm': expected one of mixed"),
    (["--keep", "1"], "--keep needs --seed"),
    (["--seed", "0", "--keep", "x"], "--keep 'x': expected fault numbers"),
    (["--seed", "0", "--keep", "9"], "--keep: fault 9 is not in the schedule"),
    (["--seeds", "0"], "--seeds 0: must be at least 1"),
    (["--round", "G1"], "--round needs --exhaustive"),
    (["--exhaustive", "--round", "G42"], "--round G42: "),
])
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path: Path, words: list[str], message: str) -> None:
    code, out, err = fuzz(capsys, str(PAPER_CELL), "-o", str(tmp_path), *words)
    assert code == 2, out
    assert err.startswith("plcnet fuzz: ") and message in err, err
    assert len(err.strip().splitlines()) == 1


def test_a_missing_cell_or_none_at_all_is_bad_input(capsys, tmp_path: Path) -> None:
    code, _, err = fuzz(capsys, str(tmp_path / "nowhere.yaml"))
    assert code == 2 and "nowhere.yaml" in err and len(err.splitlines()) == 1
    code, _, err = fuzz(capsys)
    assert code == 2 and "name a cell file, or --generated" in err


def test_minutes_stops_once_the_time_is_up(capsys, tmp_path: Path) -> None:
    code, out, _ = fuzz(capsys, str(PAPER_CELL), "--minutes", "0.001", "--no-verify", "-o", str(tmp_path))
    assert code == 0
    assert out.startswith("1 run(s), 0 failed")  # the first seed starts within the minute's share
