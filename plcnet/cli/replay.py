"""`plcnet replay FILE`: check a recording by re-executing it, or play its frames onto a bus.

- `--verify` (the default): rebuild the cell from the recording's attachments, re-execute every
  recorded controller on the simulated clock from its recorded inputs, and compare every frame it
  sends, every firing, gate change, rejection and event it logs with the recording, in order
  (heartbeats: every signal but their scan timing); and check the recording's views against each
  other: every frame a scan read was on the bus, sent before it by another node, every frame on the
  bus a controller receives was read by exactly one of its scans (or was in flight at the end,
  drained stale when a crashed controller resumed, or sent before the file began), and the decoded
  signals are those of the frames. The first line says what the cross-checks compared, the last what the
  re-execution compared: scans (cycles with work: the recorded scans that read frames or acted,
  not every cycle), frames sent byte for byte, heartbeat states, events and firings.
- `--external NODE=PROGRAM` (repeatable, with `--verify` of one recording): controller NODE is
  re-executed by `PROGRAM --lockstep` (the command split as a shell would) over the lockstep
  protocol (`plcnet.control.lockstep`) instead of plcnet's own, and compared the same way; the
  last line says which controllers ran external. A program that breaks the protocol (a wrong
  handshake, a line that is no output, no answer, an early exit) is bad input, named with the line
  it was answering. `python -m plcnet.runtime.lockstep CELL NODE` is the reference program.
- `--transcript NODE=FILE` (repeatable, with `--verify` of a bus record, `plcnet emulate
  --record`): controller NODE ran as another program on the bus and wrote its run down as a
  lockstep transcript (a generated controller's `--transcript FILE`); every step is re-executed
  by the cell's Python controller and compared line for line, and the frames it sent and read are
  cross-checked with the bus record (`plcnet.runtime.replay_transcript`). One line per controller.
- `--bus INTERFACE:CHANNEL [--speed X]`: send the recorded CAN frames (`/can/frames`, the bus as
  it was seen) onto the bus with their original timing, X times faster (absolute deadlines, like
  can-utils' canplayer), and print how late the frames went out.

- `--verify PART1 PART2 ...` or `--verify FOLDER`: the parts of a rotated recording
  (`--record-rotate`), ordered by their part number, verified as a chain: each part re-executed
  from the `/snapshot` it begins with, and each snapshot checked against the state the replay of
  the part before ended in (the first difference: time, controller, `/snapshot`, the key, what the
  part before ended with and what the snapshot holds). A missing part is a gap in the chain.

Exit codes: 0 everything matches (or every frame was sent); 1 the first divergence, printed as
one line with the time, the node, the topic, what was expected there and what the recording
holds (`divergence at t=12.345678 s R /control/inputs: expected ..., found ...`); also 1 for
a gap in a chain of parts, and for a cut recording (its writer killed), after verifying (or
playing) every complete chunk, with a line saying the byte it was cut at; 2 bad input (not an
MCAP recording, a damaged record, named with its topic and log time, no plcnet run metadata or
attachments, a bad --bus or --speed, parts of different runs).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from plcnet.errors import InputError
from plcnet.fieldbus.keyfile import read_key_file


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "replay",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("files", nargs="+", metavar="FILE",
                        help="MCAP recording; with --verify, several parts of a rotated recording, or "
                             "a folder of them, verified as a chain")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--verify", action="store_true", help="re-execute and compare (the default)")
    mode.add_argument("--bus", metavar="INTERFACE:CHANNEL", help="play the recorded frames onto this bus")
    parser.add_argument("--speed", type=float, default=1.0, metavar="X",
                        help="with --bus: play X times faster than recorded (default 1)")
    parser.add_argument("--external", action="append", default=[], metavar="NODE=PROGRAM",
                        help="with --verify: controller NODE is run by 'PROGRAM --lockstep' over the "
                             "lockstep protocol (repeatable)")
    parser.add_argument("--transcript", action="append", default=[], metavar="NODE=FILE",
                        help="with --verify of a bus record: controller NODE's transcript, re-executed "
                             "and cross-checked with the record (repeatable)")
    parser.add_argument("--keys", metavar="FILE",
                        help="with --verify: the cell's key file; a secured recording's MACs are checked "
                             "(without it they are not, and the replay says so)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    files: list[str] = args.files
    external = _external(args.external, files[0])
    if args.keys is not None and (args.bus is not None or args.transcript or len(files) > 1
                                  or Path(files[0]).is_dir()):
        raise InputError("--keys goes with --verify of one recording (frames played onto a bus "
                         "keep their MACs)", files[0])
    if args.transcript:
        if external or args.bus is not None or len(files) > 1:
            raise InputError("--transcript needs --verify of one bus record, without --external", files[0])
        return _verify_transcripts(files[0], _external(args.transcript, files[0], "--transcript", "FILE"))
    if external and args.bus is not None:
        raise InputError("--external needs --verify, not --bus", files[0])
    if args.bus is None:
        if args.speed != 1.0:
            raise InputError("--speed needs --bus", files[0])
        if len(files) > 1 or Path(files[0]).is_dir():
            if external:
                raise InputError("--external: external controllers verify one whole recording, "
                                 "not the parts of a rotated one (for now)", files[0])
            return _verify_chain(files)
        return _verify(files[0], external, args.keys)
    if len(files) > 1:
        raise InputError("--bus plays one recording, not several", files[1])
    return _play(files[0], args.bus, args.speed)


def _external(specs: list[str], path: str, option: str = "--external",
              what: str = "PROGRAM") -> dict[str, str]:
    """`NODE=PROGRAM` (or `NODE=FILE`) arguments as a mapping (each node once)."""
    external: dict[str, str] = {}
    for spec in specs:
        node, equals, program = spec.partition("=")
        node, program = node.strip(), program.strip()
        if not equals or not node or not program:
            raise InputError(f"{option} {spec!r}: not NODE={what}", path)
        if node in external:
            raise InputError(f"{option} {node}: given twice", path)
        external[node] = program
    return external


def _verify(path: str, external: dict[str, str] | None = None, keys: str | None = None) -> int:
    from plcnet.runtime.replay import verify_recording

    key = read_key_file(keys).key if keys is not None else None
    report = verify_recording(path, external=external, key=key)
    lines = report.lines()
    if report.divergence is not None:
        print(f"plcnet replay: {lines[0]}", file=sys.stderr)
        print(lines[1])
        return 1
    cut = report.truncation is not None  # then the last line says where the recording was cut
    print("\n".join(lines[:-1] if cut else lines))
    if cut:
        print(f"plcnet replay: {lines[-1]}", file=sys.stderr)
        return 1
    return 0


def _verify_transcripts(path: str, transcripts: dict[str, str]) -> int:
    from plcnet.runtime.replay_transcript import verify_transcripts

    report = verify_transcripts(path, transcripts)
    lines = report.lines()
    if report.divergence is not None:
        print(f"plcnet replay: {path}: {lines[0]}", file=sys.stderr)
        return 1
    print("\n".join(report.checked))
    for line in lines[len(report.checked):]:
        print(f"plcnet replay: {line}", file=sys.stderr)
    return 1 if report.cut else 0


def _verify_chain(paths: list[str]) -> int:
    from plcnet.runtime.replay_chain import verify_chain

    chain = verify_chain(paths)
    if chain.gap is not None:
        print(f"plcnet replay: {' '.join(paths)}: {chain.gap}", file=sys.stderr)
        return 1
    for link in chain.links:
        lines = link.report.lines()
        if link.report.divergence is not None:
            print(f"plcnet replay: {lines[0]}", file=sys.stderr)
            print(lines[1])
            return 1
        cut = link.report.truncation is not None
        print("\n".join(lines[:-1] if cut else lines))
        if cut:
            print(f"plcnet replay: {lines[-1]}", file=sys.stderr)
            return 1
    if chain.joint is not None:
        print(f"plcnet replay: {chain.joint_path}: divergence at {chain.joint.line()}", file=sys.stderr)
        return 1
    print(chain.line())
    return 0


def _play(path: str, spec: str, speed: float) -> int:
    from plcnet.fieldbus import open_bus
    from plcnet.trace.playback import play
    from plcnet.trace.reader import TraceReader

    if not speed > 0 or speed == float("inf"):
        raise InputError(f"--speed {speed}: must be a positive number", path)
    reader = TraceReader(path)
    bus = open_bus(spec)
    try:
        with _stop_on_signals() as stopped:
            report = play(reader.frames(), bus, speed, stop=stopped)
    finally:
        bus.shutdown()
    print(f"{path} -> {spec} at {speed:g}x: {report.line()}")
    if reader.truncation is not None:
        print(f"plcnet replay: truncated: {reader.truncation.line()}; played up to there", file=sys.stderr)
        return 1
    return 1 if report.failed else 0


@contextmanager
def _stop_on_signals() -> Iterator[Callable[[], bool]]:
    """SIGTERM/SIGINT end the playback after the frame in flight, and the bus closes cleanly."""
    received: list[int] = []
    previous = {
        sig: signal.signal(sig, lambda signum, _frame: received.append(signum))
        for sig in (signal.SIGTERM, signal.SIGINT)
    }
    try:
        yield lambda: bool(received)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
