"""`--record-rotate SIZE|TIME`: when a daemon's recording starts a new, self-contained MCAP file.

Why: a service runs for weeks; one growing file can neither be copied off nor opened while the
run goes on. Rotation closes the file (summary, footer: a valid MCAP) and opens the next one with
the same metadata and attachments, so every file stands on its own.

Rotation stays off the scan path: at the rotation the scheduler only takes the cell's state (a
scan boundary: the snapshot a part begins with) and hands the run's records to a new `Part`;
closing the old file, opening the new one, writing its head and snapshot and computing statistics
happen on a `Worker` thread, and the records that arrive meanwhile wait in order.

SIZE is a number with B, kB/KB (1000), MB, GB or KiB (1024), MiB, GiB; TIME a number with s, m or
min, h or d. SIZE counts the recorded data, not a file's head (metadata and attachments, about
100 kB for the paper's cell), and what reached the file, so a file ends at the first chunk
boundary past SIZE. Times are the run's clock (real or simulated).
"""

from __future__ import annotations

import queue
import re
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plcnet.errors import InputError
from plcnet.trace.recorder import Recorder
from plcnet.trace.records import TraceRecord

SIZE_UNITS = {
    "b": 1, "kb": 1000, "mb": 1000**2, "gb": 1000**3, "kib": 1024, "mib": 1024**2, "gib": 1024**3,
}
TIME_UNITS = {"s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0, "d": 86400.0}
SMALLEST_SIZE = 4096  # a few chunks of frames: smaller files are all overhead
_SPEC = re.compile(r"\s*([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*([A-Za-z]+)\s*")


@dataclass(frozen=True)
class Rotation:
    """Start a new file after `max_bytes` written or `max_seconds` of run time (one of them)."""

    text: str
    max_bytes: int | None = None
    max_seconds: float | None = None

    def due(self, size_bytes: int, age_s: float) -> bool:
        if self.max_bytes is not None:
            return size_bytes >= self.max_bytes
        return self.max_seconds is not None and age_s >= self.max_seconds


def parse_rotation(text: str) -> Rotation:
    """`64MB`, `512KiB`, `1h`, `30s`... or an InputError naming the option and what is wrong."""
    where = f"--record-rotate {text!r}"
    match = _SPEC.fullmatch(text)
    if match is None:
        raise InputError(f"{where}: expected a size (e.g. 64MB) or a time (e.g. 1h)")
    number, unit = float(match.group(1)), match.group(2)
    if unit.lower() in SIZE_UNITS and unit not in TIME_UNITS:
        size = int(number * SIZE_UNITS[unit.lower()])
        if size < SMALLEST_SIZE:
            raise InputError(f"{where}: a file needs at least {SMALLEST_SIZE} bytes")
        return Rotation(text, max_bytes=size)
    if unit in TIME_UNITS:
        seconds = number * TIME_UNITS[unit]
        if seconds <= 0:
            raise InputError(f"{where}: the time must be positive")
        return Rotation(text, max_seconds=seconds)
    known = ", ".join([*SIZE_UNITS, *TIME_UNITS])
    raise InputError(f"{where}: unknown unit {unit!r} (one of {known})")


def part_path(path: str | Path, index: int) -> Path:
    """File `index` (1, 2, ...) of a rotated recording: logs/run.mcap -> logs/run-0001.mcap."""
    path = Path(path)
    suffix = path.suffix or ".mcap"
    return path.with_name(f"{path.stem if path.suffix else path.name}-{index:04d}{suffix}")


class Part:
    """One file of a rotated recording as the run writes to it: what is recorded before its file
    is open (the file is opened on a worker thread, not on the scan's) waits, in order, and goes
    in once it is; after that every call goes straight to the file's recorder.

    It stands in for a `Recorder` for its `record_*`, `write` and `add_attachment` calls; each
    must carry its log time (the recording observer's always do), since it may be written later.
    """

    def __init__(self, path: Path, index: int) -> None:
        self.path = path
        self.index = index
        self.recorder: Recorder | None = None
        self.head_bytes = 0  # metadata and attachments: not counted as data
        self._lock = threading.Lock()
        self._waiting: list[tuple[str, tuple[Any, ...], dict[str, Any]]] | None = []

    @property
    def ready(self) -> bool:
        """Whether its file is open and everything that waited is in it."""
        return self._waiting is None

    def data_size(self) -> int:
        """Bytes of recorded data in its file so far (0 until it is open)."""
        recorder = self.recorder
        return 0 if recorder is None or not self.ready else recorder.file_size() - self.head_bytes

    def __getattr__(self, name: str) -> Callable[..., None]:
        if not (name.startswith("record_") or name in ("write", "add_attachment")):
            raise AttributeError(name)

        def call(*args: Any, **kwargs: Any) -> None:
            with self._lock:
                if self._waiting is not None:
                    self._waiting.append((name, args, kwargs))
                    return
            getattr(self.recorder, name)(*args, **kwargs)

        return call

    def attach(self, recorder: Recorder, first: Iterable[TraceRecord] = ()) -> None:
        """Its file is open (worker thread): write `first`, then what waited, then go direct."""
        self.recorder = recorder
        self.head_bytes = recorder.file_size()
        for record in first:
            recorder.write(record)
        while True:
            with self._lock:
                batch, self._waiting = self._waiting or [], []
                if not batch:
                    self._waiting = None
                    return
            for name, args, kwargs in batch:  # outside the lock: the scan appends meanwhile
                getattr(recorder, name)(*args, **kwargs)

    def close(self) -> None:
        """Finish its file (after `attach`)."""
        if self.recorder is not None:
            self.recorder.close()


class Worker:
    """One background thread that does a rotating recording's slow work, job after job in the
    order given: opening parts, writing their heads and snapshots, statistics, closing parts.

    The first exception of a job ends the worker's usefulness: later jobs are skipped and
    `close()` raises it, so a recording that could not go on does not fail silently.
    """

    def __init__(self, inline: bool = False) -> None:
        """`inline`: every job runs at once, in the caller's thread (the simulated clock)."""
        self._jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self.problem: BaseException | None = None
        self._thread: threading.Thread | None = None
        if not inline:
            self._thread = threading.Thread(target=self._run, name="plcnet-recording-worker", daemon=True)
            self._thread.start()

    def submit(self, job: Callable[[], None]) -> None:
        if self._thread is None:
            self._do(job)
        else:
            self._jobs.put(job)

    def _do(self, job: Callable[[], None]) -> None:
        if self.problem is not None:
            return
        try:
            job()
        except BaseException as exc:  # handed to close(), where the run ends
            self.problem = exc

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            self._do(job)

    def close(self) -> None:
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join()
        if self.problem is not None:
            raise self.problem
