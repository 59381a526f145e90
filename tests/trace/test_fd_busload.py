"""`plcnet trace`'s bus load of CAN FD frames: each frame's true wire time, its data phase at the
recording's data bit rate where it switches (the attached cell file's `bus: {data_bitrate}`), checked
against the simulated wire's own busy time on record and against `frame_duration` frame by frame."""

from __future__ import annotations

import json
import random
from pathlib import Path

import can
import pytest

from plcnet.cli import main
from plcnet.fieldbus.bits import TRAILER_BITS, _header, _payload, fd_phase_bits, frame_duration, stuff_bits
from plcnet.trace import Recorder, TraceReader
from plcnet.trace.records import CanFrame

CELL = Path("cells/robot_cell.yaml")
BITRATE, DATA_BITRATE = 500_000, 2_000_000
ROWS = (125_000, 250_000, 500_000, 1_000_000)


def _cell_file(folder: Path, bus: str) -> Path:
    """The paper's cell with `bus`, in `folder` (its library where the paper's is)."""
    library = (CELL.parent / "library").resolve()
    text = CELL.read_text(encoding="utf-8")
    text = text.replace("\nmachines:", f"\n{bus}\nlibrary: {library}\nmachines:", 1)
    path = folder / "cell.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def _trace(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["trace", *argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def secured(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One workpiece of the secured paper cell, recorded on its simulated wire at 500 kbit/s: with
    `data_bitrate: 2000000` ("fd") and without ("nominal")."""
    runs = {}
    for name, bus in (("fd", f"bus: {{bitrate: {BITRATE}, data_bitrate: {DATA_BITRATE}}}"),
                      ("nominal", f"bus: {{bitrate: {BITRATE}}}")):
        folder = tmp_path_factory.mktemp(name)
        cell, keys, record = _cell_file(folder, bus), folder / "keys.json", folder / "run.mcap"
        assert main(["keys", str(cell), "-o", str(keys)]) == 0
        assert main(["run", str(cell), "--clock", "sim", "--workpieces", "1", "--keys", str(keys),
                     "--record", str(record), "--no-retain", "--quiet"]) == 0
        runs[name] = record
    return runs


def _frames(record: Path) -> list[can.Message]:
    return [r.frame.to_message() for r in TraceReader(str(record)).records(CanFrame)]


@pytest.mark.parametrize("name", ["fd", "nominal"])
def test_the_trace_loads_each_fd_frame_by_its_wire_time(secured: dict[str, Path], name: str,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _trace(capsys, str(secured[name]), "--json")
    assert (code, err) == (0, "")
    s = json.loads(out)
    frames = _frames(secured[name])
    switching = name == "fd"
    assert frames and all(f.is_fd and f.bitrate_switch == switching for f in frames)
    assert s["fd_frames"] == s["frames"] == len(frames)
    assert s["switching_frames"] == (len(frames) if switching else 0)
    assert (s["bitrate"], s["data_bitrate"]) == (BITRATE, DATA_BITRATE if switching else None)
    assert s["rates_from"] == f"bus: of the attached cell file {name}0/cell.yaml"  # as attached
    data_rate = DATA_BITRATE if switching else None
    for rate in ROWS:  # every row: the frames' own durations, the data phase at 2 Mbit/s
        busy = sum(frame_duration(f, rate, data_rate and max(rate, data_rate)) for f in frames)
        assert s["bus_load"][str(rate)] * s["duration_s"] == pytest.approx(busy, rel=1e-9)
    # The simulated wire timed every frame but those still on it when the run stopped.
    wire, longest = s["wire"], max(frame_duration(f, BITRATE, data_rate) for f in frames)
    assert 0 <= len(frames) - wire["frames"] <= 2
    traced = s["bus_load"][str(BITRATE)] * s["duration_s"]
    assert wire["busy_s"] - 1e-9 <= traced <= wire["busy_s"] + (len(frames) - wire["frames"]) * longest + 1e-9


def test_the_data_phase_lowers_the_load_and_the_summary_says_at_what_rate(
        secured: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    loads = {}
    for name, record in secured.items():
        code, out, _ = _trace(capsys, str(record), "--json")
        assert code == 0
        loads[name] = json.loads(out)["bus_load"][str(BITRATE)]
    assert loads["fd"] < 0.5 * loads["nominal"]
    code, out, _ = _trace(capsys, str(secured["fd"]))
    lines = out.splitlines()
    assert code == 0
    assert "  bit rates: 500 kbit/s, CAN FD data phase 2000 kbit/s (bus: of the attached cell file " \
        "fd0/cell.yaml)" in lines
    frames = len(_frames(secured["fd"]))
    assert f"  {frames} CAN FD frames, {frames} switching to the data bit rate after arbitration" in lines
    row = next(line for line in lines if line.strip().startswith("500 kbit/s"))
    assert row.endswith("the recording's bit rate") and f"{100 * loads['fd']:6.1f} %" in row


def _fd_frames(count: int, seed: int = 7) -> list[can.Message]:
    rnd = random.Random(seed)
    frames = []
    for i in range(count):
        extended = rnd.random() < 0.3
        size = rnd.choice((0, 1, 5, 8, 9, 12, 16, 17, 24, 32, 48, 64))
        data = bytes(rnd.choice((0, 255, rnd.randrange(256))) for _ in range(size))
        frames.append(can.Message(
            timestamp=1_700_000_000.0 + 0.001 * i,
            arbitration_id=rnd.randrange(1 << (29 if extended else 11)),
            is_extended_id=extended, is_fd=True, bitrate_switch=rnd.random() < 0.7,
            error_state_indicator=rnd.random() < 0.2, data=data, channel="vcan0"))
    return frames


def test_a_recording_that_does_not_say_its_data_bitrate_gets_the_nominal_rate_throughout(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    frames = _fd_frames(200)
    path = tmp_path / "logger.mcap"
    with Recorder(path, metadata={}) as recorder:  # what can_logger or another tool would leave
        for frame in frames:
            recorder.record_frame(frame, node=None)
    code, out, err = _trace(capsys, str(path), "--json")
    assert (code, err) == (0, "")
    s = json.loads(out)
    assert (s["bitrate"], s["data_bitrate"], s["fd_frames"]) == (None, None, 200)
    assert s["switching_frames"] == sum(f.bitrate_switch for f in frames) > 0
    for rate in ROWS:  # an upper bound: as if no frame switched
        busy = sum(frame_duration(f, rate) for f in frames)
        assert s["bus_load"][str(rate)] * s["duration_s"] == pytest.approx(busy, rel=1e-9)
    code, out, _ = _trace(capsys, str(path))
    assert (f"  200 CAN FD frames, {s['switching_frames']} switching bit rate to a data bit rate the "
            "recording does not say: counted at the nominal rate throughout, an upper bound") in out
    assert "  bit rates: not said (the recording names no attached cell file)" in out
    assert "the recording's bit rate" not in out


def test_a_bad_data_bitrate_in_the_attached_cell_file_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.mcap"
    cell = b"name: c\nbus: {bitrate: 500000, data_bitrate: 250000}\n"
    with Recorder(path, metadata={"cell_attachment": "cells/c.yaml"},
                  attachments=[("cells/c.yaml", "application/yaml", cell)]) as recorder:
        recorder.record_frame(_fd_frames(1)[0], node=None)
    code, out, err = _trace(capsys, str(path))
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert str(path) in err and "attachment cells/c.yaml:2:" in err and "data_bitrate 250000 outside" in err


def test_fd_phase_bits_are_the_bits_of_the_frame_as_transmitted() -> None:
    """Against the frame's bits one by one: SOF through BRS at the nominal rate with the trailer,
    ESI, DLC and data after the switch, each side's stuff bits counted on the bits, the CRC field's
    fixed stuff bits by rule."""
    for frame in _fd_frames(400, seed=11):
        header, payload = _header(frame), _payload(frame)
        arbitration, data = header[:-5], header[-5:] + payload
        nominal_stuff = stuff_bits(arbitration)
        crc_width = 17 if len(payload) <= 16 * 8 else 21
        expected = (len(arbitration) + nominal_stuff + TRAILER_BITS,
                    len(data) + stuff_bits(arbitration + data) - nominal_stuff + 4 + crc_width
                    + (crc_width + 4) // 4 + 1)
        assert fd_phase_bits(frame) == expected
        nominal, fast = expected
        assert frame_duration(frame, BITRATE, DATA_BITRATE) == pytest.approx(
            nominal / BITRATE + fast / (DATA_BITRATE if frame.bitrate_switch else BITRATE))


def test_the_recordings_own_bitrate_gets_a_row_of_its_own(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "800k.mcap"
    frames = [can.Message(timestamp=1_700_000_000.0 + 0.01 * i, arbitration_id=0x100, is_extended_id=False,
                          data=bytes(8)) for i in range(11)]
    cell = b"name: c\nbus: {bitrate: 800000}\n"
    with Recorder(path, metadata={"cell_file": "/elsewhere/cells/c.yaml"},  # found by its file name
                  attachments=[("cells/c.yaml", "application/yaml", cell)]) as rec:
        for frame in frames:
            rec.record_frame(frame, node=None)
    code, out, _ = _trace(capsys, str(path), "--json")
    s = json.loads(out)
    assert code == 0 and (s["bitrate"], s["data_bitrate"], s["fd_frames"]) == (800_000, None, 0)
    assert list(s["bus_load"]) == ["125000", "250000", "500000", "800000", "1000000"]
    assert s["bus_load"]["800000"] == pytest.approx(11 * 135 / (0.1 * 800_000))  # classic: worst case
    code, out, _ = _trace(capsys, str(path))
    assert "  bit rates: 800 kbit/s, no CAN FD data bit rate (bus: of the attached cell file " \
        "cells/c.yaml)" in out
    row = next(line for line in out.splitlines() if line.strip().startswith("800 kbit/s"))
    assert row.endswith("the recording's bit rate")
