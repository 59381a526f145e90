"""A python-can-remote server on a loopback port, so nodes in several processes share one CAN bus.

The in-process `virtual` bus reaches only the process that opened it; the remote server bridges a
`virtual` channel of its own to every websocket client. It listens on 127.0.0.1 only, never on all
addresses, and is stopped by its process id when the context ends.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import TracebackType

LOOPBACK = "127.0.0.1"


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((LOOPBACK, 0))
        return int(probe.getsockname()[1])


def _accepts(port: int) -> bool:
    try:
        with socket.create_connection((LOOPBACK, port), timeout=0.2):
            return True
    except OSError:
        return False


class RemoteBusServer:
    """`with RemoteBusServer("cell") as spec:` gives `remote:ws://127.0.0.1:PORT/` for `open_bus`."""

    def __init__(self, channel: str = "plcnet", port: int | None = None, startup_timeout: float = 15.0):
        self.channel = channel
        self.port = port
        self.startup_timeout = startup_timeout
        self.process: subprocess.Popen[bytes] | None = None
        self._log: Path | None = None

    @property
    def url(self) -> str:
        return f"ws://{LOOPBACK}:{self.port}/"

    @property
    def spec(self) -> str:
        return f"remote:{self.url}"

    def start(self) -> str:
        if self.port is None:
            self.port = free_loopback_port()
        handle, log = tempfile.mkstemp(prefix="can_remote_", suffix=".log")
        self._log = Path(log)
        command = [
            sys.executable, "-m", "can_remote",
            "-H", LOOPBACK, "-p", str(self.port), "-i", "virtual", "-c", self.channel,
        ]
        with open(handle, "wb", closefd=True) as output:
            self.process = subprocess.Popen(
                command, stdin=subprocess.DEVNULL, stdout=output, stderr=subprocess.STDOUT
            )
        deadline = time.monotonic() + self.startup_timeout
        while not _accepts(self.port):
            if self.process.poll() is not None or time.monotonic() > deadline:
                tail = self._log_tail()
                self.stop()
                raise RuntimeError(f"python-can-remote did not start on {self.url}: {tail}")
            time.sleep(0.02)
        return self.spec

    def _log_tail(self) -> str:
        if self._log is None or not self._log.exists():
            return ""
        lines = self._log.read_text(errors="replace").strip().splitlines()
        return lines[-1] if lines else "(no output)"

    def stop(self) -> None:
        """Terminate the server by its process id, and kill it if it does not go within 5 s."""
        process, self.process = self.process, None
        if process is not None and process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5)
        if self._log is not None:
            self._log.unlink(missing_ok=True)
            self._log = None

    def __enter__(self) -> str:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop()
