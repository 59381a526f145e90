"""A test's own fault injector on controllers' ports (`inject_port_faults`) puts what it did on
record (`/can/fate`), and `replay --verify` of the run passes on python-can's virtual bus, where
each drain must read exactly the frames the wire carried since the last one, in order."""

from __future__ import annotations

from pathlib import Path

import pytest

from plcnet.rulebook import load
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.runtime.plan import plan_for_design
from plcnet.runtime.replay import verify_recording
from plcnet.testing.faulty_bus import inject_port_faults
from plcnet.testing.tamper import tamper
from plcnet.trace.reader import TraceReader
from plcnet.trace.records import FrameFate

CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int]]:
    plan = plan_for_design(load(CELL).design)
    path = tmp_path_factory.mktemp("port-faults") / "faulty.mcap"
    with CellRun(plan, clock="sim") as run:  # the virtual bus: reads matched exactly, in order
        buses = [inject_port_faults(run.controllers[name], drop=0.05, duplicate=0.05, corrupt=0.05, seed=4)
                 for name in ("system", "R", "MC")]
        with open_recording(run, path, None, "sim") as recording:
            assert recording is not None
            for bus in buses:
                bus.record_fates(recording.recorder.write, run.scheduler.now)
            run.run(workpieces=1, until=120.0)
            run.hold_and_stop()
            recording.finish(run)
    done: dict[str, int] = {}
    for bus in buses:
        for kind, n in bus.faults.items():
            done[kind] = done.get(kind, 0) + n
    return path, done


def test_the_faulty_ports_run_verifies_with_its_fates(recorded: tuple[Path, dict[str, int]]) -> None:
    path, done = recorded
    fates = [r for r in TraceReader(path).records(FrameFate) if isinstance(r, FrameFate)]
    kinds = [f.fate for f in fates]
    assert (kinds.count("lost"), kinds.count("duplicated"), kinds.count("corrupted")) == (
        done["dropped"], done["duplicated"], done["corrupted"])
    assert min(done.values()) > 0
    report = verify_recording(path)
    assert report.ok, report.lines()
    assert report.exact and report.views.fates == len(fates)


def test_a_copy_said_lost_is_a_divergence_on_the_virtual_bus(recorded: tuple[Path, dict[str, int]],
                                                             tmp_path: Path) -> None:
    path, _ = recorded
    copy = tmp_path / "copy-lost.mcap"
    done = tamper(path, copy, FrameFate.TOPIC.topic, lambda m: {**m, "fate": "lost", "at": None},
                  where=lambda m: m["fate"] == "duplicated" and m["node"] == "system")
    report = verify_recording(copy)
    assert not report.ok
    line = report.lines()[0]
    # The frame, read twice after its send, is on the wire for nobody now: the first drain that
    # read it finds a frame nothing put on the wire since its last.
    assert "/control/inputs: expected no more frames" in line, line
    assert float(line.split(" t=")[1].split(" s ")[0]) >= done.time_ns / 1e9 - 1e-9
