"""What `plcnet run` and `plcnet replay --verify` print says what it counts, in the same words,
and every subcommand's --help describes it."""

from __future__ import annotations

import re
from collections import Counter, defaultdict
from pathlib import Path

import pytest

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.control.plan import Via
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.status import summary_lines
from plcnet.trace.reader import TraceReader

CELL = Path("cells/robot_cell.yaml")
GLOBAL_LINE = re.compile(r"^  global firings (\d+) \(coordinator (\d+), direct (\d+)\)$", re.M)


def rounds_on_record(path: Path) -> Counter[str]:
    """Each global transition's firings, once per firing: the most parts any participant fired."""
    parts: defaultdict[str, Counter[str]] = defaultdict(Counter)
    for message in TraceReader(path).messages(["/net/firings"]):
        if message.data["global"]:
            parts[message.data["global"]][message.data["controller"]] += 1
    return Counter({gid: max(counts.values()) for gid, counts in parts.items()})


def test_the_run_summary_counts_each_global_firing_once_and_says_what_scans_are(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
):
    record = tmp_path / "one.mcap"
    code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "1", "--bus", "virtual:wording",
                 "--record", str(record)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "cell robot_cell: 1 workpiece out in " in out and "workpieces" not in out.splitlines()[0]
    (total, coordinator, direct), = [tuple(map(int, m)) for m in GLOBAL_LINE.findall(out)]
    via = {g.gid: g.via for g in plan_for_cell(load_cell(CELL)).globals}
    rounds = rounds_on_record(record)
    assert coordinator == sum(n for gid, n in rounds.items() if via[gid] is Via.COORDINATOR) > 0
    assert direct == sum(n for gid, n in rounds.items() if via[gid] is not Via.COORDINATOR) > 0
    assert total == coordinator + direct == sum(rounds.values())
    # Far fewer than once per participant.
    parts = sum(1 for m in TraceReader(record).messages(["/net/firings"]) if m.data["global"])
    assert parts > total
    assert "  scans (event-driven: cycles with work), scan lateness and overruns per controller:" in out

    code = main(["replay", str(record), "--verify"])
    verified = capsys.readouterr().out
    assert code == 0, verified
    assert re.search(r": \d+ scans \(cycles with work\), \d+ frames sent byte for byte, "
                     r"\d+ heartbeat states, \d+ events, \d+ firings match the recording$", verified.strip())


@pytest.mark.parametrize(
    ("clock", "event_driven", "header"),
    [
        ("sim", True, "scans (event-driven: cycles with work)"),
        ("sim", False, "scans"),
        ("real", True, "scans"),
    ],
)
def test_the_scan_header_says_whether_scans_are_event_driven(clock: str, event_driven: bool, header: str):
    plan = plan_for_cell(load_cell(CELL))
    with CellRun(plan, bus=f"virtual:header-{clock}-{event_driven}", clock=clock,
                 event_driven=event_driven) as run:
        lines = summary_lines(run, 0.0)
    assert lines[0].startswith("cell robot_cell: 0 workpieces out in ")
    assert f"  {header}, scan lateness and overruns per controller:" in lines
    assert "global firings 0 (coordinator 0, direct 0)" in "\n".join(lines)


@pytest.mark.parametrize(
    ("command", "words"),
    [
        ("fire", "play a firing sequence by hand"),
        ("tables", "Table 1 notation"),
        ("dbc", "the cell's DBC file"),
        ("emulate", "run a cell's emulated machines alone"),
        ("run", "the cell's controllers"),
    ],
)
def test_every_subcommand_help_describes_it(command: str, words: str, capsys: pytest.CaptureFixture[str]):
    with pytest.raises(SystemExit) as stopped:
        main([command, "--help"])
    assert stopped.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert words in text


def test_run_clock_has_a_help_text(capsys: pytest.CaptureFixture[str]):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--clock {real,sim} real: scans at their cycle in real time (default); sim: simulated time" in text


def test_a_run_without_the_machines_does_not_count_workpieces_it_cannot_see() -> None:
    """`plcnet run --node system` (the machines emulated elsewhere) printed "0 workpieces out"."""
    plan = plan_for_cell(load_cell(CELL))
    with CellRun(plan, bus="virtual:wording-no-plant", clock="sim", nodes=["system"], emulate=()) as run:
        first = summary_lines(run, 0.0)[0]
    assert first.startswith("cell robot_cell: ran 0.00 s of sim time"), first
    assert "workpieces are counted where the machines run" in first and "0 workpieces out" not in first
