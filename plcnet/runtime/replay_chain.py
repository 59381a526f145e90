"""`plcnet replay --verify PART1 PART2 ...` (or a folder): a rotated recording verified as a chain.

Each part of a rotated recording (`--record-rotate`) verifies on its own, from the `/snapshot` it
begins with (`plcnet.runtime.replay`). That proves each part given its start; the chain proves the
starts: every part after the first begins exactly where the replay of the part before it ended,
controller by controller, in its retained state (marking, protocol rounds, counters...) and its
live state (input image, heartbeat bookkeeping), so the parts together prove the whole run.

The parts are ordered by their metadata `part`; they must be of one run (the same cell and
wall-clock start) and follow each other without a gap. Verdicts, in the order they are found:

- two files of different runs, or two with the same part number: bad input (`InputError`);
- a missing part (3 files given as parts 1, 2 and 4): `ChainReport.gap`, one line;
- the first part whose snapshot differs from where the part before ended: a `Divergence` at the
  snapshot's time on `/snapshot`, naming the part, the controller, the key, what the replay of the
  part before ended with ("expected") and what the snapshot holds ("found");
- the first divergence (or cut) inside a part, as `plcnet replay --verify` of that part says it.

Times in a live state are compared to the nanosecond a recording keeps (the run's float against
the replay's, read back from nanoseconds); the scan timing a heartbeat reports (`lateness_max_s`,
`overruns`) is the part's own replay's to check, not the chain's.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plcnet.errors import InputError
from plcnet.fieldbus import device_node
from plcnet.runtime.replay import VerifyReport, part_snapshot, verify_recording
from plcnet.runtime.replay_base import Divergence
from plcnet.trace.records import Snapshot, seconds_of
from plcnet.trace.replay import WALL_START, RecordedRun

TOPIC = Snapshot.TOPIC.topic
TIME_TOLERANCE_S = 1e-9  # a recording keeps nanoseconds
NOT_CHAINED = frozenset({"lateness_max_s", "overruns"})  # checked by each part's own replay


@dataclass(frozen=True)
class Link:
    """One part of the chain: its number, file and verification."""

    part: int
    path: str
    report: VerifyReport


@dataclass(frozen=True)
class ChainReport:
    """What verifying the parts as a chain found (`ok`: every part and every joint matches)."""

    links: tuple[Link, ...]
    joint: Divergence | None = None  # a snapshot that is not where the part before ended
    joint_path: str = ""
    gap: str | None = None  # a missing part, in words
    joints: int = 0  # snapshots compared with the end of the part before

    @property
    def failed(self) -> Link | None:
        """The first part whose own verification failed."""
        return next((link for link in self.links if not link.report.ok), None)

    @property
    def ok(self) -> bool:
        return self.gap is None and self.joint is None and self.failed is None

    def line(self) -> str:
        """What the chain compared, for a chain that holds."""
        parts = [link.part for link in self.links]
        span = f"parts {parts[0]}..{parts[-1]}" if len(parts) > 1 else f"part {parts[0]}"
        return (f"chain of {len(parts)} file(s), {span}: each part verified, each of its "
                f"{self.joints} snapshot(s) where the part before ended")


def chain_files(paths: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The files given, a folder standing for the `.mcap` files in it."""
    files: list[Path] = []
    for given in paths:
        path = Path(given)
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.suffix == ".mcap" and p.is_file())
            if not found:
                raise InputError("no .mcap recording in the folder", str(path))
            files.extend(found)
        else:
            files.append(path)
    return files


def _ordered(files: Sequence[Path]) -> tuple[list[tuple[int, Path]], str | None]:
    """The files by part number, and the gap in words if one is missing."""
    parts: dict[int, Path] = {}
    run_of: tuple[str, str] | None = None
    first: Path | None = None
    for path in files:
        run = RecordedRun(path)  # the reader opens the file only to read
        identity = (run.metadata.get("cell", ""), run.metadata.get(WALL_START, ""))
        if run_of is None:
            run_of, first = identity, path
        elif identity != run_of:
            raise InputError(f"not a part of the run {first} belongs to (cell {identity[0]!r}, "
                             f"started {identity[1] or 'at an unknown time'})", str(path))
        if run.part in parts:
            raise InputError(f"part {run.part} again (also {parts[run.part]})", str(path))
        parts[run.part] = path
    numbers = sorted(parts)
    missing = [n for n in range(numbers[0], numbers[-1] + 1) if n not in parts]
    gap = None
    if missing:
        named = ", ".join(map(str, missing))
        gap = (f"part(s) {named} of the rotated recording missing between parts {numbers[0]} and "
               f"{numbers[-1]}: the chain has a gap")
    return [(n, parts[n]) for n in numbers], gap


def _flat(value: Any, key: str = "") -> Iterator[tuple[str, Any]]:
    """Every leaf of a JSON value with its dotted key (lists as a whole)."""
    if isinstance(value, Mapping):
        for name in sorted(value):
            yield from _flat(value[name], f"{key}.{name}" if key else str(name))
    else:
        yield key, value


def _same(a: Any, b: Any) -> bool:
    """Equal JSON values, times (floats, in lists too: a fire log) to the nanosecond."""
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, int | float) and isinstance(b, int | float) and abs(a - b) <= TIME_TOLERANCE_S
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def first_difference(expected: Mapping[str, Any], found: Mapping[str, Any]) -> tuple[str, Any, Any] | None:
    """The first key (dotted, in sorted order) where two JSON states differ: key, expected, found."""
    want, have = dict(_flat(expected)), dict(_flat(found))
    for key in sorted(want.keys() | have.keys()):
        if key in NOT_CHAINED:
            continue
        a, b = want.get(key, "nothing"), have.get(key, "nothing")
        if not _same(a, b):
            return key, a, b
    return None


def _joint(before: Link, part: int, snapshot: Snapshot) -> Divergence | None:
    """Where `snapshot` (the start of `part`) is not where the replay of `before` ended."""
    time = seconds_of(snapshot.time_ns)
    report = before.report
    names = sorted(set(report.end_states) | set(snapshot.controllers))
    for name in names:
        document = snapshot.controllers.get(name)
        state = document.get("state") if isinstance(document, dict) else None
        ended = report.end_states.get(name)
        if ended is None or not isinstance(state, dict):
            return Divergence(time, name, TOPIC, f"part {part} to begin where part {before.part} ended",
                              f"{'no state' if state is None else 'a state'} for {name} in its snapshot")
        for what, expected, found in (("state", ended, state),
                                      ("live", report.end_live.get(name, {}), snapshot.live.get(name, {}))):
            difference = first_difference(expected, found)
            if difference is not None:
                key, want, have = difference
                return Divergence(
                    time, name, TOPIC,
                    f"{what}.{key} = {want!r} (where part {before.part}'s replay ended)",
                    f"{have!r} in part {part}'s snapshot",
                )
    if report.end_devices is not None and snapshot.devices:
        difference = first_difference(report.end_devices, snapshot.devices)
        if difference is not None:
            key, want, have = difference
            return Divergence(time, _device_of(key), TOPIC,
                              f"devices.{key} = {_short(want)} (where part {before.part}'s replay ended)",
                              f"{_short(have)} in part {part}'s snapshot")
    return None


def _device_of(key: str) -> str:
    """The node a key of the devices' saved state is about: a device, or the plant or emulator."""
    head, _, rest = key.partition(".")
    return device_node(rest.partition(".")[0]) if head == "devices" else head


def _short(value: Any, limit: int = 120) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _snapshot_of(part: int, path: Path) -> Snapshot:
    snapshot = part_snapshot(RecordedRun(path))
    if snapshot is None:
        raise InputError(f"part {part} has no /snapshot to begin from", str(path))
    return snapshot


def verify_chain(paths: Sequence[str | os.PathLike[str]]) -> ChainReport:
    """Verify the parts (files, or folders of them) as a chain; see the module docstring."""
    ordered, gap = _ordered(chain_files(paths))
    if gap is not None:
        return ChainReport((), gap=gap)
    links: list[Link] = []
    joints = 0
    snapshots = {part: _snapshot_of(part, path) for part, path in ordered[1:]}
    for part, path in ordered:
        if links:
            joint = _joint(links[-1], part, snapshots[part])
            joints += 1
            if joint is not None:
                return ChainReport(tuple(links), joint, str(path), joints=joints)
        # The devices' end is taken where the next part's snapshot took their state.
        following = snapshots.get(part + 1)
        taken = following.devices.get("emulator", {}).get("time") if following is not None else None
        until = None if taken is None else float(taken)
        link = Link(part, str(path), verify_recording(path, devices_until=until))
        links.append(link)
        if not link.report.ok:
            break
    return ChainReport(tuple(links), joints=joints)
