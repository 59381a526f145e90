"""Recording `plcnet emulate`: the emulated machines' frames, states and workpieces, self-contained.

The devices' own frames come from their taps (exact scheduler time, sender known); the frames of
the controllers, which run in other processes, from a `BusMonitor`; device states from each
Status that changed; workpiece moves from the plant. The cell file, its library and the DBC files
are attached, as in a `plcnet run` recording; metadata "nodes" is empty (no controller ran here),
so `plcnet replay --verify` has nothing to re-execute, while `--bus` plays the frames back.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import can

from plcnet import __version__
from plcnet.cell.model import Cell
from plcnet.control.failure import MAX_TRACEBACK
from plcnet.devices.emulator import Emulator
from plcnet.devices.firmware import Firmware
from plcnet.fieldbus import device_node
from plcnet.fieldbus.bus import fd_options, shared_with_other_processes
from plcnet.runtime.launch import attachments
from plcnet.runtime.recording import BusMonitor, RecordingObserver
from plcnet.trace.recorder import Recorder


def emulate_recording_path(cell: Cell, folder: str | Path = "logs") -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(folder) / f"{cell.name}-emulate-{stamp}.mcap"


@contextlib.contextmanager
def open_emulator_recording(
    emulator: Emulator, path: str | Path | None, bus: str | None, clock: str
) -> Iterator[Recorder | None]:
    """Record what the emulator's machines do to `path` (None: no recording) while in the block."""
    if path is None:
        yield None
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cell = emulator.cell
    files = attachments(cell)
    metadata = {
        "cell": cell.name,
        "cell_file": cell.file,
        "bus": bus or "virtual:plcnet",
        "clock": clock,
        "nodes": "",
        "emulated": ",".join(emulator.nodes),
        "plcnet_version": __version__,
        "mode": "emulate",
    }
    if cell.file and files:
        metadata["cell_attachment"] = files[0][0]
    scheduler = emulator.scheduler
    with Recorder(path, metadata=metadata, attachments=files, clock=scheduler.now) as recorder:
        observer = RecordingObserver(recorder, emulator.database, {})

        def tap(machine: str, direction: str, msg: can.Message, time: float) -> None:
            if direction == "tx":
                observer.frame(time, device_node(machine), "tx", msg)

        def failed(firmware: Firmware, text: str, trace: str) -> None:
            observer.event(scheduler.now(), "fault", device_node(firmware.name),
                           f"{firmware.name} firmware failed: {text}", code="internal",
                           error=text, traceback=trace[-MAX_TRACEBACK:])

        emulator.add_tap(tap)
        emulator.add_failure_listener(failed)
        emulator.plant.listeners.append(observer.workpiece)
        local = [device_node(name) for name in emulator.nodes]
        # On a bus others can reach, anyone may send a device's identifiers too: on record as well.
        monitor = BusMonitor(bus, observer, scheduler.now, emulator.database, local,
                             realtime=scheduler.clock.realtime,
                             options=fd_options(bus, emulator.cell.bus.data_bitrate),
                             shared=shared_with_other_processes(bus))
        try:
            yield recorder
        finally:
            monitor.close()
            emulator.plant.listeners.remove(observer.workpiece)
            for node in emulator.nodes.values():
                if tap in node.taps:
                    node.taps.remove(tap)
