"""From a cell file to a running `CellRun`, and its recording: what `plcnet run` does."""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path

from plcnet import __version__
from plcnet.cell import load_cell
from plcnet.cell.model import Cell
from plcnet.control.plan import CellPlan
from plcnet.fieldbus import cell_dbc_text, default_dbc_dir
from plcnet.runtime.cellrun import CellRun, cell_files
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.recording import RecordingObserver
from plcnet.trace.recorder import Recorder


def build_run(
    cell_path: str,
    *,
    bus: str | None = None,
    clock: str = "real",
    nodes: Iterable[str] | None = None,
    emulate: Iterable[str] | None = None,
    **kwargs: object,
) -> tuple[CellRun, CellPlan]:
    cell = load_cell(cell_path)
    plan = plan_for_cell(cell)
    return CellRun(plan, bus=bus, clock=clock, nodes=nodes, emulate=emulate, **kwargs), plan


def recording_path(cell: Cell, folder: str | Path = "logs") -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(folder) / f"{cell.name}-{stamp}.mcap"


def attachments(cell: Cell) -> list[tuple[str, str, bytes]]:
    """The cell file, its library and the DBC files, so a recording is self-contained."""
    files: list[tuple[str, str, bytes]] = []
    base = Path(cell.file).parent if cell.file else Path(".")
    for path in cell_files(cell):
        try:
            name = str(path.relative_to(base.parent)) if path.is_relative_to(base.parent) else path.name
        except ValueError:
            name = path.name
        files.append((name, "application/yaml", path.read_bytes()))
    dbc_dir = default_dbc_dir()
    for path in sorted(dbc_dir.glob("*.dbc")) + sorted((dbc_dir / "kinds").glob("*.dbc")):
        files.append((f"dbc/{path.relative_to(dbc_dir)}", "text/x-dbc", path.read_bytes()))
    files.append((f"dbc/{cell.name}.generated.dbc", "text/x-dbc", cell_dbc_text(cell).encode()))
    return files


class Recording:
    """A recorder attached to a run, with what a recording adds at the end."""

    def __init__(self, recorder: Recorder, run: CellRun) -> None:
        self.recorder = recorder
        places = {name: tuple(p.name for p in node.me.net.places) for name, node in run.controllers.items()}
        self.observer = RecordingObserver(recorder, run.database, places)

    def finish(self, run: CellRun) -> None:
        for node in run.controllers.values():
            self.observer.scan_stats(run.scheduler.now(), node.stats.summary())


@contextlib.contextmanager
def open_recording(
    run: CellRun, path: str | Path | None, bus: str | None, clock: str
) -> Iterator[Recording | None]:
    if path is None:
        yield None
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    metadata = {
        "cell": run.cell.name,
        "cell_file": run.cell.file,
        "bus": bus or "virtual:plcnet",
        "clock": clock,
        "nodes": ",".join(run.controllers),
        "emulated": ",".join(run.emulator.nodes) if run.emulator else "",
        "plcnet_version": __version__,
    }
    with Recorder(path, metadata=metadata, attachments=attachments(run.cell),
                  clock=run.scheduler.now) as recorder:
        recording = Recording(recorder, run)
        run.add_observer(recording.observer)
        try:
            yield recording
        finally:
            run.remove_observer(recording.observer)
