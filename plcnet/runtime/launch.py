"""From a cell file to a running `CellRun`, and its recording: what `plcnet run` does."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable, Iterable, Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from plcnet import __version__
from plcnet.cell.library import BESIDE
from plcnet.cell.model import Cell
from plcnet.control.continuation import live_state
from plcnet.control.machine import MachineController
from plcnet.control.plan import CellPlan
from plcnet.control.retain import design_digest, envelope, retained_attachment
from plcnet.control.stats import ScanSummary, percentiles
from plcnet.devices.emulator import EMULATION
from plcnet.errors import InputError
from plcnet.fieldbus import bus_node, cell_dbc_text, dbc_text, default_dbc_dir, device_node
from plcnet.fieldbus.bus import fd_options, shared_with_other_processes
from plcnet.fieldbus.e2e import NODE_COUNTER_GAP
from plcnet.rulebook import load
from plcnet.runtime.cellrun import CellRun, cell_files
from plcnet.runtime.plan import plan_for_design
from plcnet.runtime.recorder_process import RecorderProcess, recorder_process_fits
from plcnet.runtime.recording import BusMonitor, RecordingObserver
from plcnet.runtime.rotation import Part, Rotation, Worker, part_path
from plcnet.trace.recorder import DEFAULT_CHUNK_SIZE, Recorder
from plcnet.trace.records import Snapshot, time_ns_of
from plcnet.trace.replay import MONITOR_STAMPS, RECEIVED, WALL_START

ROTATION_CHECK_S = 0.1  # how often (run time) a rotating recording looks at its size and age


def build_run(
    cell_path: str,
    *,
    bus: str | None = None,
    clock: str = "real",
    nodes: Iterable[str] | None = None,
    emulate: Iterable[str] | None = None,
    **kwargs: object,
) -> tuple[CellRun, CellPlan]:
    loaded = load(cell_path)  # every rule of the rule book checked
    plan = plan_for_design(loaded.design)
    kwargs.setdefault("database", loaded.database)  # made by the bus rules: not made again
    return CellRun(plan, bus=bus, clock=clock, nodes=nodes, emulate=emulate, **kwargs), plan


def recording_path(cell: Cell, folder: str | Path = "logs") -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path(folder) / f"{cell.name}-{stamp}.mcap"


def attachments(cell: Cell, database: Database | None = None) -> list[tuple[str, str, bytes]]:
    """The cell file, its library and the DBC files, so a recording is self-contained; the cell's
    generated DBC from `database` (the cell's, as `cell_database` made it), else made here."""
    files: list[tuple[str, str, bytes]] = []
    base = Path(cell.file).parent if cell.file else Path(".")
    beside: Path | None = None  # where the rebuilt cell looks for a library it names none for
    for path in cell_files(cell):
        try:
            name = str(path.relative_to(base.parent)) if path.is_relative_to(base.parent) else None
        except ValueError:
            name = None
        if beside is None:  # the cell file comes first
            beside = Path(name or path.name).parent / BESIDE
        if name is None:  # a library from elsewhere (the shipped one) goes where the cell finds it
            name = str(beside / path.name) if cell.library is None else path.name
        files.append((name, "application/yaml", path.read_bytes()))
    dbc_dir = default_dbc_dir()
    for path in sorted(dbc_dir.glob("*.dbc")) + sorted((dbc_dir / "kinds").glob("*.dbc")):
        files.append((f"dbc/{path.relative_to(dbc_dir)}", "text/x-dbc", path.read_bytes()))
    generated = dbc_text(database) if database is not None else cell_dbc_text(cell)
    files.append((f"dbc/{cell.name}.generated.dbc", "text/x-dbc", generated.encode()))
    return files


def retained_attachments(run: CellRun) -> list[tuple[str, str, bytes]]:
    """The retained state each controller restarted from (`retained/<name>.json`), so a replay
    starts it where the run did."""
    digest = design_digest(run.plan)
    return [
        (retained_attachment(name), "application/json",
         json.dumps(envelope(run.plan, digest, name, node.restored_from)).encode())
        for name, node in run.controllers.items() if node.restored
    ]


STATS_PERIOD_S = 10.0  # how often a recording gets each node's scan statistics


def stats_taker(run: CellRun) -> Callable[[], list[ScanSummary]]:
    """Each node's scan statistics as they are now (copied on the scheduler thread: cheap), to
    be summed up later on another thread (the percentiles: not on the scan path)."""
    taken = [(node.stats, node.stats.scans, node.stats.recent_lateness().copy(), node.stats.lateness_max_s,
              node.stats.overruns, node.stats.skipped, node.stats.execution_max_s)
             for node in run.controllers.values()]

    def summaries() -> list[ScanSummary]:
        out = []
        for stats, scans, ring, worst, overruns, skipped, execution in taken:
            p50, p99 = percentiles(ring, (0.50, 0.99))
            out.append(ScanSummary(stats.node, stats.cycle_s, scans, p50, p99, worst, overruns, skipped,
                                   execution))
        return out

    return summaries


def device_states(run: CellRun) -> dict[str, dict[str, Any]]:
    """Each emulated device's saved state, where the run's emulation can give it (`saved()`)."""
    saved = getattr(run.emulator, "saved", None)
    if saved is None:
        return {}
    return {str(name): dict(state) for name, state in saved().items()}


class Recording:
    """A recorder attached to a run, with what a recording adds at the end.

    With a `Rotation` and an `opener` (file number -> new Recorder) it starts a new file when the
    current one is due, off the scan path (`plcnet.runtime.rotation`): at the rotation the scans
    only see the cell's state taken and their records handed to the next `Part`; a `Worker`
    opens its file, writes the `/snapshot` it begins with and what arrived meanwhile, and gives
    the old file its scan statistics and finishes it.
    """

    def __init__(
        self,
        recorder: Recorder | RecorderProcess,
        run: CellRun,
        rotation: Rotation | None = None,
        opener: Callable[[int], Recorder] | None = None,
        path_of: Callable[[int], Path] | None = None,
        observer: RecorderProcess | None = None,
    ) -> None:
        """`opener(n)` opens file n of a rotated recording, `path_of(n)` names it; `observer`:
        the run's observer where it is not a `RecordingObserver` of `recorder` here (a
        `RecorderProcess`, which is both, and never rotates)."""
        self.recorder: Recorder | Part | RecorderProcess = recorder
        self._run = run
        self.observer: RecordingObserver | RecorderProcess = (
            observer or RecordingObserver(recorder, run.database, controller_places(run))  # type: ignore[arg-type]
        )
        self.rotation = rotation
        self._opener = opener
        self._path_of = path_of
        self.paths = [Path(recorder.path)]
        self._opened_at = run.scheduler.now()
        # metadata and attachments: not counted as data (what a rotation by size measures)
        self._head_bytes = recorder.file_size() if rotation is not None else 0  # type: ignore[union-attr]
        # On the simulated clock a part's slow work delays no scan (simulated time stands still
        # while it runs), and done at once it rotates at the same run time in every run.
        self._worker = Worker(inline=not run.scheduler.clock.realtime) if rotation is not None else None
        self._digest = design_digest(run.plan)
        # Workpiece moves from the plant; frames of nodes in other processes from a bus monitor.
        self._plant = run.emulator.plant if run.emulator is not None else None
        if self._plant is not None:
            self._plant.listeners.append(self.observer.workpiece)
        # Each frame's queueing, arbitration and end, where a timed simulated wire knows them.
        self._wire = run.sim_wire if run.sim_wire is not None and run.sim_wire.bitrate > 0 else None
        if self._wire is not None:
            self._wire.on_arrival.append(self.observer.wire)
        # Scan statistics go on record now and then, so a long daemon run shows them as it goes.
        self._stats = run.scheduler.every(STATS_PERIOD_S, self._periodic_stats, "recording.stats",
                                          run.scheduler.now() + STATS_PERIOD_S)
        senders = local_senders(run)
        self.monitor: BusMonitor | None = None
        # On a bus others can reach, anyone may send a local node's identifiers too: listen always.
        shared = shared_with_other_processes(run.bus_spec)
        if needs_monitor(run):
            self.monitor = BusMonitor(run.bus_spec, self.observer, run.scheduler.now, run.database, senders,
                                      realtime=run.scheduler.clock.realtime,
                                      options=fd_options(run.bus_spec, run.cell.bus.data_bitrate),
                                      shared=shared)

    def detach(self) -> None:
        """Stop recording what comes from outside the observer (call before the file closes)."""
        self._stats.cancel()
        if self.monitor is not None:
            self.monitor.close()
            self.monitor = None
        if self._plant is not None and self.observer.workpiece in self._plant.listeners:
            self._plant.listeners.remove(self.observer.workpiece)
        if self._wire is not None and self.observer.wire in self._wire.on_arrival:
            self._wire.on_arrival.remove(self.observer.wire)

    def finish(self, run: CellRun) -> None:
        """Each node's scan statistics on record now (at the end of a run: here and now)."""
        for summary in stats_taker(run)():
            self.observer.scan_stats(run.scheduler.now(), summary)

    def _periodic_stats(self) -> None:
        if self._worker is None:
            self.finish(self._run)
            return
        now, sink, summaries = self._run.scheduler.now(), self.recorder, stats_taker(self._run)
        self._worker.submit(lambda: _write_stats(sink, now, summaries()))

    # -- rotation ----------------------------------------------------------------------------

    def _settle(self) -> None:
        """A part whose file is open and filled: the scans write to its recorder directly."""
        part = self.recorder
        if isinstance(part, Part) and part.ready and part.recorder is not None:
            self.recorder = part.recorder
            self._head_bytes = part.head_bytes
            if self.observer.recorder is part:
                self.observer.recorder = part.recorder

    def _data_size(self) -> int:
        if isinstance(self.recorder, Part):
            return self.recorder.data_size()
        return self.recorder.file_size() - self._head_bytes

    def rotate_if_due(self, run: CellRun) -> bool:
        """Start the next file if the rotation says so (a scheduler task: between scans); True
        when it did."""
        if self.rotation is None or self._opener is None or self._path_of is None or self._worker is None:
            return False
        self._settle()
        now = run.scheduler.now()
        if isinstance(self.recorder, Part) and not self.recorder.ready:
            return False  # the last part is still being opened: it is not due yet
        if not self.rotation.due(self._data_size(), now - self._opened_at):
            return False
        index = len(self.paths) + 1
        # The cell's state at this scan boundary, serialized here (cheap), written off-thread.
        state = json.dumps(self._state(run))
        summaries = stats_taker(run)
        old, part = self.recorder, Part(self._path_of(index), index)
        self.recorder = part
        self.observer.recorder = part
        self.paths.append(part.path)
        self._opened_at = now
        opener, time_ns = self._opener, time_ns_of(now)

        def open_part() -> None:
            snapshot = Snapshot(time_ns, index, **json.loads(state))
            part.attach(opener(index), [snapshot])

        def close_old() -> None:
            _write_stats(old, now, summaries())
            old.close()

        self._worker.submit(open_part)
        self._worker.submit(close_old)
        return True

    def _state(self, run: CellRun) -> dict[str, dict[str, Any]]:
        """Every controller's retained state (the document a restart reloads) and live state,
        every emulated device's saved state."""
        return {
            "controllers": {name: envelope(run.plan, self._digest, name, node.retained())
                            for name, node in run.controllers.items()},
            "live": {name: live_state(node) for name, node in run.controllers.items()},
            "devices": device_states(run),
        }

    def close(self) -> None:
        """Finish the current file and wait for the ones still being finished."""
        if self._worker is None:
            self.recorder.close()
            return
        current = self.recorder
        self._worker.submit(current.close)
        self._worker.close()


def _write_stats(sink: Recorder | Part, now: float, summaries: list[ScanSummary]) -> None:
    for summary in summaries:
        sink.record_scan_stats(
            summary.node, cycle_s=summary.cycle_s, scans=summary.scans,
            lateness_p50_s=summary.lateness_p50_s, lateness_p99_s=summary.lateness_p99_s,
            lateness_max_s=summary.lateness_max_s, overruns=summary.overruns,
            skipped=summary.skipped, log_time=now,
        )


@contextlib.contextmanager
def open_recording(
    run: CellRun, path: str | Path | None, bus: str | None, clock: str,
    rotation: Rotation | None = None,
    process: bool | None = None,
) -> Iterator[Recording | None]:
    """Record the run to `path`; with `rotation`, to path-0001.mcap, path-0002.mcap... instead.

    `process`: whether a forked process writes the file (`plcnet.runtime.recorder_process`);
    None: where it can (a run on the simulated clock that nothing outside the process feeds,
    not rotated)."""
    if path is None:
        yield None
        return
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # a file where a folder must be, or no right to make one
        blocking = next((p for p in reversed(path.parents) if p.exists() and not p.is_dir()), None)
        why = f"{blocking} is a file, not a folder" if blocking else f"{exc.strerror} ({exc.filename})"
        raise InputError(f"cannot write the recording: {why}", str(path)) from None
    if rotation is not None:
        with _rotating_recording(run, path, bus, clock, rotation) as recording:
            yield recording
        return
    files = attachments(run.cell, run.database)
    metadata = _metadata(run, bus, clock, files)
    monitored = needs_monitor(run)
    if process is None:
        process = recorder_process_fits(run.scheduler.clock.realtime, monitored)
    elif process and monitored:
        raise ValueError("a bus monitor records from its own thread: the recording stays in this process")
    opened: Recorder | RecorderProcess
    if process:
        opened = RecorderProcess(path, database=run.database, places=controller_places(run),
                                 metadata=metadata, attachments=files + retained_attachments(run),
                                 clock=run.scheduler.now, recorder=Recorder)
    else:
        opened = Recorder(path, metadata=metadata, attachments=files + retained_attachments(run),
                          clock=run.scheduler.now)
    with opened as recorder:
        recording = Recording(recorder, run, observer=recorder if process else None)  # type: ignore[arg-type]
        run.add_observer(recording.observer)
        try:
            yield recording
        finally:
            run.remove_observer(recording.observer)
            recording.detach()


def controller_places(run: CellRun) -> dict[str, tuple[str, ...]]:
    """Each controller's places in net order: how a recording lists a marking."""
    return {name: tuple(p.name for p in node.me.net.places) for name, node in run.controllers.items()}


def needs_monitor(run: CellRun) -> bool:
    """Whether the run's recording listens to the bus too: on a bus others can reach, anyone may
    send a local node's identifiers; and frames of senders elsewhere reach it no other way."""
    return shared_with_other_processes(run.bus_spec) or BusMonitor.needed(run.database, local_senders(run))


def local_senders(run: CellRun) -> list[str]:
    """The DBC nodes this process sends for: its controllers and its emulated devices."""
    senders = [bus_node(name) for name in run.controllers]
    if run.emulator is not None:
        senders.extend(device_node(name) for name in run.emulator.nodes)
    return senders


def _metadata(
    run: CellRun, bus: str | None, clock: str, files: list[tuple[str, str, bytes]]
) -> dict[str, str]:
    """The run's metadata; `files` its attachments (`attachments`)."""
    metadata = {
        "cell": run.cell.name,
        "cell_file": run.cell.file,
        "bus": bus or run.bus_spec or "virtual:plcnet",
        "clock": clock,
        "nodes": ",".join(run.controllers),
        "emulated": ",".join(run.emulator.nodes) if run.emulator else "",
        "plcnet_version": __version__,
        # Every time in the recording is on the run's clock; the wall clock at its 0, once, here.
        WALL_START: datetime.fromtimestamp(time.time() - run.scheduler.now(), UTC).isoformat(),
    }
    # What `plcnet replay --verify` needs besides the attachments.
    metadata["heartbeat_s"] = repr(run.plan.heartbeat_s)
    metadata["counter_gap"] = str(NODE_COUNTER_GAP)  # the alive-counter step the nodes accepted
    metadata["scan_timing"] = "recorded"  # each scan's timing where it matters (`ControlInputs`)
    if run.sim_wire is not None and run.sim_wire.bitrate > 0:
        metadata["wire_timing"] = "recorded"  # each frame's time on the timed wire (`WireTiming`)
    metadata["filters"] = "reads"  # each node's port receives only what it reads (acceptance filters)
    metadata[MONITOR_STAMPS] = RECEIVED  # the bus monitor stamps a frame with when the bus received it
    if run.emulator is not None:  # so a replay re-executes the devices too
        metadata[EMULATION] = json.dumps(run.emulator.recipe())
    metadata["retain"] = "on" if any(n.retain is not None for n in run.controllers.values()) else "off"
    if run.cell.file:
        metadata["cell_attachment"] = files[0][0]  # cell_files() lists it first
    retries = {n.participant.retry_s for n in run.controllers.values() if isinstance(n, MachineController)}
    if len(retries) == 1:
        metadata["retry_s"] = repr(retries.pop())
    return metadata


@contextlib.contextmanager
def _rotating_recording(
    run: CellRun, path: Path, bus: str | None, clock: str, rotation: Rotation
) -> Iterator[Recording]:
    """Numbered files, each with the run's metadata (and its number) and all attachments."""
    files = attachments(run.cell, run.database)
    metadata = {**_metadata(run, bus, clock, files), "rotate": rotation.text}
    # Small size limits need small chunks, or a file could only end every DEFAULT_CHUNK_SIZE.
    chunk = min(DEFAULT_CHUNK_SIZE, rotation.max_bytes // 4) if rotation.max_bytes else DEFAULT_CHUNK_SIZE

    retained = retained_attachments(run)

    def opener(index: int) -> Recorder:
        # The retained states a restarted run began from belong to its first file only.
        return Recorder(part_path(path, index), metadata={**metadata, "part": str(index)},
                        attachments=files + (retained if index == 1 else []),
                        clock=run.scheduler.now, chunk_size=chunk)

    recording = Recording(opener(1), run, rotation, opener, lambda index: part_path(path, index))
    run.add_observer(recording.observer)
    check = run.scheduler.every(ROTATION_CHECK_S, lambda: recording.rotate_if_due(run), "record rotation")
    try:
        yield recording
    finally:
        check.cancel()
        run.remove_observer(recording.observer)
        recording.detach()
        recording.close()
