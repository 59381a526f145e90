"""`plcnet replay --verify` of a rotated recording (`plcnet run --record X --record-rotate T`).

Why: a daemon's recording is cut into parts so old ones can go; each part must still prove what
the controllers did (re-executed from the `/snapshot` it begins with), and the parts together
must prove the whole run (each snapshot where the part before ended). What does not belong to a
chain (a part missing, a part of another run, a part out of its place) must be said in one line.
"""

from __future__ import annotations

import random
import shutil
from pathlib import Path

import pytest
from rotated_runs import CELL, fast_cell, relabel

from plcnet.cli import main
from plcnet.runtime.replay import verify_recording
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import Snapshot
from plcnet.trace.replay import RecordedRun


def _parts(folder: Path) -> list[Path]:
    return sorted(folder.glob("run-*.mcap"))


@pytest.fixture(scope="module")
def sim_parts(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two workpieces on the simulated clock (13.5 s of run time), a new part every 5 s."""
    folder = tmp_path_factory.mktemp("rotated-sim")
    code = main(["run", str(CELL), "--clock", "sim", "--workpieces", "2", "--record",
                 str(folder / "run.mcap"), "--record-rotate", "5s", "--quiet"])
    assert code == 0
    parts = _parts(folder)
    assert [p.name for p in parts] == ["run-0001.mcap", "run-0002.mcap", "run-0003.mcap"]
    return parts


def _stderr_line(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_every_part_after_the_first_begins_with_a_snapshot(sim_parts: list[Path]) -> None:
    for number, part in enumerate(sim_parts, start=1):
        assert RecordedRun(part).part == number
        snapshots = list(TraceReader(part).records(Snapshot))
        assert len(snapshots) == (0 if number == 1 else 1)
        if snapshots:
            assert set(snapshots[0].controllers) == {"system", "CV1", "R", "MC", "CV2"}


@pytest.mark.parametrize("index", [0, 1, 2])
def test_each_part_verifies_alone(
    sim_parts: list[Path], index: int, capsys: pytest.CaptureFixture[str]
) -> None:
    part = sim_parts[index]
    assert main(["replay", "--verify", str(part)]) == 0
    out = capsys.readouterr().out
    assert f"{part}: " in out and "match the recording" in out
    report = verify_recording(part)
    assert report.ok
    assert sum(c.firings for c in report.counts.values()) > 0  # the part did work, and it was compared
    assert all(c.heartbeats > 0 for c in report.counts.values())


@pytest.mark.parametrize("given", ["folder", "list", "shuffled list"])
def test_the_parts_verify_as_a_chain(
    sim_parts: list[Path], given: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """A folder, or the parts named in any order: the chain is in the order of the part numbers."""
    files = [str(p) for p in sim_parts]
    if given == "shuffled list":
        random.Random(3).shuffle(files)
        assert files != sorted(files)
    args = [str(sim_parts[0].parent)] if given == "folder" else files
    assert main(["replay", "--verify", *args]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-1].startswith("chain of 3 file(s), parts 1..3") and "2 snapshot(s)" in out[-1]
    verified = [line.split(":")[0] for line in out[:-1] if "match the recording" in line]
    assert verified == [str(p) for p in sim_parts]


def test_a_missing_part_is_a_gap(sim_parts: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", "--verify", str(sim_parts[0]), str(sim_parts[2])]) == 1
    line = _stderr_line(capsys)
    assert "part(s) 2 " in line and "missing between parts 1 and 3" in line


def test_a_folder_with_a_part_missing_is_a_gap(
    sim_parts: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for part in (sim_parts[0], sim_parts[2]):
        shutil.copyfile(part, tmp_path / part.name)
    assert main(["replay", "--verify", str(tmp_path)]) == 1
    assert "part(s) 2 " in _stderr_line(capsys)


def test_a_part_out_of_its_place_is_caught_at_its_snapshot(
    sim_parts: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Parts 2 and 3 labelled each as the other: the part said to follow part 1 does not begin
    where part 1 ended."""
    swapped_2, swapped_3 = tmp_path / "run-0002.mcap", tmp_path / "run-0003.mcap"
    relabel(sim_parts[2], swapped_2, "2")
    relabel(sim_parts[1], swapped_3, "3")
    shutil.copyfile(sim_parts[0], tmp_path / "run-0001.mcap")
    snapshot_ns = next(iter(TraceReader(swapped_2).records(Snapshot))).time_ns
    capsys.readouterr()
    assert main(["replay", "--verify", str(tmp_path)]) == 1
    line = _stderr_line(capsys)
    assert line.startswith(f"plcnet replay: {swapped_2}: divergence at t={snapshot_ns / 1e9:.6f} s ")
    assert "/snapshot" in line and "where part 1's replay ended" in line


def test_a_part_of_another_run_is_refused(
    sim_parts: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other.mcap"
    assert main(["run", str(CELL), "--clock", "sim", "--workpieces", "1", "--record", str(other),
                 "--record-rotate", "5s", "--quiet"]) == 0
    stranger = tmp_path / "other-0002.mcap"
    capsys.readouterr()
    code = main(["replay", "--verify", str(sim_parts[0]), str(stranger), str(sim_parts[2])])
    assert code == 2
    line = _stderr_line(capsys)
    assert str(stranger) in line and "not a part of the run" in line and str(sim_parts[0]) in line


def test_a_part_given_twice_is_refused(sim_parts: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", "--verify", str(sim_parts[0]), str(sim_parts[1]), str(sim_parts[1])]) == 2
    line = _stderr_line(capsys)
    assert str(sim_parts[1]) in line and "part 2 again" in line


def test_a_real_clock_rotated_recording_verifies_part_by_part_and_as_a_chain(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cell = fast_cell(tmp_path)
    code = main(["run", str(cell), "--clock", "real", "--workpieces", "0", "--duration", "3.6",
                 "--record", str(tmp_path / "run.mcap"), "--record-rotate", "1s", "--quiet"])
    # 1: the cell held (a loaded host can delay heartbeats past the silence limit); the
    # recording of a hold verifies as well as that of a run that went on.
    assert code in (0, 1)
    parts = _parts(tmp_path)
    assert len(parts) >= 3
    assert RecordedRun(parts[0]).clock == "real"
    firings = 0
    for index, part in enumerate(parts):
        report = verify_recording(part)
        assert report.ok, report.lines()
        # The last part runs from its rotation to the end of the run: a few scans, maybe shorter
        # than a heartbeat period (seen: 20 ms), so it need not hold every controller's heartbeat.
        if index < len(parts) - 1:
            assert all(c.heartbeats > 0 for c in report.counts.values())
        firings += sum(c.firings for c in report.counts.values())
    assert firings > 0
    capsys.readouterr()
    assert main(["replay", "--verify", *map(str, parts)]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith(f"chain of {len(parts)} file(s), parts 1..{len(parts)}")
