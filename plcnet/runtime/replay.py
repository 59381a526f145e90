"""`plcnet replay FILE --verify`: a proof of the recording, by re-execution and by its own views.

The cell is rebuilt from the recording alone (its attached cell file, library and DBC files,
written to a temporary folder). The recording is walked once, in log-time order, one log time at a
time, and every record of that time goes to each replayer in turn; the first divergence is the
verdict:

1. `InputViews` (`plcnet.runtime.replay_views`): every frame a scan read was on the bus, sent
   before it by another node, and every frame on the bus a controller receives was read by
   exactly one of its drains (or is one of the exceptions, counted: in flight at the end, drained
   stale at a resume, sent before the file began); the bus as the wire carried it, where a fault
   injector says on `/can/fate` what it did to a frame (lost, corrupted, duplicated, delayed);
2. one `ControllerReplay` per recorded controller (`plcnet.runtime.replay_node`): re-executed from
   its recorded inputs, its frames, firings, gate changes and rejections compared in order (a
   controller killed and restarted, a `/snapshot` of `RESTART_PART`, built again there from the
   state it came back with);
3. the replayers plugged in (a device re-execution, below);
4. `DecodedView`: `/can/decoded` is the decode of `/can/frames` with the attached DBC.

A divergence is one line: time, node, topic, what was expected there and what the recording holds
(`Divergence.line`). A cut recording is verified up to its cut and says so; a damaged one is an
`InputError` (`CorruptRecording`) naming the topic and time.

Interfaces for the code that builds on the replay:

- `verify_recording(path, *, start_states=None)`: `start_states` maps a controller to the state it
  starts from, in the retained-state serialization (`ControllerNode.retained()`, or the envelope
  of a state file, `plcnet.control.retain.envelope`), used instead of the recording's
  `retained/<name>.json` attachment: a part of a rotated recording that begins from a snapshot. A
  file that does not begin the run (such a part, or metadata `part` > 1) may carry frames in from
  before it: a controller's first drain may begin with frames not on record (counted as carried).
- `verify_recording(path, external={NODE: PROGRAM})`: those controllers are run by the programs
  named (`plcnet.runtime.replay_external`, over the lockstep protocol) instead of this project's
  Python, and compared the same way; a whole recording only (not a part that begins from a
  snapshot or a retained state), and `VerifyReport.external` names them.
- `VerifyReport.end_states`: each controller's retained state where the replay ended (the same
  serialization, as JSON reads it back), and `end_live` its live state, so a chain of parts can
  check that each begins where the one before ended (`plcnet.runtime.replay_chain`); `end_devices`
  the re-executed devices' saved state, at `verify_recording(devices_until=)` (the time of the
  next part's snapshot) if given.
- A part of a rotated recording after the first (metadata `part` > 1) begins from its `/snapshot`:
  each controller restored from the retained state in it and continued with its live state
  (`plcnet.control.continuation`), from the start time the snapshot gives; such a part without
  a snapshot is an `InputError`.
- A replayer is anything with `step(records) -> Divergence | None` (every record of one log time,
  file order) and `finish(truncated) -> Divergence | None` (`plcnet.runtime.replay_base.Replayer`);
  `close()` is called at the end if it has one. A device re-execution plugs in as the module
  `plcnet.runtime.replay_devices` defining `replayers(context: ReplayContext) -> list[Replayer]`:
  when that module exists, its replayers are stepped after the controllers. `ReplayContext` holds
  what they need (the run, the plan, the attached DBC, the describer, each controller's start, a
  part's saved device state). A plugged replayer may also have `kinds` (record kinds it reads
  besides the controllers'), `summary()` (its line in the report) and `end_state(at)` (its state
  for the chain, `VerifyReport.end_devices`).

What a replay cannot reproduce, and reports as a divergence if it mattered: a frame whose send
failed on the original bus after it went on record (the record has no trace of the failure).
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from cantools.database.can import Database

from plcnet.cell import load_cell
from plcnet.cell.model import Cell
from plcnet.control.continuation import live_state
from plcnet.control.machine import DEFAULT_RETRY_S
from plcnet.control.plan import CellPlan
from plcnet.control.retain import design_digest, opened, retained_attachment
from plcnet.errors import InputError
from plcnet.fieldbus import bus_node, cell_database, device_node
from plcnet.fieldbus.e2e import NODE_COUNTER_GAP
from plcnet.fieldbus.secoc import Authenticator
from plcnet.runtime.cellrun import SIM_INTERFACE
from plcnet.runtime.plan import plan_for_cell
from plcnet.runtime.replay_base import Describer, Divergence, Replayer, SendTimes
from plcnet.runtime.replay_node import ControllerReplay, NodeCounts, RestartStateError
from plcnet.runtime.replay_secoc import RecordedSecurity
from plcnet.runtime.replay_views import DecodedView, InputViews, ViewCounts, port_filter
from plcnet.runtime.wording import CYCLES_WITH_WORK, plural
from plcnet.trace.reader import Truncation
from plcnet.trace.records import RESTART_PART, FrameFate, Snapshot
from plcnet.trace.replay import REPLAYED, RecordedRun, seconds

DEVICE_REPLAYERS = "plcnet.runtime.replay_devices"  # plugs in with `replayers(context)`

__all__ = ["Divergence", "NodeCounts", "ReplayContext", "Replayer", "VerifyReport", "ViewCounts",
           "verify_recording"]


@dataclass(frozen=True)
class ReplayContext:
    """What a plugged-in replayer is built from."""

    run: RecordedRun
    cell: Cell
    plan: CellPlan
    database: Database
    describe: Describer
    origins: Mapping[str, float] = field(default_factory=dict)  # each controller's start: its grids
    device_states: Mapping[str, Any] | None = None  # a part's devices begin from its /snapshot
    secure: Callable[[str], Authenticator | None] | None = None  # a DBC node's, in a secured run
    sent: SendTimes | None = None  # the floats the re-executed controllers sent at


@dataclass(frozen=True)
class VerifyReport:
    path: str
    nodes: tuple[str, ...]
    divergence: Divergence | None
    truncation: Truncation | None
    counts: dict[str, NodeCounts]
    end_time: float
    views: ViewCounts
    end_states: dict[str, dict[str, Any]]
    exact: bool = True  # reads matched exactly (one process, in-process bus), else as a shared bus
    # Each controller's live state where the replay ended (`plcnet.control.continuation`).
    end_live: dict[str, dict[str, Any]] = field(default_factory=dict)
    # The re-executed devices' saved state where the replay ended (none: the devices were inputs).
    end_devices: dict[str, Any] | None = None
    plugged: tuple[str, ...] = ()  # what each plugged-in replayer compared, one line each
    external: tuple[str, ...] = ()  # the controllers another program ran (lockstep protocol)

    @property
    def ok(self) -> bool:
        return self.divergence is None and self.truncation is None

    def head(self) -> str:
        """What the re-execution compared."""
        counts = self.counts.values()
        scans, frames = sum(c.scans for c in counts), sum(c.frames for c in counts)
        beats, firings = sum(c.heartbeats for c in counts), sum(c.firings for c in counts)
        events = sum(c.events for c in counts)
        by = f" ({', '.join(self.external)} by external programs)" if self.external else ""
        return (
            f"{self.path}: {', '.join(self.nodes)} re-executed{by} to t={self.end_time:.3f} s: "
            f"{plural(scans, 'scan')} ({CYCLES_WITH_WORK}), {plural(frames, 'frame')} sent byte for byte, "
            f"{plural(beats, 'heartbeat state')}, {plural(events, 'event')}, {plural(firings, 'firing')}"
        )

    def views_line(self) -> str:
        """What the cross-checks of the recording's views compared."""
        v = self.views
        gates = sum(c.gates for c in self.counts.values())
        rejections = sum(c.rejections for c in self.counts.values())
        how = "in order" if self.exact else "as on a shared bus"
        fates = f", {plural(v.fates, 'fate')} of the wire (/can/fate) honoured" if v.fates else ""
        if v.killed:
            fates += f", {v.killed} unread by a killed controller"
        return (
            f"{self.path}: {plural(v.frames, 'frame')} on /can/frames, {v.decoded} decoded again; "
            f"{plural(v.reads, 'frame')} read by scans, each on the bus ({how}), "
            f"{v.stale} drained stale at a start or resume, {v.in_flight} in flight at the end, "
            f"{v.carried} sent before the file{fates}; {plural(gates, 'gate change')} and "
            f"{plural(rejections, 'rejection')} recomputed"
        )

    def lines(self) -> list[str]:
        """With a divergence: its line, then what matched before it. Else what was compared, the
        last line saying it matches, and a line for a cut recording."""
        if self.divergence is not None:
            return [f"{self.path}: divergence at {self.divergence.line()}", self.head() + " before it"]
        lines = [self.views_line(), *(f"{self.path}: {line}" for line in self.plugged),
                 self.head() + " match the recording"]
        if self.truncation is not None:
            lines.append(f"truncated: {self.truncation.line()}; verified up to there")
        return lines


def _attachment_error(exc: InputError, folder: Path, path: str) -> InputError:
    """An error in a file rebuilt from the attachments, named as the attachment it came from."""
    where = ""
    if exc.file:
        file = Path(exc.file)
        name = file.relative_to(folder) if file.is_relative_to(folder) else file
        where = f"attachment {name.as_posix()}" + (f":{exc.where}" if exc.where else "") + ": "
    return InputError(f"cannot rebuild the cell from the recording: {where}{exc.message}", path)


def _rebuild(run: RecordedRun) -> tuple[Cell, CellPlan, Database]:
    with tempfile.TemporaryDirectory(prefix="plcnet-replay-") as folder:
        cell_path = run.write_files(folder)
        try:
            cell = load_cell(str(cell_path))
            plan = plan_for_cell(cell)
            database = cell_database(cell, Path(folder) / "dbc")
        except InputError as exc:
            error = _attachment_error(exc, Path(folder), run.path)
            raise (run.missing(error.message) if run.reader.cut_before_end is not None else error) from None
    unknown = [n for n in run.nodes if n not in plan.names]
    if unknown:
        names = ", ".join(unknown)
        raise InputError(f"recorded controller(s) {names} are not in the attached cell", run.path)
    recorded = run.metadata.get("heartbeat_s")
    if recorded is not None and float(recorded) != plan.heartbeat_s:
        raise InputError(f"metadata heartbeat_s {recorded} is not the attached cell's heartbeat "
                         f"({plan.heartbeat_s!r} s)", run.path)
    return cell, plan, database


def _start_states(
    run: RecordedRun, plan: CellPlan, given: Mapping[str, Mapping[str, Any]] | None
) -> dict[str, dict[str, Any] | None]:
    """Where each controller starts: the state given, else the retained state attached, else none."""
    digest = design_digest(plan)
    states: dict[str, dict[str, Any] | None] = {}
    for name in (given or {}):
        if name not in run.nodes:
            raise InputError(f"a start state for {name!r}, which the recording does not replay", run.path)
    for name in run.nodes:
        if given is not None and name in given:
            document = dict(given[name])
            where = f"{run.path}: start state of {name}"
            states[name] = opened(document, digest, name, where) if "format" in document else document
            continue
        document = run.retained(name)
        where = f"{run.path}: attachment {retained_attachment(name)}"
        states[name] = None if document is None else opened(document, digest, name, where)
    return states


def part_snapshot(run: RecordedRun) -> Snapshot | None:
    """The `/snapshot` a part of a rotated recording begins with (None: the part has none; a
    controller's restart, `RESTART_PART`, is not where a part begins)."""
    records = run.records(Snapshot)
    try:
        return next((r for r in records if isinstance(r, Snapshot) and r.part != RESTART_PART), None)
    finally:
        close = getattr(records, "close", None)
        if close is not None:
            close()


def _context(context: ReplayContext, snapshot: Snapshot | None) -> ReplayContext:
    """The context with the devices' states of the part's snapshot, where it has a field for them."""
    if snapshot is None or "device_states" not in {f.name for f in fields(ReplayContext)}:
        return context
    return replace(context, device_states=snapshot.devices)  # type: ignore[call-arg]


def _plugged(context: ReplayContext) -> list[Replayer]:
    """The replayers of `DEVICE_REPLAYERS`, when that module exists."""
    if importlib.util.find_spec(DEVICE_REPLAYERS) is None:
        return []
    return list(importlib.import_module(DEVICE_REPLAYERS).replayers(context))


def verify_recording(
    path: str | Path, *, start_states: Mapping[str, Mapping[str, Any]] | None = None,
    devices_until: float | None = None, external: Mapping[str, str] | None = None,
    key: bytes | None = None,
) -> VerifyReport:
    """Re-execute every recorded controller of a `plcnet run` recording and cross-check its views;
    the first divergence (see the module docstring). `devices_until`: the run time the next part's
    snapshot was taken at, where `end_devices` is taken (else where the replay ended); `external`:
    the controllers other programs run, each program's command line; `key`: the cell's key, with
    which a secured recording's MACs are checked (`plcnet.runtime.replay_secoc`)."""
    run = RecordedRun(path)
    if not run.nodes:
        raise InputError("the recording names no controllers (metadata 'nodes'): nothing to verify", run.path)
    external = dict(external or {})
    for name in external:
        if name not in run.nodes:
            raise InputError(f"--external {name}: not a controller of the recording "
                             f"(its controllers: {', '.join(run.nodes)})", run.path)
    cell, plan, database = _rebuild(run)
    describe = Describer(database)
    # A part after the first begins where its snapshot says (a run that went on, not a restart).
    snapshot = part_snapshot(run) if run.part > 1 else None
    if run.part > 1 and snapshot is None:
        raise InputError(f"part {run.part} of a rotated recording has no /snapshot to begin from", run.path)
    if snapshot is not None and start_states is None:
        start_states = snapshot.controllers
    states = _start_states(run, plan, start_states)
    if external:
        _whole_run(run, snapshot, states, tuple(external))
    starts = run.start_times_ns()
    live = snapshot.live if snapshot is not None else {}
    origins = {name: float(live[name]["started_at"]) if name in live else seconds(starts.get(name, 0))
               for name in run.nodes}
    retry_s = float(run.metadata.get("retry_s", DEFAULT_RETRY_S))
    # Recordings made before nodes stepped over lost frames say nothing: they ran strict (gap 1).
    counter_gap = int(run.metadata.get("counter_gap", "1"))
    local = [bus_node(n) for n in run.nodes] + [device_node(m) for m in run.emulated]
    security = RecordedSecurity(run, database, key, local)
    if key is not None and not security.secured:
        raise InputError("--keys: the recording has no secured frames (its run had no keys)", run.path)
    if external and security.secured:
        raise InputError("--external: generated controllers speak unauthenticated frames; this "
                         "recording's are secured (a run with --keys)", run.path)
    controllers: dict[str, ControllerReplay] = {}
    sent = SendTimes()
    try:
        for name in run.nodes:
            controllers[name] = ControllerReplay(
                plan, name, database, describe, sent=sent,
                origin=origins[name], on_grid=run.clock == "sim", retry_s=retry_s,
                counter_gap=counter_gap, retained=states[name], retaining=run.retaining,
                timing_recorded=run.metadata.get("scan_timing") == "recorded",
                filtered=run.metadata.get("filters") == "reads", program=external.get(name),
                authenticator=security.authenticator(bus_node(name)),
            )
    except (KeyError, TypeError, ValueError) as exc:
        _close(controllers.values())
        why = f"a retained state does not fit its controller: {exc!r}"
        raise InputError(why, run.path) from None
    except BaseException:
        _close(controllers.values())
        raise
    try:
        for name, replay in controllers.items():
            if name in live:
                replay.went_on(live[name])
    except (KeyError, TypeError, ValueError) as exc:
        for replay in controllers.values():
            replay.close()
        why = f"the /snapshot's live state does not fit its controller: {exc!r}"
        raise InputError(why, run.path) from None
    monitored = any(m.senders and m.senders[0] not in local for m in database.messages)
    # Reads follow the order of sending on an instant in-process bus; on a timed wire the frames
    # arrive in the order arbitration gave them, so the reads are matched as on a shared bus.
    instant = run.bus.partition(":")[0] == "virtual" or (
        run.bus.partition(":")[0] == SIM_INTERFACE and cell.bus.bitrate == 0)
    exact = instant and not monitored and (run.clock == "sim" or not run.retaining)
    inputs = InputViews(
        {name: port_filter(replay.stepped.node.port.filters) for name, replay in controllers.items()},
        describe,
        exact=exact, carried_in=run.part > 1 or start_states is not None, local_senders=local,
        monitored=monitored, stamps=run.stamps_on_run_clock, received_stamps=run.monitor_stamps_received,
    )
    decoded = DecodedView(database, describe)
    try:
        plugged = _plugged(_context(ReplayContext(run, cell, plan, database, describe, origins,
                                                  secure=security.authenticator, sent=sent), snapshot))
    except BaseException:  # an emulation it cannot rebuild: the controllers' buses close first
        _close(controllers.values())
        raise
    replayers: list[Replayer] = [inputs, *controllers.values(), *plugged, decoded]
    kinds = tuple(dict.fromkeys(k for replayer in plugged for k in getattr(replayer, "kinds", ())))
    divergence: Divergence | None = None
    end = 0.0
    try:
        groups = run.groups(*REPLAYED, FrameFate, Snapshot, *kinds)
        for group in groups:
            end = seconds(group[0].time_ns)
            divergence = _first(replayer.step(group) for replayer in replayers)
            if divergence is not None:
                # Read on, comparing nothing: where the file is damaged further on, the damage is
                # the answer (a record the reader could not take changes what comes before it in
                # log-time order, as batches are written after the messages of their times).
                for _ in groups:
                    pass
                break
        else:
            truncated = run.truncation is not None
            divergence = _first(replayer.finish(truncated) for replayer in replayers)
        own = {name: replay for name, replay in controllers.items() if not replay.external}
        end_states = {name: replay.end_state() for name, replay in own.items()}
        end_live = {name: json.loads(json.dumps(live_state(replay.stepped.node)))
                    for name, replay in own.items()}
        ends = [replayer.end_state(devices_until) for replayer in plugged if hasattr(replayer, "end_state")]
        said = tuple(replayer.summary() for replayer in plugged if hasattr(replayer, "summary"))
        said += tuple(line for line in (security.line(),) if line is not None)
    except RestartStateError as exc:  # a restart's state on record its controller cannot load
        raise exc.located(run.path) from None
    finally:
        for replayer in replayers:
            close = getattr(replayer, "close", None)
            if close is not None:
                close()
    views = ViewCounts(**{**vars(inputs.counts), "decoded": decoded.counts.decoded})
    return VerifyReport(
        run.path, run.nodes, divergence, run.truncation if divergence is None else None,
        {name: r.counts for name, r in controllers.items()}, end, views, end_states, exact, end_live,
        ends[0] if ends else None, said, tuple(external),
    )


def _whole_run(
    run: RecordedRun, snapshot: Snapshot | None, states: Mapping[str, Any], external: tuple[str, ...]
) -> None:
    """External controllers start where the run started, with this project's default settings:
    an `InputError` for a recording they cannot verify."""
    why = ""
    if snapshot is not None or run.part > 1:
        why = f"this is part {run.part} of a rotated recording, which begins from a snapshot"
    elif any(states[name] is not None for name in external):
        why = f"{', '.join(n for n in external if states[n] is not None)} began from a retained state"
    elif run.retaining:
        why = "its controllers retained their state (metadata retain=on)"
    elif run.metadata.get("counter_gap", "1") != str(NODE_COUNTER_GAP):
        why = f"it ran with alive-counter gap {run.metadata.get('counter_gap', '1')}, not {NODE_COUNTER_GAP}"
    elif float(run.metadata.get("retry_s", DEFAULT_RETRY_S)) != DEFAULT_RETRY_S:
        why = f"it ran with retry time {run.metadata['retry_s']} s, not {DEFAULT_RETRY_S:g} s"
    elif run.metadata.get("filters") != "reads":
        why = "its controllers ran without acceptance filters"
    if why:
        raise InputError(f"--external: external controllers verify whole recordings of runs with the "
                         f"default settings (for now): {why}", run.path)


def _close(replays: Iterable[ControllerReplay]) -> None:
    for replay in replays:
        replay.close()


def _first(divergences: Sequence[Divergence | None] | Any) -> Divergence | None:
    """The first divergence of a lazy sequence (the replayers after it are not stepped)."""
    for divergence in divergences:
        if divergence is not None:
            return divergence
    return None
