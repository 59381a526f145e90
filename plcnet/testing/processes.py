"""A cell's controllers as separate `plcnet run --node` processes, to kill and start again.

Why: a process restart is only real when the process is: `kill -9` leaves nothing but what the
controller retained on disk. Each controller runs as an operator runs it (`--node NAME --bus ...
--state-dir ...`, its own MCAP file per start, stdout and stderr to a log file: a full pipe would
block it); the machines are emulated wherever the test puts them (in the test's process, or a
`plcnet emulate`).
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
from pathlib import Path
from types import TracebackType

STOP_TIMEOUT_S = 30.0


class ControllerProcesses:
    """The controllers of `cell` on `bus`, each started, killed and started again on demand."""

    def __init__(self, cell: str | Path, bus: str, folder: str | Path, *extra: str) -> None:
        self.cell = str(cell)
        self.bus = bus
        self.folder = Path(folder)
        self.state_dir = self.folder / "state"
        self.extra = extra
        self.running: dict[str, subprocess.Popen[bytes]] = {}
        self.starts: dict[str, int] = {}
        self.recordings: list[Path] = []
        self.killed: list[Path] = []  # recordings of processes killed (cut, not finished)
        self._current: dict[str, Path] = {}

    def start(self, name: str) -> None:
        """Start controller `name`'s process (again): a new recording and log for each start."""
        if name in self.running:
            raise RuntimeError(f"{name} is still running")
        count = self.starts[name] = self.starts.get(name, 0) + 1
        record = self.folder / f"{name}-{count}.mcap"
        log = (self.folder / f"{name}-{count}.log").open("wb")
        args = ["run", self.cell, "--node", name, "--bus", self.bus, "--clock", "real", "--quiet",
                "--workpieces", "0", "--state-dir", str(self.state_dir), "--record", str(record),
                *self.extra]
        with log:
            self.running[name] = subprocess.Popen(
                [sys.executable, "-m", "plcnet", *args], stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT, cwd=self.folder)
        self.recordings.append(record)
        self._current[name] = record

    def kill(self, name: str) -> None:
        """SIGKILL: what a crash, a watchdog or a power cut leaves."""
        process = self.running.pop(name)
        process.kill()
        process.wait(timeout=STOP_TIMEOUT_S)
        self.killed.append(self._current[name])

    def reset(self) -> None:
        """The operator's reset of the cell: SIGUSR1 to every controller's process (a faulted
        machine controller resets its machine, the system clears its hold once all are back)."""
        for process in self.running.values():
            process.send_signal(signal.SIGUSR1)

    def alive(self) -> dict[str, int | None]:
        return {name: process.poll() for name, process in self.running.items()}

    def log(self, name: str) -> str:
        count = self.starts.get(name, 0)
        path = self.folder / f"{name}-{count}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def stop(self) -> dict[str, int]:
        """SIGTERM to every running controller; their exit codes."""
        for process in self.running.values():
            process.send_signal(signal.SIGTERM)
        codes = {}
        for name, process in list(self.running.items()):
            try:
                codes[name] = process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                process.kill()
                codes[name] = process.wait()
        self.running.clear()
        return codes

    def close(self) -> None:
        for process in self.running.values():
            with contextlib.suppress(OSError):
                process.kill()
            process.wait()
        self.running.clear()

    def __enter__(self) -> ControllerProcesses:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()
