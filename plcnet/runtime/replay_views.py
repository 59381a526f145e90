"""The views of one recording checked against each other: the bus, what each scan read, decoded.

A recording holds the bus more than once: `/can/frames` (every frame as it went on the wire,
recorded by its sender, or by the bus monitor for senders in other processes), `/control/inputs`
(the raw frames each scan of a controller drained from its port) and `/can/decoded` (the signals
of every frame on `/can/frames`). They must tell one story:

- `InputViews`: every frame a scan read is on `/can/frames`, byte for byte (id, flags, dlc, data),
  sent at or before that scan (equal times: earlier in the file) by a node other than the reader;
  and every frame on `/can/frames` the reader's port accepts (its acceptance filters: what the
  controller reads; none in recordings made before filters) is read by exactly
  one of the reader's drains. The exceptions are checked, not excused, and counted: frames still
  in flight when the recording ends (or where it was cut), frames a crashed controller's resume
  drained as stale (a drain of their own on record), and frames a controller read that were sent
  before the recording began (only in a file that does not begin the run: a later part of a
  rotated recording, or a part replayed from a snapshot; and, on a bus shared with other
  processes, frames of those processes in a controller's first drain, sent before the bus monitor
  listened). In a recording whose frames carry the run's clock, each frame inside an input image
  is stamped with the time its scan drained it.
- The wire's fates (`/can/fate`, written by a fault injector between a sender and the wire:
  `plcnet.trace.records.FrameFate`): a frame lost is on the wire for nobody, a corrupted one
  carries its damaged bytes, a duplicated one is on it once more (at its copy's time), a delayed
  one only from its delivery. Each fate must be of a frame its sender recorded at that instant
  (`wire_fates`), in an order an injector can do them (one corruption before any copy; a loss or
  a delay alone), else it is a divergence; and readers are held to the frames as the wire carried
  them, so a fate that says other than what was read (damaged bytes no reader got, a "lost" frame
  a scan read) is a divergence as well.
- A controller killed and started again (a `/snapshot` of `RESTART_PART` naming it): the frames
  its old process had not read went with it (counted), and the new one reads on from there.
- `DecodedView`: every record on `/can/decoded` is the decode, with the attached DBC, of a frame
  on `/can/frames` of the same time, and every frame that decodes has its record.

How strictly the reads are matched depends on how the bus delivers:

- exact (the simulated clock, or one process on python-can's `virtual` bus without a state
  writer thread): every node runs on one scheduler and the bus delivers a frame to every other
  bus object when it is sent, so a controller's drains read, in order, exactly the frames that
  other nodes recorded since its last drain: no more, no fewer, none reordered.
- shared (any other bus, or senders in other processes): a frame goes through a kernel or a
  server and arrives a little later, and the bus monitor stamps a frame of another process when
  its own connection received it, which may be after a scan here read it. Each frame read is matched with the
  earliest unread frame of the same content; frames of this process must be on record at or
  before the scan; a frame of another process may be on record up to `MONITOR_LAG_S` after the
  scan that read it (the monitor and the node hear the bus through separate connections, a few
  milliseconds apart; the window is kept well under the time an alive counter takes to come round,
  so a frame read before the monitor listened is not taken for the next one of the same content);
  a frame of another process read before the monitor recorded any frame of another process
  predates its listening (a node's connection may be up before the monitor's) and counts as sent
  before the file; a frame not read by any drain of its reader that began more than
  `ARRIVAL_WINDOW_S` after it was
  recorded vanished. A host that holds the monitor's thread or a
  frame longer than that cannot be recorded truthfully, and verification says so.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from cantools.database.can import Database

from plcnet.runtime.replay_base import Describer, Divergence, FrameKey, frame_key
from plcnet.trace.records import (
    NS_PER_S,
    RESTART_PART,
    CanDecoded,
    CanFrame,
    ControlInputs,
    FrameFate,
    RawFrame,
    Snapshot,
    TraceRecord,
)
from plcnet.trace.records.fate import CORRUPTED, DELAYED, DUPLICATED, LOST
from plcnet.trace.replay import seconds

ARRIVAL_WINDOW_S = 1.0  # on a shared bus: the longest a frame may take from its record to a read
MONITOR_LAG_S = 0.2  # on a shared bus: the longest the monitor may record a frame after a scan read it
# With the bus's receive time as the monitor's stamp, a frame is on record at or before the scan that
# read it, but for the mapping of the bus's clock onto the run's (`plcnet.clock.WallStamps`).
STAMP_TOLERANCE_S = 0.005
INPUTS, DECODED, FATES = ControlInputs.TOPIC.topic, CanDecoded.TOPIC.topic, FrameFate.TOPIC.topic

Accepts = Callable[[RawFrame], bool]
_Drained = tuple[Divergence | None, int]  # the divergence, and the frames not yet counted as read


@dataclass
class ViewCounts:
    """What the cross-checks compared: frames on the bus, decoded records, frames read by scans
    (and drained at a resume), frames left in flight at the end, read but sent before the file."""

    frames: int = 0
    decoded: int = 0
    reads: int = 0
    stale: int = 0
    in_flight: int = 0
    carried: int = 0
    fates: int = 0  # what the wire did to frames (lost, corrupted, duplicated, delayed), honoured
    killed: int = 0  # unread by a controller when it was killed (and restarted)


@dataclass(slots=True, eq=False)
class _Sent:
    """A frame on `/can/frames` that a reader has yet to read."""

    key: FrameKey
    time_ns: int
    sender: str | None
    monitored: bool  # recorded by the bus monitor (another process's frame, stamped on arrival)
    frame: RawFrame
    order: int = 0  # its place in the file
    matched: bool = False


@dataclass(slots=True, eq=False)
class _Read:
    """A frame a drain read that no frame on record matches yet (shared bus only)."""

    key: FrameKey
    time_ns: int
    frame: RawFrame
    first_drain: bool


@dataclass(eq=False)
class _Reader:
    name: str
    accepts: Accepts
    queue: deque[_Sent] = field(default_factory=deque)  # not yet read, in file order
    by_key: dict[FrameKey, deque[_Sent]] = field(default_factory=dict)  # shared bus: unread by content
    pending: deque[_Read] = field(default_factory=deque)
    # Monitored frames matched with a read that could also have gone unmatched (a first drain's,
    # or one before the monitor listened): a later read of the same content may take one back.
    lenient: dict[FrameKey, deque[_Sent]] = field(default_factory=dict)
    # Frames unread when its controller was killed and started again, sent within the arrival
    # window before: on a timed wire still on their way, so the new process may read them (or
    # not: the old one's port may have had them), never missed.
    in_flight: dict[FrameKey, deque[_Sent]] = field(default_factory=dict)
    drains: int = 0


Fates = dict[int, list[FrameFate]]  # a record's index in its instant -> the fates of its frame


def wire_fates(records: Sequence[TraceRecord]) -> tuple[Fates, FrameFate | None]:
    """Each frame sent at this instant (its index in `records`) with its fates on record, and the
    first fate of no frame: of a frame no record of this instant shows its node sending (before
    or after the fate: a frame sent from a scan is on record before it goes out, one sent outside
    a scan once it went), or one an injector cannot have done (after a loss or a delay, a
    corruption after a copy)."""
    fates: Fates = {}
    if not any(type(record) is FrameFate for record in records):
        return fates, None
    sent: dict[tuple[str | None, FrameKey], list[int]] = {}
    said: list[FrameFate] = []
    for index, record in enumerate(records):
        if type(record) is CanFrame:
            if record.direction == "tx":
                sent.setdefault((record.node, frame_key(record.frame)), []).append(index)
        elif type(record) is FrameFate:
            said.append(record)
    for fate in said:
        for candidate in sent.get((fate.node, frame_key(fate.frame)), ()):
            if _may_follow(fates.get(candidate, []), fate.fate):
                fates.setdefault(candidate, []).append(fate)
                break
        else:
            return fates, fate
    return fates, None


def _may_follow(done: list[FrameFate], fate: str) -> bool:
    """Whether an injector can do `fate` to a frame after `done` (its order: a loss or a delay
    is all that happens to a frame; a corruption comes first, copies after it)."""
    if not done:
        return True
    return fate == DUPLICATED and all(f.fate in (CORRUPTED, DUPLICATED) for f in done)


def fate_text(describe: Describer, fate: FrameFate) -> str:
    by = fate.node or "an unknown sender"
    return f"{describe.raw(fate.frame)} sent by {by}: {fate.describe()}"


def port_filter(filters: Sequence[Mapping[str, Any]] | None) -> Accepts:
    """Which frames a port with these acceptance filters receives (none: every frame), with
    python-can's own rule (`BusABC._matches_filters`)."""
    if not filters:
        return lambda _frame: True
    rules = [(f.get("extended"), f["can_id"], f["can_mask"]) for f in filters]
    if all(extended is False and mask == 0x7FF for extended, _, mask in rules):
        ids = frozenset(can_id & 0x7FF for _, can_id, _ in rules)  # a node's usual filters: its ids

        def accepts_id(frame: RawFrame) -> bool:
            return not frame.extended and frame.frame_id in ids

        return accepts_id

    def accepts(frame: RawFrame) -> bool:
        for extended, can_id, can_mask in rules:
            if extended is not None and extended != frame.extended:
                continue
            if (can_id ^ frame.frame_id) & can_mask == 0:
                return True
        return False

    return accepts


class InputViews:
    """What each controller's scans read against the bus on record (a `Replayer`)."""

    def __init__(
        self,
        readers: dict[str, Accepts],
        describe: Describer,
        *,
        exact: bool,
        carried_in: bool,
        local_senders: Iterable[str],
        monitored: bool,
        stamps: bool,
        received_stamps: bool = False,
    ) -> None:
        """`readers`: each replayed controller and what its port accepts; `carried_in`: the file
        does not begin the run; `local_senders`: the DBC nodes of this process (a frame in a first
        drain from any other may predate the monitor, when `monitored`); `stamps`: frames inside
        input images carry their drain's time; `received_stamps`: the monitor stamped each frame
        with when the bus received it, so a read that may go unmatched (a frame of a first drain,
        perhaps never heard by the monitor) is not given a frame the bus received after it.

        A read of another process's frame after the monitor's last record waits for the end of
        the walk: in a file cut by a kill (known only then), what the monitor's thread had not yet
        written went with the cut, and such a read is in flight."""
        self.readers = {name: _Reader(name, accepts) for name, accepts in readers.items()}
        self.describe = describe
        self.exact = exact
        self.carried_in = carried_in
        self.local = frozenset(local_senders)
        self.monitored = monitored
        self.stamps = stamps
        self.lag_ns = int(MONITOR_LAG_S * NS_PER_S) if monitored else 0
        tolerance = int(STAMP_TOLERANCE_S * NS_PER_S)
        self.lenient_lag_ns = min(self.lag_ns, tolerance) if received_stamps else self.lag_ns
        self.received_stamps = received_stamps
        self._monitored_ns = -1  # the latest frame of another process on record so far
        self._order = 0
        self.window_ns = int(ARRIVAL_WINDOW_S * NS_PER_S)
        self.counts = ViewCounts()
        self._heard_ns: int | None = None  # when the monitor recorded its first frame from elsewhere
        self._end_ns = 0  # the latest record walked
        # Copies and delayed frames the wire carries later: (time, order, sender, frame).
        self._due: list[tuple[int, int, str | None, RawFrame]] = []
        self._sender_of: dict[int, str | None] = {
            frame_id: (message.senders[0] if message.senders else None)
            for frame_id, message in describe.messages.items()
        }

    # -- the walk ----------------------------------------------------------------------------

    def step(self, records: Sequence[TraceRecord]) -> Divergence | None:
        if records:
            self._end_ns = max(self._end_ns, records[-1].time_ns)
            self._deliver(records[0].time_ns)
        fates, stray = wire_fates(records)
        if stray is not None:
            expected = (f"a frame {stray.node or 'its sender'} sent at t={seconds(stray.time_ns):.6f} s on "
                        f"/can/frames, with fates an injector can give it")
            return Divergence(seconds(stray.time_ns), stray.node or "bus", FATES, expected,
                              fate_text(self.describe, stray))
        for index, record in enumerate(records):
            divergence = None
            if isinstance(record, CanFrame):
                self._on_bus(record, fates.get(index))
            elif isinstance(record, ControlInputs) and record.node in self.readers:
                divergence = self._drain(self.readers[record.node], record)
            elif type(record) is Snapshot and record.part == RESTART_PART:
                self._restarted(record)
            if divergence is not None:
                return divergence
        if not self.exact and records:
            return self._expire(records[0].time_ns)
        return None

    def finish(self, truncated: bool) -> Divergence | None:
        """The end of the walk. In a file cut short (a killed process), a frame read within the
        monitor's lag of the cut may have had its record in what was lost: in flight, not gone.
        A copy or a delayed frame due after the last record never reached the wire on record."""
        self.counts.in_flight += len(self._due)
        self._due.clear()
        for reader in self.readers.values():
            while reader.pending:
                read = reader.pending.popleft()
                if truncated and (self._end_ns - read.time_ns <= self.lag_ns or self._past_monitor(read)):
                    self.counts.in_flight += 1
                    continue
                divergence = self._unmatched(reader, read)
                if divergence is not None:
                    return divergence
            self.counts.in_flight += sum(1 for sent in reader.queue if not sent.matched)
        return None

    # -- the bus -----------------------------------------------------------------------------

    def _on_bus(self, record: CanFrame, fates: list[FrameFate] | None = None) -> None:
        self.counts.frames += 1
        frame = record.frame
        monitored = record.direction == "rx"
        if monitored and self._elsewhere(frame):
            if self._heard_ns is None:
                self._heard_ns = record.time_ns
            self._monitored_ns = max(self._monitored_ns, record.time_ns)
        if not fates:
            self._put(record.node, record.direction, frame, monitored)
            return
        self.counts.fates += len(fates)
        carried = frame
        for fate in fates:  # in the order the injector did them (`wire_fates`)
            if fate.fate == CORRUPTED:
                carried = fate.on_wire()
            elif fate.fate == DUPLICATED and fate.at_ns == record.time_ns:
                self._put(record.node, record.direction, carried, monitored)
            elif fate.fate in (DUPLICATED, DELAYED):
                late = replace_time(carried, fate.at_ns)
                heapq.heappush(self._due, (late.time_ns, self._order, record.node, late))
                self._order += 1
        if fates[0].fate not in (LOST, DELAYED):
            self._put(record.node, record.direction, carried, monitored)

    def _deliver(self, now_ns: int) -> None:
        """Put on the bus the copies and delayed frames due by this instant (before its records)."""
        due = self._due
        while due and due[0][0] <= now_ns:
            _, _, node, frame = heapq.heappop(due)
            self._put(node, "tx", frame, False)

    def _put(self, node: str | None, direction: str, frame: RawFrame, monitored: bool) -> None:
        """A frame on the wire: for each reader whose port accepts it, one to read."""
        key = frame_key(frame)
        self._order += 1
        for reader in self.readers.values():
            if (direction == "tx" and node == reader.name) or not reader.accepts(frame):
                continue
            sent = _Sent(key, frame.time_ns, node, monitored, frame, self._order)
            if not self.exact and monitored and self._read_earlier(reader, sent):
                continue
            reader.queue.append(sent)
            if not self.exact:
                reader.by_key.setdefault(key, deque()).append(sent)

    def _read_earlier(self, reader: _Reader, sent: _Sent) -> bool:
        """A frame of another process a scan here read before the monitor recorded it (the
        earliest such read that must be matched, else the earliest that need not be)."""
        reads, lenient = [], []
        for read in reader.pending:
            if read.key != sent.key or sent.time_ns - read.time_ns > self.lag_ns:
                continue
            may_go = self._may_go_unmatched(read)
            if may_go and sent.time_ns - read.time_ns > self.lenient_lag_ns:
                continue  # the bus received it after that read: a later read's frame
            reads.append(read)
            lenient.append(may_go)
        if not reads:
            return False
        index = lenient.index(False) if False in lenient else 0
        read = reads[index]
        reader.pending.remove(read)
        self.counts.reads += 1
        if lenient[index]:
            sent.matched = True
            reader.lenient.setdefault(sent.key, deque()).append(sent)
        return True

    def _may_go_unmatched(self, read: _Read) -> bool:
        return self._needs_no_match(read.frame, read.time_ns, read.first_drain)

    def _needs_no_match(self, frame: RawFrame, time_ns: int, first_drain: bool) -> bool:
        """A read that no frame on record needs to match: a first drain's (frames sent before the
        file, or before the monitor listened), or one before the monitor heard anything."""
        elsewhere = self._elsewhere(frame)
        deaf = elsewhere and (self._heard_ns is None or time_ns < self._heard_ns)
        return deaf or (first_drain and (self.carried_in or elsewhere))

    def _take_back(self, reader: _Reader, key: FrameKey, time_ns: int) -> bool:
        """A read with no frame left to match takes a monitored frame of its content from a read
        that may go unmatched (a frame that repeats its content, the counter come round, within
        the monitor's lag of an old one left in a first drain)."""
        taken = reader.lenient.get(key)
        while taken and time_ns - taken[0].time_ns > self.lag_ns:
            taken.popleft()
        if not taken:
            return False
        taken.popleft()
        self.counts.carried += 1  # the earlier read: sent before the file, after all
        return True

    def _restarted(self, snapshot: Snapshot) -> None:
        """Controllers killed and started again: what the old process had not read went with it
        (its port closed), as did what a fault injector on its port still held back (a copy or a
        delayed frame not yet on the wire); the new one reads from here as a first drain does, and
        may read a frame sent shortly before that was still on the wire (`_Reader.in_flight`)."""
        for name in snapshot.controllers:
            # Its copies and delayed frames still held went with its port too.
            held = [due for due in self._due if due[2] == name]
            if held:
                self.counts.killed += len(held)
                self._due = [due for due in self._due if due[2] != name]
                heapq.heapify(self._due)
            reader = self.readers.get(name)
            if reader is None:
                continue
            unread = [sent for sent in reader.queue if not sent.matched]
            self.counts.killed += len(unread)
            reader.in_flight = {}
            for sent in unread:
                if snapshot.time_ns - sent.time_ns <= self.window_ns:
                    reader.in_flight.setdefault(sent.key, deque()).append(sent)
            reader.queue.clear()
            reader.by_key.clear()
            reader.pending.clear()
            reader.lenient.clear()
            reader.drains = 0

    # -- a drain -----------------------------------------------------------------------------

    def _drain(self, reader: _Reader, record: ControlInputs) -> Divergence | None:
        first = reader.drains == 0
        reader.drains += 1
        if self.stamps:
            for raw in record.frames:
                if raw.time_ns != record.time_ns:
                    drained = seconds(record.time_ns)
                    expected = f"{self.describe.raw(raw)} stamped t={drained:.9f} s (its drain's time)"
                    return self._diverge(record, expected, f"it stamped t={seconds(raw.time_ns):.9f} s")
        drain = self._exact_drain if self.exact else self._shared_drain
        divergence, uncounted = drain(reader, record, first)
        if divergence is None:
            matched = len(record.frames) - uncounted
            if getattr(record, "stale", False):
                self.counts.stale += matched
            else:
                self.counts.reads += matched
        return divergence

    def _exact_drain(self, reader: _Reader, record: ControlInputs, first: bool) -> _Drained:
        """Exactly the frames recorded since the reader's last drain, in order (a file that does
        not begin the run: its first drain may begin with frames sent before the file)."""
        frames, queue = record.frames, reader.queue
        carried = max(len(frames) - len(queue), 0) if first and self.carried_in else 0
        for index, raw in enumerate(frames[carried:]):
            if index >= len(queue):
                expected = "no more frames (nothing else was on the bus since its last drain)"
                return self._diverge(record, expected, self.describe.raw(raw)), 0
            sent = queue[index]
            if sent.key != frame_key(raw):
                return self._diverge(record, self._sent(sent), self.describe.raw(raw)), 0
        if len(frames) - carried < len(queue):
            sent = queue[len(frames) - carried]
            return self._diverge(record, self._sent(sent), "nothing (the drain did not read it)"), 0
        queue.clear()
        self.counts.carried += carried
        return None, carried

    def _shared_drain(self, reader: _Reader, record: ControlInputs, first: bool) -> _Drained:
        """Each frame read is the earliest unread one of its content (in a first drain, frames of
        other processes are matched from its end: `_align_from_the_end`); a frame recorded long
        enough before this drain and never read vanished."""
        pending = 0
        aligned = self._align_from_the_end(reader, record.frames) if first and self.received_stamps else None
        for index, raw in enumerate(record.frames):
            key = frame_key(raw)
            if aligned is not None and (index in aligned or self._elsewhere(raw)):
                sent = aligned.get(index)  # none: from before the monitor listened
            else:
                waiting = reader.by_key.get(key)
                sent = waiting.popleft() if waiting else None
                if waiting is not None and not waiting:
                    del reader.by_key[key]
                if sent is None and reader.in_flight.get(key):
                    sent = reader.in_flight[key].popleft()  # sent before its restart, arrived after
                    self.counts.killed -= 1
            if sent is not None:
                sent.matched = True
                if sent.monitored and self._needs_no_match(raw, record.time_ns, first):
                    # A first drain's read may be of a frame the monitor never heard, and the
                    # monitor's frame of its content the one a later read got: that read may take
                    # it back (a bus's receive time can be before a drain that did not have it yet).
                    reader.lenient.setdefault(key, deque()).append(sent)
            elif not self._needs_no_match(raw, record.time_ns, first) and self._take_back(
                reader, key, record.time_ns
            ):
                pass
            elif self.lag_ns or (first and self.carried_in):
                reader.pending.append(_Read(key, record.time_ns, raw, first))
                pending += 1  # counted once it is matched
            else:
                expected = "a frame on /can/frames that another node sent at or before the scan"
                return self._diverge(record, expected, self.describe.raw(raw)), 0
        queue = reader.queue
        while queue and queue[0].matched:
            queue.popleft()
        if queue and record.time_ns - queue[0].time_ns > self.window_ns:
            return self._diverge(record, self._sent(queue[0]), "nothing (no drain read it)"), 0
        return None, pending

    def _align_from_the_end(self, reader: _Reader, frames: Sequence[RawFrame]) -> dict[int, _Sent]:
        """A first drain's reads matched with the frames on record, from its last read backwards,
        each to the latest unread frame of its content before the one the next read got.

        Only frames of other processes, which the monitor records in the order the bus received
        them. A first drain may hold a long backlog, most of it from before the monitor listened,
        and its reads are the bus's frames in order: its end is what the monitor heard first. Matched
        from the front, a backlog's repeats of a content (the alive counter comes round) would take
        the monitor's frames that the drain had not reached, and that the next drain read."""
        aligned: dict[int, _Sent] = {}
        bound: int | None = None
        for index in range(len(frames) - 1, -1, -1):
            if not self._elsewhere(frames[index]):
                continue  # this process's frames: recorded as sent, not in the order they arrived
            key = frame_key(frames[index])
            waiting = reader.by_key.get(key)
            earlier = (sent for sent in reversed(waiting or ())
                       if sent.monitored and (bound is None or sent.order < bound))
            pick = next(earlier, None)
            if pick is None:
                continue  # from before the monitor listened, or not on record yet: as unmatched
            waiting.remove(pick)  # type: ignore[union-attr]
            if not waiting:
                del reader.by_key[key]
            aligned[index] = pick
            bound = pick.order
        return aligned

    def _expire(self, now_ns: int) -> Divergence | None:
        """Reads no frame on record matched within the arrival window."""
        for reader in self.readers.values():
            while reader.pending and now_ns - reader.pending[0].time_ns > self.lag_ns:
                if self._past_monitor(reader.pending[0]):
                    break  # the monitor has not got past it yet (or never will, in a cut file): `finish`
                divergence = self._unmatched(reader, reader.pending.popleft())
                if divergence is not None:
                    return divergence
        return None

    def _past_monitor(self, read: _Read) -> bool:
        """A read of another process's frame that no record of the monitor's so far is later than."""
        return self._elsewhere(read.frame) and read.time_ns + self.lenient_lag_ns > self._monitored_ns

    def _unmatched(self, reader: _Reader, read: _Read) -> Divergence | None:
        if self._may_go_unmatched(read):
            self.counts.carried += 1
            return None
        return Divergence(seconds(read.time_ns), reader.name, INPUTS,
                          "a frame on /can/frames that another node sent at or before the scan",
                          self.describe.raw(read.frame))

    def _elsewhere(self, frame: RawFrame) -> bool:
        """A frame of a sender outside this process (a monitor hears it only once it listens)."""
        if not self.monitored:
            return False
        sender = None if frame.extended else self._sender_of.get(frame.frame_id)
        return sender not in self.local

    # -- words -------------------------------------------------------------------------------

    def _sent(self, sent: _Sent) -> str:
        by = sent.sender or "an unknown sender"
        return f"{self.describe.raw(sent.frame)} (sent by {by} at t={seconds(sent.time_ns):.6f} s)"

    def _diverge(self, record: ControlInputs, expected: str, found: str) -> Divergence:
        return Divergence(seconds(record.time_ns), record.node, INPUTS, expected, found)


def replace_time(frame: RawFrame, time_ns: int | None) -> RawFrame:
    """`frame` at another time (a copy's or a delayed frame's on the wire)."""
    if time_ns is None or time_ns == frame.time_ns:
        return frame
    return RawFrame(time_ns, frame.frame_id, frame.extended, frame.remote, frame.error, frame.fd,
                    frame.brs, frame.esi, frame.dlc, frame.data, frame.channel)


class DecodedView:
    """`/can/decoded` against a fresh decode of `/can/frames` with the attached DBC (a `Replayer`)."""

    def __init__(self, database: Database, describe: Describer) -> None:
        self.describe = describe
        self.database = database
        self.counts = ViewCounts()
        # Frames of the latest instant without their decoded records: a divergence unless the
        # file ends there and was cut (a kill between the two records; known only at the end).
        self._undecoded: tuple[Divergence, int] | None = None

    def step(self, records: Sequence[TraceRecord]) -> Divergence | None:
        if self._undecoded is not None:
            return self._undecoded[0]  # the file went on past that instant: not the cut
        waiting: deque[tuple[CanFrame, CanDecoded]] = deque()
        for record in records:
            if isinstance(record, CanFrame):
                expected = self._decode(record)
                if expected is not None:
                    waiting.append((record, expected))
            elif isinstance(record, CanDecoded):
                match = next((item for item in waiting if item[1].frame_id == record.frame_id), None)
                if match is None:
                    return Divergence(seconds(record.time_ns), record.node or "bus", DECODED,
                                      "nothing (no frame of this id and time on /can/frames)",
                                      _decoded(record))
                waiting.remove(match)
                frame, expected = match
                if expected != record:
                    source = f" (decoded from {self.describe.raw(frame.frame)})"
                    return Divergence(seconds(record.time_ns), record.node or "bus", DECODED,
                                      _decoded(expected) + source, _decoded(record))
                self.counts.decoded += 1
        if waiting:
            frame, expected = waiting[0]
            divergence = Divergence(seconds(frame.time_ns), frame.node or "bus", DECODED, _decoded(expected),
                                    "nothing")
            self._undecoded = divergence, len(waiting)
        return None

    def finish(self, truncated: bool) -> Divergence | None:
        if self._undecoded is None:
            return None
        if not truncated:
            return self._undecoded[0]
        self.counts.in_flight += self._undecoded[1]
        return None

    def _decode(self, record: CanFrame) -> CanDecoded | None:
        """The record the recorder writes for this frame (`RecordingObserver.frame`), if any."""
        frame = record.frame
        message = self.describe.messages.get(frame.frame_id)
        if message is None or frame.extended:
            return None
        signals = self.describe.signals_of(frame.frame_id, frame.data)
        if not signals:
            return None
        return CanDecoded(record.time_ns, frame.frame_id, message.name, record.node, signals)


def _decoded(record: CanDecoded) -> str:
    values = " ".join(f"{k}={v}" for k, v in record.signals.items())
    return f"{record.name} {values}".strip()
