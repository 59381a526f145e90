"""The paper's cell as daemons on vcan0: a quick copy of the cell, processes, a bus watcher.

Why: the SocketCAN tests run `plcnet run --node ...` and `plcnet emulate` as separate processes
on the kernel's CAN stack, as on a real cell, and watch the bus from the side with python-can
(decoding with the cell's DBC) to know when workpieces came out and what the devices reported.
The guest has one CPU and slow system calls: processes are started in the order that lets each
find its peers already talking (emulator, machine controllers, system), each starts at the lowest
priority and is raised to the normal one once it talks (so a Python start-up, seconds of CPU, does
not starve the running nodes' scans past their silence limits), and watched frames are filtered
in the kernel. Every node scans every 100 ms instead of 10 ms (a watchdog of 5 s: the guest's
system calls make a 10 ms scan in six processes cost it most of its CPU, scans ran up to 0.9 s
late, and the guest stalls for 2 s at times), the emulated firmware cycles every 20 ms instead of
2 ms (500 wake-ups a second kept the guest's CPU busy, so a process starting at the lowest
priority waited for minutes) and the heartbeat is 1 s instead of 100 ms (silence after 3 s, past
those stalls: at 500 ms a 2.1 s stall of one controller held the cell).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import can
import cantools

from plcnet.cell.load import load_cell
from plcnet.fieldbus import cell_dbc_text
from plcnet.trace.reader import TraceReader

ROOT = Path(__file__).resolve().parents[2]
ROBOT_CELL = ROOT / "cells" / "robot_cell.yaml"
MACHINES = ("CV1", "R", "MC", "CV2")
LAST_GLOBAL = 6  # G6, end of carrying out: one workpiece out
SCAN_MS = 100  # every node's cycle in the guest (the cell's 10 ms is a test of the host)
HEARTBEAT_MS = 1000  # every controller's heartbeat in the guest (the cell's 100 ms)
FIRMWARE_CYCLE_MS = 20  # the emulated firmware's cycle in the guest (2 ms by default)
QUICK_TIMINGS = {
    "carry_s: 1.0": "carry_s: 0.3",
    "process_s: 2.0": "process_s: 0.5",
    "system: {node: 1, scan_ms: 10, heartbeat_ms: 100}":
        f"system: {{node: 1, scan_ms: {SCAN_MS}, heartbeat_ms: {HEARTBEAT_MS}}}",
    **{f"    node: {node}\n": f"    node: {node}\n    scan_ms: {SCAN_MS}\n" for node in range(2, 6)},
}
STARTING_NICE = 19
FIRE_ID = 0x081
STOP_TIMEOUT_S = 30.0


def quick_cell(folder: Path) -> tuple[Path, Path]:
    """A copy of the paper's cell with short conveyor and machining times, and its DBC file."""
    text = ROBOT_CELL.read_text(encoding="utf-8")
    for old, new in QUICK_TIMINGS.items():
        assert old in text, old
        text = text.replace(old, new)
    text += f"\nlibrary: {(ROBOT_CELL.parent / 'library').as_posix()}\n"
    cell = folder / "robot_cell.yaml"
    cell.write_text(text, encoding="utf-8")
    dbc = folder / "robot_cell.dbc"
    dbc.write_text(cell_dbc_text(load_cell(cell)), encoding="utf-8")
    return cell, dbc


def wait_for(condition: Callable[[], bool], timeout: float, what: str,
             alive: Iterable[Daemon] = ()) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        for daemon in alive:
            assert daemon.process.poll() is None, f"{daemon.name} died: {daemon.output()}"
        assert time.monotonic() < deadline, f"timed out after {timeout:g} s waiting for {what}"
        time.sleep(0.05)



def start_in_turn(names: Iterable[str], start: Callable[[str], Daemon], heard: Callable[[str], bool],
                  timeout: float, alive: Callable[[], Iterable[Daemon]]) -> None:
    """Start the daemons one at a time, each raised to normal priority as it begins to scan
    (`promote_when_running`) and heard before the next starts: the guest has one CPU, so starting
    them together saves no time, and one that scans while the others still start shares the CPU
    at the lowest priority with them (its first scans ran seconds late and its watchdog tripped)."""
    for name in names:
        daemon = start(name)
        promote_when_running(daemon, lambda n=name: heard(n), timeout, alive)


def promote_when_running(daemon: Daemon, heard: Callable[[], bool], timeout: float,
                         alive: Callable[[], Iterable[Daemon]]) -> None:
    """Raise a daemon started at the lowest priority to the normal one as soon as it runs (its
    first line, which `plcnet run` prints as its scans begin) or is heard, then wait until it is
    heard. Its start (seconds of CPU in the guest) must not starve the nodes running, and its
    scans must not run at that priority while they do (a restarted R's ran 2.6 s late, past its
    watchdog, waiting to be heard)."""
    wait_for(lambda: daemon.running() or heard(), timeout, f"{daemon.name} to begin", alive())
    daemon.promote()
    wait_for(heard, timeout, f"{daemon.name} to be heard", alive())


@dataclass
class Daemon:
    """One `plcnet` process; its stdout and stderr go to files (a full pipe would block it)."""

    name: str
    args: list[str]
    folder: Path
    process: subprocess.Popen[bytes] = field(init=False)

    def __post_init__(self) -> None:
        self.out_path = self.folder / f"{self.name}.out"
        self.err_path = self.folder / f"{self.name}.err"
        with open(self.out_path, "wb") as out, open(self.err_path, "wb") as err:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "plcnet", *self.args], stdout=out, stderr=err,
                stdin=subprocess.DEVNULL, cwd=self.folder, preexec_fn=lambda: os.nice(STARTING_NICE),
            )

    def promote(self) -> None:
        """Back to normal priority, every thread (Linux gives each thread its own nice value);
        only root may do it, elsewhere the process keeps running as it is."""
        for task in Path(f"/proc/{self.process.pid}/task").glob("*"):
            with contextlib.suppress(OSError):
                os.setpriority(os.PRIO_PROCESS, int(task.name), 0)

    def signal(self, signum: int = signal.SIGTERM) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signum)

    def wait(self) -> int:
        """Its exit code; one that does not exit in time is killed and that is an error."""
        try:
            return self.process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
            raise AssertionError(f"{self.name} did not stop within {STOP_TIMEOUT_S:g} s") from None

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    @property
    def stdout(self) -> str:
        return self.out_path.read_text(errors="replace")

    def running(self) -> bool:
        """Whether it printed its first line (plcnet prints it once built, as it begins to run)."""
        return self.err_path.stat().st_size > 0

    @property
    def stderr(self) -> str:
        return self.err_path.read_text(errors="replace")

    def output(self) -> str:
        return f"exit {self.process.poll()}\n--- stdout\n{self.stdout}--- stderr\n{self.stderr}"


def plcnet_run(cell: Path, folder: Path, node: str, *extra: str) -> Daemon:
    return Daemon(node, ["run", str(cell), "--node", node, "--bus", "socketcan:vcan0", "--clock", "real",
                         "--workpieces", "0", "--quiet", "--record", str(folder / f"{node}.mcap"), *extra],
                  folder)


def plcnet_emulate(cell: Path, folder: Path, name: str = "emulate") -> Daemon:
    args = ["emulate", str(cell), "--bus", "socketcan:vcan0", "--clock", "real", "--quiet",
            "--cycle-ms", str(FIRMWARE_CYCLE_MS), "--record", str(folder / f"{name}.mcap")]
    return Daemon(name, args, folder)


class BusWatch:
    """A python-can socketcan listener on vcan0 that decodes, with the cell's DBC, the frames of
    the ids it watches (kernel filters): Fire, Status, Report, Heartbeat by default."""

    def __init__(self, dbc: Path, names: Iterable[str] | None = None) -> None:
        self.db = self.load(dbc)
        wanted = names or [m.name for m in self.db.messages
                           if m.name.endswith(("_Fire", "_Status", "_Report", "_Heartbeat"))]
        chosen = [self.db.get_message_by_name(n) for n in wanted]
        self.messages = {m.frame_id: m for m in chosen}
        filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in self.messages]
        self.bus = can.Bus(interface="socketcan", channel="vcan0", can_filters=filters)
        self.lock = threading.Lock()
        self.frames: list[tuple[float, str, dict, bytes]] = []  # (time, message, signals, data)
        self.last_change = time.monotonic()
        self._last_status: dict[str, dict] = {}
        self._running = True
        self._thread = threading.Thread(target=self._loop, name="bus-watch", daemon=True)
        self._thread.start()

    @staticmethod
    def load(dbc: Path) -> cantools.database.can.Database:
        return cantools.database.load_file(str(dbc))

    def _loop(self) -> None:
        while self._running:
            msg = self.bus.recv(timeout=0.1)
            if msg is None:
                continue
            message = self.messages[msg.arbitration_id]
            signals = message.decode(msg.data, decode_choices=False)
            with self.lock:
                self.frames.append((msg.timestamp, message.name, signals, bytes(msg.data)))
                if message.name.endswith("_Status"):
                    content = without_e2e(signals)
                    if self._last_status.get(message.name) != content:
                        self._last_status[message.name] = content
                        self.last_change = time.monotonic()

    def seen(self, name: str) -> list[tuple[float, dict, bytes]]:
        with self.lock:
            return [(t, s, d) for t, n, s, d in self.frames if n == name]

    def fired(self, global_number: int) -> list[int]:
        """The Sequence numbers of the system's Fire frames of one global transition, once each."""
        sequences: list[int] = []
        for _t, signals, _d in self.seen("SYS_Fire"):
            if signals["GlobalId"] == global_number and signals["Sequence"] not in sequences:
                sequences.append(signals["Sequence"])
        return sequences

    def status_changes(self) -> dict[str, list[dict]]:
        with self.lock:
            return status_changes((name, signals) for _t, name, signals, _d in self.frames)

    def quiet_for(self, seconds: float) -> bool:
        """No device changed its Status for `seconds`."""
        with self.lock:
            return time.monotonic() - self.last_change >= seconds

    def last(self, name: str) -> tuple[float, dict] | None:
        """The newest frame of message `name` (its time and raw signals), or None: from the end,
        so asking often costs little however long the run."""
        with self.lock:
            for t, n, s, _d in reversed(self.frames):
                if n == name:
                    return t, s
        return None

    def state(self, node: str) -> str | None:
        """What controller `node`'s last heartbeat said (init, run, hold...), or None."""
        name = heartbeat_name(node)
        last = self.last(name)
        if last is None:
            return None
        choices = self.db.get_message_by_name(name).get_signal_by_name("State").choices
        return str(choices[last[1]["State"]])

    def everything(self) -> list[tuple[float, str, dict, bytes]]:
        """Every frame watched so far: (time, message, raw signals, data), in bus order."""
        with self.lock:
            return list(self.frames)

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=5)
        self.bus.shutdown()


def status_changes(frames: Iterable[tuple[str, dict]]) -> dict[str, list[dict]]:
    """Each device's Status contents (Counter and CRC left out), every change once, in order,
    from (message name, raw signals) pairs in bus order."""
    changes: dict[str, list[dict]] = {m: [] for m in MACHINES}
    for name, signals in frames:
        machine, _, kind = name.partition("_")
        if kind == "Status" and machine in changes:
            content = without_e2e(signals)
            if not changes[machine] or changes[machine][-1] != content:
                changes[machine].append(content)
    return changes


def recorded_status_changes(recording: Path, dbc: Path) -> dict[str, list[dict]]:
    """The same from the Status frames an emulator recorded (its MCAP file)."""
    db = BusWatch.load(dbc)
    names = {m.frame_id: m for m in db.messages if m.name.endswith("_Status")}
    frames = [m for m in TraceReader(recording).frames() if m.arbitration_id in names]
    return status_changes((names[m.arbitration_id].name,
                           names[m.arbitration_id].decode(m.data, decode_choices=False)) for m in frames)


def without_e2e(signals: dict) -> dict:
    return {k: v for k, v in signals.items() if k not in ("Counter", "CRC")}


def candump(tool: str, log: Path) -> subprocess.Popen[bytes]:
    """`candump -L vcan0` into `log`; stop it with SIGINT (it flushes and exits 0)."""
    with open(log, "wb") as out:
        return subprocess.Popen([tool, "-L", "vcan0"], stdout=out, stdin=subprocess.DEVNULL)


def heartbeat_name(node: str) -> str:
    """The heartbeat message of controller `node` ("system" sends SYS_Heartbeat)."""
    return "SYS_Heartbeat" if node == "system" else f"{node}_Heartbeat"


def watch_everything(dbc: Path) -> BusWatch:
    """A BusWatch of every message of the cell's DBC, not only the default ones."""
    return BusWatch(dbc, [m.name for m in BusWatch.load(dbc).messages])


class RetainingControllers:
    """The cell's controllers as daemons on vcan0 retaining into one state folder, each one
    killed with SIGKILL and started again on demand (as `plcnet.testing.processes` does over
    python-can-remote), with the guest's start-up measure: a start runs at the lowest priority
    until `promote`. Every start has its own daemon name (`R-2`), output files and recording."""

    def __init__(self, cell: Path, folder: Path) -> None:
        self.cell = cell
        self.folder = folder
        self.state_dir = folder / "state"
        self.running: dict[str, Daemon] = {}
        self.started: list[Daemon] = []  # every start, in order, for a failure's outputs
        self.recordings: list[Path] = []
        self.killed: list[Path] = []  # recordings of killed processes (cut, never finished)
        self._starts: dict[str, int] = {}
        self._record: dict[str, Path] = {}

    def start(self, node: str) -> Daemon:
        if node in self.running:
            raise RuntimeError(f"{node} is still running")
        count = self._starts[node] = self._starts.get(node, 0) + 1
        name = f"{node}-{count}"
        record = self.folder / f"{name}.mcap"
        daemon = Daemon(name, ["run", str(self.cell), "--node", node, "--bus", "socketcan:vcan0",
                               "--clock", "real", "--workpieces", "0", "--quiet",
                               "--state-dir", str(self.state_dir), "--record", str(record)],
                        self.folder)
        self.running[node] = daemon
        self.started.append(daemon)
        self.recordings.append(record)
        self._record[node] = record
        return daemon

    def kill(self, node: str) -> None:
        """SIGKILL: what a crash, a watchdog or a power cut leaves of the process."""
        self.running.pop(node).kill()
        self.killed.append(self._record[node])

    def reset(self) -> None:
        """The operator's reset: SIGUSR1 to the system controller's process."""
        self.running["system"].signal(signal.SIGUSR1)

    def stop(self, order: Iterable[Iterable[str]]) -> dict[str, int]:
        """SIGTERM group by group (each group's daemons at once); each running start's exit code."""
        codes: dict[str, int] = {}
        for group in order:
            daemons = [self.running.pop(node) for node in group if node in self.running]
            for daemon in daemons:
                daemon.signal(signal.SIGTERM)
            for daemon in daemons:
                codes[daemon.name] = daemon.wait()
        return codes

    def outputs(self) -> str:
        """After a failure: stop whatever still runs and show what every start said."""
        for daemon in self.running.values():
            daemon.signal(signal.SIGTERM)
        texts = []
        for daemon in self.started:
            try:
                daemon.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                daemon.kill()
            texts.append(f"=== {daemon.name}: {daemon.output()}")
        self.running.clear()
        return "\n".join(texts)

    def close(self) -> None:
        for daemon in self.started:
            daemon.kill()
        self.running.clear()
