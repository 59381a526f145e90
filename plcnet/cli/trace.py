"""`plcnet trace FILE`: what a recording holds, its firing table, or its frames for other CAN tools.

- no option: the summary: duration, frames per identifier and node, bus load at 125..1000 kbit/s
  and the recording's own bit rate (classic frames with worst-case bit stuffing, CAN FD frames bit
  for bit with their data phase at the data bit rate; the rates are the attached cell file's
  `bus:`, and the summary says where they come from and what it assumes without them), rejected
  frames, firings per controller, global firings (each global transition's firing counted once,
  as `global firings N (coordinator N1, direct N2)`), each workpiece's route on one line (when it
  came in, every operation of the task done to it and when, when it went out; the first 20
  workpieces, `--json` has them all), faults, holds, the bus during holds, scan lateness per
  node. `--json` prints it as one JSON object (the bus during holds as `bus_in_holds`).
- `--firings [--controller NAME]`: the paper's Table 2 for one controller (default "system" if it
  fired anything, else every controller); `--json` prints the rows.
- `--export OUT.asc|.blf|.log`: the CAN frames through python-can's writer for that suffix.

A route line reads `#3 in 12.40  carry_in@S12 12.40  load@S32 14.10  process(MC1,p7) 17.00 ...
out 25.30`: seconds since the recording began; a transfer or carry shows the workplace it was
done at, a processing the machine and program; a part still in the cell ends `at WHERE`.

The bus during holds: a held cell should send heartbeats, device Status frames and answers only.
Each hold (from its first `hold` event to the `resume` an operator's reset brings, or to the end
of the recording) gets a row: when it began, how long it lasted, its frames per second by kind
(heartbeat, device status, the coordinator's Fire/Release/Resync, report, command, other), and
why it held; then all holds together and the time outside them (running), for comparison. A
frame's kind comes from its name in the cell DBC attached to the recording. The counts are the
frames in this file: a process records what it sent and heard, and only the system controller's
process records holds.

Exit codes: 0 success; 1 the recording was cut (its writer killed: every complete chunk is still
summarised, and one warning line names the file and the byte it was cut at); 2 bad input (not an
MCAP file, a damaged record, which one line names with its topic and log time, an unknown
controller, an unwritable export).
"""

from __future__ import annotations

import argparse
import json
import sys

import cantools
from cantools.database.can import Database

from plcnet.cell.participants import SYSTEM
from plcnet.cli.recorded_bus import recorded_bus
from plcnet.errors import InputError
from plcnet.fieldbus import SYSTEM_NODE, Function, messages_by_id, parse_message_name
from plcnet.trace.coordination import Announcer
from plcnet.trace.export import export_frames
from plcnet.trace.holds import (
    COMMAND,
    FRAME_KINDS,
    FROM_COORDINATOR,
    HEARTBEAT,
    OTHER,
    REPORT,
    STATUS,
    TOTAL,
    FrameKinds,
    FrameRates,
    HoldReport,
)
from plcnet.trace.reader import TraceReader
from plcnet.trace.recorder import METADATA_NAME
from plcnet.trace.summary import (
    COORDINATOR,
    DIRECT,
    Event,
    RouteEntry,
    TraceSummary,
    WorkpieceRoute,
    controllers,
    firing_table,
    summarise,
)
from plcnet.trace.wire import WireReport

SYSTEM_CONTROLLER = SYSTEM
ROUTE_LINES = 20  # workpieces whose route the text summary shows; --json has every one
KIND_OF_FUNCTION: dict[Function, str] = {
    Function.HEARTBEAT: HEARTBEAT, Function.STATUS: STATUS, Function.REPORT: REPORT,
    Function.COMMAND: COMMAND,
}
COORDINATOR_FUNCTIONS = frozenset({Function.FIRE, Function.RELEASE, Function.RESYNC})
RATE_COLUMNS = (TOTAL, *FRAME_KINDS)  # the kinds' own names head the columns


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "trace",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("file", help="MCAP recording")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--firings", action="store_true", help="print the firing sequence (Table 2)")
    mode.add_argument("--export", metavar="OUT", help="write the CAN frames to OUT (.asc, .blf, .log)")
    parser.add_argument("--controller", metavar="NAME", help="with --firings: the controller to show")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    if args.controller and not args.firings:
        raise InputError("--controller needs --firings", args.file)
    reader = TraceReader(args.file)
    if args.export:
        count = export_frames(reader, args.export)
        print(f"{args.export}: {count} frames")
    elif args.firings:
        _print_firings(reader, args.controller, args.json)
    else:
        info = reader.metadata().get(METADATA_NAME, {})
        database = cell_database(reader, info.get("cell"))
        summary = summarise(reader, frame_kinds(database), announcer(database), recorded_bus(reader, info))
        if args.json:
            print(json.dumps(summary.to_json(), indent=2))
        else:
            names = {} if database is None else {i: m.name for i, m in messages_by_id(database[1]).items()}
            _print_summary(summary, info, names)
    if reader.truncation is not None:
        print(f"plcnet trace: warning: {reader.truncation.line()}", file=sys.stderr)
        return 1
    return 0


def _print_firings(reader: TraceReader, controller: str | None, as_json: bool) -> None:
    names = controllers(reader)
    if controller is not None and controller not in names:
        known = ", ".join(names) or "none"
        raise InputError(f"no firings of controller {controller!r} (controllers: {known})", reader.path)
    if controller is None:
        chosen = [SYSTEM_CONTROLLER] if SYSTEM_CONTROLLER in names else names
    else:
        chosen = [controller]
    tables = {name: firing_table(reader, name) for name in chosen}
    if as_json:
        print(
            json.dumps(
                {
                    name: [
                        {
                            "step": r.step,
                            "time_s": r.time_s,
                            "fired": r.transition,
                            "global": r.global_id,
                            "marking": list(r.marking),
                        }
                        for r in rows
                    ]
                    for name, rows in tables.items()
                },
                indent=2,
            )
        )
        return
    if not tables:
        print(f"{reader.path}: no firings recorded")
    for name, rows in tables.items():
        labels = [r.transition + (f" [{r.global_id}]" if r.global_id else "") for r in rows]
        width = max((len(label) for label in labels), default=0)
        width = max(width, len("fired"))
        print(f"controller {name}: {len(rows)} firings")
        print(f"{'step':>5}  {'time s':>12}  {'fired':<{width}}  places with token after firing")
        for row, label in zip(rows, labels, strict=True):
            places = ",".join(row.marking) or "(none)"
            print(f"{row.step:>5}  {row.time_s:>12.6f}  {label:<{width}}  {places}")


def cell_database(reader: TraceReader, cell: str | None) -> tuple[str, Database] | None:
    """The cell DBC the recording has attached (`dbc/CELL.generated.dbc`, else its only generated
    DBC) and its name; None without one."""
    generated = [item for item in reader.attachments() if item.name.endswith(".generated.dbc")]
    named = [item for item in generated if item.name == f"dbc/{cell}.generated.dbc"]
    chosen = named or (generated if len(generated) == 1 else [])
    if not chosen:
        return None
    dbc = chosen[0]
    try:
        database = cantools.database.load_string(dbc.data.decode(), database_format="dbc")
    except Exception as exc:  # cantools raises many kinds of errors for a bad file
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise InputError(f"attachment {dbc.name}: cannot load DBC: {reason}", reader.path) from None
    return dbc.name, database


def frame_kinds(attached: tuple[str, Database] | None) -> FrameKinds | None:
    """Each 11-bit identifier's kind, by its message's name in the attached cell DBC."""
    if attached is None:
        return None
    name, database = attached
    kinds: dict[int, str] = {}
    for frame_id, message in messages_by_id(database).items():
        if not message.is_extended_frame:
            kinds[frame_id] = _kind_of(message.name)
    return FrameKinds(name, kinds)


def announcer(attached: tuple[str, Database] | None) -> Announcer | None:
    """The Reports and Syncs of the attached cell DBC, and the global number in each (decoded by
    cantools, once per payload)."""
    if attached is None:
        return None
    signal_of = {Function.REPORT: "GlobalId", Function.SYNC: "SyncId"}
    messages = {}
    for frame_id, message in messages_by_id(attached[1]).items():
        parsed = parse_message_name(message.name)
        if parsed is not None and parsed.function in signal_of and not message.is_extended_frame:
            messages[frame_id] = (message, signal_of[parsed.function])
    seen: dict[tuple[int, bytes], int | None] = {}

    def number(frame_id: int, data: bytes) -> int | None:
        key = (frame_id, data)
        if key not in seen:
            message, signal = messages[frame_id]
            try:
                seen[key] = int(message.decode(data, decode_choices=False)[signal])
            except Exception:  # a damaged frame announces nothing
                seen[key] = None
        return seen[key]

    return Announcer(frozenset(messages), number)


def _kind_of(name: str) -> str:
    parsed = parse_message_name(name)
    if parsed is None:
        return OTHER
    if parsed.function in COORDINATOR_FUNCTIONS:
        return FROM_COORDINATOR if parsed.owner == SYSTEM_NODE else OTHER
    return KIND_OF_FUNCTION.get(parsed.function, OTHER)


def _print_wire(wire: WireReport, names: dict[int, str]) -> None:
    print(f"the simulated wire ({wire.frames} frames timed): load per {wire.window_s * 1e3:g} ms "
          f"{100 * wire.load_mean:.1f} % mean, {100 * wire.load_worst:.1f} % worst "
          f"(at {wire.worst_window_s:.3f} s); {wire.losses} arbitrations lost, {wire.errors} error frames")
    print("  latency, queued to last bit (ms): p50, p99, max; arbitrations lost")
    for (extended, frame_id), timing in sorted(wire.by_id.items()):
        key = f"0x{frame_id:08X}" if extended else f"0x{frame_id:03X}"
        name = "" if extended else names.get(frame_id, "")
        print(f"    {key:<10} {name:<16} {1e3 * timing.p50_s:8.3f} {1e3 * timing.p99_s:8.3f} "
              f"{1e3 * timing.max_s:8.3f}  {timing.losses}")


def _print_summary(s: TraceSummary, info: dict[str, str], names: dict[int, str]) -> None:
    print(f"{s.path}: {s.duration_s:.3f} s, {s.messages} messages")
    print(f"frames: {s.frames}" + (f" ({s.error_frames} error frames)" if s.error_frames else ""))
    if s.frames_by_id:
        print("  by identifier:")
        for key, count in s.frames_by_id.items():
            print(f"    {key:<10} {count:>9}")
    if s.frames_by_node:
        print("  by node:")
        for node, count in s.frames_by_node.items():
            print(f"    {node:<10} {count:>9}")
    if s.frames:
        _print_bus_load(s)
    print(f"rejected frames: {sum(s.rejected_by_reason.values())}" + _counts(s.rejected_by_reason))
    total = sum(sum(counts.values()) for counts in s.firings.values())
    print(f"firings: {total}")
    for controller, counts in s.firings.items():
        print(f"  {controller}: " + ", ".join(f"{t} {n}" for t, n in counts.items()))
    print(f"global firings {s.global_rounds()} (coordinator {s.global_rounds(COORDINATOR)}, "
          f"direct {s.global_rounds(DIRECT)})")
    if s.global_firings:
        print("  " + ", ".join(f"{gid} {n}" for gid, n in s.global_firings.items()))
    print(f"workpieces: {len(s.workpieces)}")
    for route in s.routes[:ROUTE_LINES]:
        print("  " + route_line(route))
    more = len(s.routes) - ROUTE_LINES
    if more > 0:
        print(f"  ... {more} more workpieces (--json lists every route)")
    _print_events("faults", s.faults)
    _print_events("holds", s.holds)
    if s.hold_report is not None:
        _print_bus_in_holds(s.hold_report, info)
    if s.wire is not None:
        _print_wire(s.wire, names)
    if s.rounds:
        print("global transitions, last Report/Sync to each participant's firing (ms): p50, max, worst node")
        for gid, rounds in s.rounds.items():
            node = max(rounds.by_node_max_s, key=rounds.by_node_max_s.__getitem__)
            print(f"  {gid:<5} {rounds.firings:>6} firings  {1e3 * rounds.p50_s:8.3f} "
                  f"{1e3 * rounds.max_s:8.3f}  {node}")
    if s.scan:
        print("scan lateness (ms): p50, p99, max; overruns of scans")
        for node, stats in s.scan.items():
            print(
                f"  {node:<10} {1e3 * stats['lateness_p50_s']:8.3f} {1e3 * stats['lateness_p99_s']:8.3f} "
                f"{1e3 * stats['lateness_max_s']:8.3f}   {stats['overruns']} of {stats['scans']}"
            )


def _print_bus_load(s: TraceSummary) -> None:
    print("bus load (classic frames: worst-case bit stuffing; CAN FD frames: bit for bit): "
          "mean, busiest second")
    if s.rates_from is not None and (s.fd_frames or s.bitrate):
        said = [f"{s.bitrate / 1000:g} kbit/s"] if s.bitrate else []
        if s.data_bitrate is not None:
            said.append(f"CAN FD data phase {s.data_bitrate / 1000:g} kbit/s")
        elif s.bitrate:
            said.append("no CAN FD data bit rate")
        print(f"  bit rates: {', '.join(said) or 'not said'} ({s.rates_from})")
    if s.fd_frames:
        print(f"  {s.fd_frames} CAN FD frames, {_switching(s)}")
    for rate, load in s.bus_load.items():
        mean, peak = 100 * load, 100 * s.bus_load_peak[rate]
        own = "  the recording's bit rate" if rate == s.bitrate else ""
        print(f"  {rate // 1000:>5} kbit/s  {mean:6.1f} %  {peak:6.1f} %{own}")


def _switching(s: TraceSummary) -> str:
    """What the FD frames' line says of their data phase."""
    if not s.switching_frames:
        return "none switching bit rate: the nominal rate throughout"
    if s.data_bitrate is None:
        return (f"{s.switching_frames} switching bit rate to a data bit rate the recording does not "
                f"say: counted at the nominal rate throughout, an upper bound")
    return f"{s.switching_frames} switching to the data bit rate after arbitration"


def route_line(route: WorkpieceRoute) -> str:
    """One workpiece on one line: in, each operation done and when, out (or where it is)."""
    parts = [f"#{route.workpiece} in {route.first_s:.2f}"]
    parts += [f"{_step_text(step)} {step.time_s:.2f}" for step in route.steps]
    parts.append(f"out {route.left_s:.2f}" if route.left_s is not None else f"at {route.position}")
    return "  ".join(parts)


def _step_text(step: RouteEntry) -> str:
    if step.program is not None:
        return f"{step.operation}({'+'.join(step.machines)},p{step.program})"
    return f"{step.operation}@{step.workplace}" if step.workplace else step.operation


def _counts(counts: dict[str, int]) -> str:
    return f" ({', '.join(f'{key} {n}' for key, n in counts.items())})" if counts else ""


def _print_events(title: str, events: tuple[Event, ...]) -> None:
    print(f"{title}: {len(events)}")
    for event in events:
        print(f"  {event.time_s:12.6f} s  {event.node or '-'}: {event.text}")


def _print_bus_in_holds(report: HoldReport, info: dict[str, str]) -> None:
    if not report.intervals:
        nodes = [n for n in info.get("nodes", "").split(",") if n]
        why = (" (this process does not run the system controller, which records holds)"
               if nodes and SYSTEM_CONTROLLER not in nodes else "")
        print(f"bus during holds: no hold recorded{why}")
        return
    source = f"kinds from {report.kinds_from}" if report.kinds_from else "no cell DBC attached: all other"
    print(f"bus during holds: frames/s in this recording, {FROM_COORDINATOR} = its Fire, Release, Resync "
          f"({source})")
    titles = " ".join(f"{kind:>{_width(kind)}}" for kind in RATE_COLUMNS)
    print(f"  {'':<9} {'from s':>10} {'length s':>10}  {titles}")
    for number, hold in enumerate(report.intervals, start=1):
        until = "" if hold.resumed else ", still holding at the end"
        more = f" (+{len(hold.reasons) - 1} more)" if len(hold.reasons) > 1 else ""
        row = _rates_row(f"hold {number}", f"{hold.start_s:10.3f}", hold.bus)
        print(f"{row}  {hold.reason}{more}{until}")
    print(_rates_row("holding", f"{'':>10}", report.holding))
    print(_rates_row("running", f"{'':>10}", report.running))


def _width(kind: str) -> int:
    return max(7, len(kind))


def _rates_row(label: str, start: str, rates: FrameRates) -> str:
    def rate(kind: str) -> str:
        value = rates.per_s(kind)
        return f"{'-':>{_width(kind)}}" if value is None else f"{value:{_width(kind)}.1f}"

    return f"  {label:<9} {start} {rates.duration_s:10.3f}  " + " ".join(rate(k) for k in RATE_COLUMNS)
