"""A controller's retained state on disk: one JSON file, rewritten atomically on every change.

Atomic means a reader (the next start of the process) finds either the old document or the new
one, never a mix: the new one is written to a temporary file in the same folder, fsynced, renamed
over the old one, and the folder is fsynced so the rename itself survives a power cut.

On the real clock the writing happens on a thread of its own, so a scan never waits for a disk
(an fsync takes a millisecond on an idle disk and tens of them on a busy one): the scan hands over
its state and its output image, and the thread writes the newest state it has, then sends the
frames, in scan order. Write-ahead holds all the same: no frame leaves before a state that covers
it is on disk, so a process killed at any moment restarts from a state that knows every frame it
sent (and maybe a few it never sent: those the protocol repeats). On the simulated clock it
writes in the scan (time stands still there).

The files live in a state directory: `--state-dir`, else `$STATE_DIRECTORY` (what systemd sets
for `StateDirectory=`), else `state/` in the working directory. One file per controller:
`<cell>-<controller>.state.json`.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from plcnet.control.node import ControllerNode
from plcnet.control.plan import CellPlan
from plcnet.control.retain import design_digest, envelope, opened
from plcnet.errors import InputError
from plcnet.runtime.cellrun import CellRun

DEFAULT_STATE_DIR = "state"


def state_dir(option: str | None) -> Path:
    """The state directory: the option, else systemd's $STATE_DIRECTORY, else ./state."""
    if option:
        return Path(option)
    from_systemd = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    return Path(from_systemd or DEFAULT_STATE_DIR)


def plant_elsewhere(run: CellRun) -> bool:
    """Whether a machine of the cell runs outside this process: then it outlives a restart of
    this process, and its controllers must retain their state to rejoin it."""
    emulated = set(run.emulator.nodes) if run.emulator is not None else set()
    return not set(run.cell.machine_names) <= emulated


def state_path(folder: Path, plan: CellPlan, controller: str) -> Path:
    return state_file_of(folder, plan.cell.name, controller)


def state_file_of(folder: Path, cell: str, controller: str) -> Path:
    return folder / f"{cell}-{controller}.state.json"


def clear_states(folder: Path, cell: str, controllers: Iterable[str]) -> list[Path]:
    """Remove the retained states of a cell's controllers (after `plcnet home`): the ones removed."""
    removed = []
    for name in controllers:
        path = state_file_of(folder, cell, name)
        try:
            path.unlink()
        except FileNotFoundError:
            continue
        except OSError as exc:
            raise InputError(f"cannot remove the retained state: {exc.strerror}", str(path)) from None
        removed.append(path)
    return removed


class StateFile:
    """The retained state of one controller: read once at start, written on every change.

    With `background`, writes go to a thread of its own that ends after `idle_s` with nothing to
    write (the next write starts another), so a process that builds controllers again and again
    (tests, fuzz campaigns, an in-process restart) keeps no thread per controller it dropped.
    """

    def __init__(self, path: Path, plan: CellPlan, controller: str, digest: str | None = None,
                 *, background: bool = False, idle_s: float = 5.0) -> None:
        self.path = Path(path)
        self.plan = plan
        self.controller = controller
        self.digest = digest or design_digest(plan)
        self.writes = 0
        self.write_s_total = 0.0
        self.write_s_max = 0.0
        self.problem: str | None = None  # why the last write failed
        self.background = background
        self.idle_s = idle_s
        self._lock = threading.Condition()
        self._state: bytes | None = None  # the newest state not yet written
        self._then: list[Callable[[], None]] = []  # output images waiting for it, in order
        self._busy = False
        self._thread: threading.Thread | None = None

    def load(self) -> dict[str, Any] | None:
        """The retained state, or None when there is none (a first start, a lost disk)."""
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise InputError(f"cannot read the retained state: {exc.strerror}", str(self.path)) from None
        try:
            document = json.loads(text)
        except ValueError as exc:
            raise InputError(f"not a retained state (JSON: {exc})", str(self.path)) from None
        return opened(document, self.digest, self.controller, str(self.path))

    def write(self, state: Mapping[str, Any] | None, then: Callable[[], None] | None = None) -> None:
        """Make `state` (None: unchanged) durable, then call `then` (see `RetainSink`)."""
        data = None if state is None else self._encode(state)  # here: the thread only does I/O
        if not self.background:
            if data is not None:
                self._write_now(data)
            if then is not None:
                then()
            return
        with self._lock:
            if data is not None:
                self._state = data
            if then is not None:
                self._then.append(then)
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name=f"plcnet-retain-{self.controller}",
                                                daemon=True)
                self._thread.start()
            self._lock.notify_all()

    def flush(self) -> None:
        """Wait until every state handed over is written and its frames are sent."""
        with self._lock:
            while self._state is not None or self._then or self._busy:
                self._lock.wait(0.1)

    def _work(self) -> None:
        while True:
            with self._lock:
                if self._state is None and not self._then:
                    self._lock.wait(self.idle_s)
                if self._state is None and not self._then:
                    self._thread = None  # idle: `write` starts a thread again when it needs one
                    return
                state, self._state = self._state, None
                then, self._then = self._then, []
                self._busy = True
            try:
                if state is not None:
                    try:
                        self._write_now(state)
                    except Exception as exc:  # the next scan faults the controller with this
                        self.problem = f"{type(exc).__name__}: {exc}"
                for send in then:
                    send()
            finally:
                with self._lock:
                    self._busy = False
                    self._lock.notify_all()

    def _encode(self, state: Mapping[str, Any]) -> bytes:
        document = envelope(self.plan, self.digest, self.controller, state)
        return json.dumps(document, separators=(",", ":")).encode()

    def _write_now(self, data: bytes) -> None:
        """Write, fsync, rename, fsync the folder: the old state or the new, whole."""
        started = time.perf_counter()
        temporary = self.path.with_name(self.path.name + ".tmp")
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(temporary, self.path)
        folder = os.open(self.path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)
        finally:
            os.close(folder)
        spent = time.perf_counter() - started
        self.writes += 1
        self.write_s_total += spent
        self.write_s_max = max(self.write_s_max, spent)


def retain_in(
    folder: Path, plan: CellPlan, controllers: Mapping[str, ControllerNode], *, background: bool = True
) -> dict[str, StateFile]:
    """Give each controller its state file in `folder`, continuing from what it holds.

    Call before the controllers start; `background` writes on a thread (the real clock). A file of
    another design or controller, or one that does not fit the controller's nets, is bad input
    naming the file; nothing is changed then.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the state directory: {exc.strerror}", str(folder)) from None
    digest = design_digest(plan)
    files = {name: StateFile(state_path(folder, plan, name), plan, name, digest, background=background)
             for name in controllers}
    states = {name: file.load() for name, file in files.items()}
    for name, node in controllers.items():
        state = states[name]
        if state is not None:
            try:
                node.restore(state)
            except (KeyError, TypeError, ValueError, AttributeError, InputError) as exc:
                why = exc.message if isinstance(exc, InputError) else repr(exc)
                raise InputError(f"the retained state does not fit controller {name}: {why}",
                                 str(files[name].path)) from None
        node.retain = files[name]
    return files
