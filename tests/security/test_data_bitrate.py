"""The cell file's CAN FD data bit rate, `bus: {data_bitrate: N}`: read and checked; the simulated
wire times a secured cell's FD frames' data phase at it (bit rate switch), the replay re-executes
them byte for byte, and the python-can interfaces that take a data bit rate are given it."""

from __future__ import annotations

from pathlib import Path

import pytest

from plcnet.cell import load_cell
from plcnet.cli import main
from plcnet.errors import InputError
from plcnet.fieldbus.bits import frame_duration
from plcnet.fieldbus.bus import fd_options
from plcnet.fieldbus.simbus import WireFrame
from plcnet.runtime import cellrun, recording
from plcnet.runtime.cellrun import CellRun
from plcnet.runtime.launch import open_recording
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.replay import verify_recording

CELL = Path("cells/robot_cell.yaml")
KEY = bytes(range(16))
DATA_BITRATE = 2_000_000


def _cell_file(folder: Path, bus: str) -> tuple[Path, str]:
    """The paper's cell with `bus`, in `folder` (its library where the paper's is)."""
    library = (CELL.parent / "library").resolve()
    text = CELL.read_text(encoding="utf-8").replace(
        "\nmachines:", f"\n{bus}\nlibrary: {library}\nmachines:", 1)
    path = folder / "cell.yaml"
    path.write_text(text, encoding="utf-8")
    return path, text


@pytest.mark.parametrize(
    ("bus", "expected"),
    [("bus: {data_bitrate: 250000}", "data_bitrate 250000 outside 500000..8000000"),
     ("bus: {bitrate: 1000000, data_bitrate: 9000000}", "data_bitrate 9000000 outside 1000000..8000000"),
     ("bus: {bitrate: 0, data_bitrate: 2000000}", "data_bitrate needs a bitrate"),
     ("bus: {data_bitrate: fast}", "expected an integer")],
)
def test_a_bad_data_bitrate_is_one_line_naming_the_file_and_line(tmp_path, capsys, bus: str,
                                                                  expected: str) -> None:
    path, text = _cell_file(tmp_path, bus)
    with pytest.raises(InputError) as caught:
        load_cell(path)
    line = next(i for i, row in enumerate(text.splitlines(), start=1) if row == bus)
    assert expected in str(caught.value) and f"cell.yaml:{line}" in str(caught.value)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and "\n" not in err and "Traceback" not in err


def _secured_run(path: Path, record: Path | None = None) -> dict:
    """One workpiece of the secured cell on its simulated wire: each frame and its wire time."""
    plan = plan_for_cell(load_cell(path))
    frames: list[WireFrame] = []
    with CellRun(plan, bus=None, clock="sim", key=KEY) as run, \
            open_recording(run, record, None, "sim") as recording:
        assert run.sim_wire is not None
        run.sim_wire.on_arrival.append(frames.append)
        run.run(workpieces=1, until=60.0)
        run.hold_and_stop()
        if recording is not None:
            recording.finish(run)
        return {"cell": plan.cell, "frames": frames, "out": run.workpieces_out, "sim_s": run.scheduler.now(),
                "busy_s": run.sim_wire.stats.busy_s,
                "firings": [(f.node, f.transition, f.gid) for f in run.log.firings]}


def test_the_wire_times_the_data_phase_at_the_cells_data_bitrate(tmp_path) -> None:
    (tmp_path / "nominal").mkdir()
    (tmp_path / "fd").mkdir()
    nominal = _secured_run(_cell_file(tmp_path / "nominal", "bus: {bitrate: 500000}")[0])
    fd_cell = _cell_file(tmp_path / "fd", f"bus: {{bitrate: 500000, data_bitrate: {DATA_BITRATE}}}")[0]
    record = tmp_path / "fd.mcap"
    fd = _secured_run(fd_cell, record)
    assert fd["cell"].bus.data_bitrate == DATA_BITRATE and nominal["cell"].bus.data_bitrate is None
    assert fd["out"] == nominal["out"] == 1 and fd["firings"] == nominal["firings"]
    assert all(f.is_fd and not f.bitrate_switch for f in nominal["frames"])
    assert all(f.is_fd and f.bitrate_switch for f in fd["frames"])
    for frame in fd["frames"]:  # its arbitration at 500 kbit/s, its data phase at 2 Mbit/s
        assert frame.busy_s == pytest.approx(frame_duration(frame, 500_000, DATA_BITRATE))
        assert frame.busy_s < 0.6 * frame_duration(frame, 500_000)
    for frame in nominal["frames"]:
        assert frame.busy_s == pytest.approx(frame_duration(frame, 500_000))
    assert len(fd["frames"]) == len(nominal["frames"])
    assert fd["busy_s"] < 0.5 * nominal["busy_s"]  # the bus load the data phase saves
    report = verify_recording(record, key=KEY)  # the switching frames re-executed byte for byte
    assert report.divergence is None and sum(c.firings for c in report.counts.values()) == len(fd["firings"])


def test_the_buses_that_take_a_data_bitrate_are_given_the_cells(monkeypatch, tmp_path) -> None:
    assert fd_options("vector:0", DATA_BITRATE) == {"fd": True, "data_bitrate": DATA_BITRATE}
    assert fd_options("kvaser:0", DATA_BITRATE) == {"fd": True, "data_bitrate": DATA_BITRATE}
    assert fd_options("nixnet:CAN1", DATA_BITRATE) == {"fd": True, "fd_bitrate": DATA_BITRATE}
    assert fd_options("socketcan:vcan0", DATA_BITRATE) == {}  # the kernel's: `ip link ... dbitrate`
    assert fd_options("virtual:x", DATA_BITRATE) == {} and fd_options("vector:0", None) == {}
    opened: list[tuple[str | None, dict]] = []
    real_open = cellrun.open_bus

    def fake_open(spec: str | None = None, **kwargs: object):  # a kvaser card that is a virtual bus
        opened.append((spec, dict(kwargs)))
        return real_open("virtual:data-bitrate")

    monkeypatch.setattr(cellrun, "open_bus", fake_open)
    monkeypatch.setattr(recording, "open_monitor", fake_open)  # the recording's, for nodes elsewhere
    fd_cell = _cell_file(tmp_path, f"bus: {{data_bitrate: {DATA_BITRATE}}}")[0]
    plan = plan_for_cell(load_cell(fd_cell))
    with CellRun(plan, bus="kvaser:0", clock="real", emulate=()) as run:
        assert set(run.controllers) == {"system", "CV1", "R", "MC", "CV2"}
    assert len(opened) == 5
    with CellRun(plan, bus="kvaser:0", clock="real", nodes=["system"], emulate=()) as run, \
            open_recording(run, tmp_path / "monitored.mcap", "kvaser:0", "real") as monitored:
        assert monitored is not None and monitored.monitor is not None
    assert len(opened) == 7
    assert all(kwargs == {"fd": True, "data_bitrate": DATA_BITRATE} for _spec, kwargs in opened)
