"""Replaying a secured recording (`plcnet.fieldbus.secoc`): the MACs are in its frames, the key is not.

Every node the replay re-executes sends with the freshness values its recorded frames carry, in
their order, so its frames are the run's byte for byte. With the cell's key (`--keys`) the
replayed nodes sign and check as the run's did: each MAC they make is compared with the recorded
one, and a frame they receive is refused as the run's node refused it (`bad_mac` computed again;
`stale` for a frame at or below the last of its identifier, or one the run's controller refused as
stale, or older than the node's own first frame by more than the start grace); every frame the
run's nodes sent is also checked on its own (`checked`, `bad`). Without the key the MACs cannot be
checked (`verified` is False, and the replay says so): a replayed node takes the MAC of a frame
from the recording where the run sent the same bytes before the MAC, and a frame it receives is
genuine where the run's sender sent it (or, for a sender outside the recording, where no
controller refused it), so the run's verdicts are re-executed, not computed.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable

from cantools.database.can import Database

from plcnet.fieldbus import bus_node
from plcnet.fieldbus.secoc import (
    KEY_BYTES,
    MAC_BYTES,
    START_GRACE_S,
    TICK_NS,
    TRAILER_BYTES,
    Authenticator,
    secured_length,
)
from plcnet.trace.records import CanFrame, CanRejected
from plcnet.trace.replay import RecordedRun

GRACE_TICKS = int(START_GRACE_S * 1e9) // TICK_NS
UNSECURED_AFTER = 64  # records read without a secured frame: the recording is not secured


class RecordedSecurity:
    """What the replay of one recording needs to know about its secured frames."""

    def __init__(self, run: RecordedRun, database: Database, key: bytes | None,
                 local_senders: Iterable[str]) -> None:
        self.key = key
        self.local = frozenset(local_senders)
        self._sender = {m.frame_id: (m.senders[0] if m.senders else "", m.length) for m in database.messages}
        self.sequence: dict[str, list[int]] = {}  # DBC sender -> freshness of its frames sent, in order
        self.sent: dict[tuple[int, bytes], bytes] = {}  # (id, bytes before the MAC) -> MAC, as sent
        self.refused: set[tuple[int, bytes]] = set()  # frames a controller refused as bad_mac
        self.stale: set[tuple[str, int, bytes]] = set()  # (DBC node, id, data) refused as stale
        self.was_stale: set[tuple[int, bytes]] = set()  # the same without the node
        self.secured = False
        self.checked = 0  # frames sent in the run whose MAC was checked with the key
        self.bad: list[str] = []  # frames sent in the run whose MAC is not the key's (first few)
        checker = Authenticator(key) if key is not None else None
        for index, record in enumerate(run.records(CanFrame, CanRejected)):
            frame = record.frame
            known = self._sender.get(frame.frame_id)
            if not frame.fd or known is None or len(frame.data) != secured_length(known[1]):
                if index >= UNSECURED_AFTER and not self.secured:
                    break  # a run without keys: its first frames would have been secured
                continue
            self.secured = True
            data = bytes(frame.data)
            signed, mac = data[:-MAC_BYTES], data[-MAC_BYTES:]
            if isinstance(record, CanRejected):
                if record.reason == "bad_mac":
                    self.refused.add((frame.frame_id, data))
                elif record.reason == "stale":
                    self.stale.add((bus_node(record.node), frame.frame_id, data))
                    self.was_stale.add((frame.frame_id, data))
                continue
            if record.direction != "tx":
                continue
            sender = known[0]
            fresh = int.from_bytes(data[-TRAILER_BYTES:-MAC_BYTES], "big")
            self.sequence.setdefault(sender, []).append(fresh)
            self.sent[(frame.frame_id, signed)] = mac
            if checker is not None:
                self.checked += 1
                if not checker.genuine(frame.frame_id, signed, mac) and len(self.bad) < 3:
                    at = record.time_ns / 1e9
                    self.bad.append(f"0x{frame.frame_id:03X} sent by {sender} at {at:.6f} s")

    @property
    def verified(self) -> bool:
        return self.key is not None

    def authenticator(self, node: str) -> Authenticator | None:
        """The authenticator the replayed DBC node `node` sends and checks with."""
        return _Replayed(self, node) if self.secured else None

    def sender_of(self, frame_id: int) -> str:
        known = self._sender.get(frame_id)
        return known[0] if known else ""

    def line(self) -> str | None:
        """What the replay says about the MACs (None for an unsecured recording)."""
        if not self.secured:
            return None
        if self.key is None:
            return ("secured frames: MAC checks skipped (no --keys); freshness and the run's verdicts "
                    "re-executed")
        if self.bad:
            return f"secured frames: {len(self.bad)}+ sent with a MAC not of this key: {'; '.join(self.bad)}"
        return f"secured frames: {self.checked} MACs of the frames sent checked with the key"


class _Replayed(Authenticator):
    """A replayed node's authenticator: the recorded freshness values, the run's verdicts."""

    def __init__(self, security: RecordedSecurity, node: str) -> None:
        super().__init__(security.key or bytes(KEY_BYTES), clock=lambda: 0)
        self.security = security
        self.node = node
        sequence = security.sequence.get(node, [])
        self._recorded = deque(sequence)
        self.floor = max(0, sequence[0] - GRACE_TICKS) if sequence else 0

    def next_freshness(self) -> int:
        if self._recorded:
            self._next = self._recorded.popleft() + 1
            return self._next - 1
        return super().next_freshness()

    def mac(self, frame_id: int, signed: bytes) -> bytes:
        if self.security.key is not None:
            return super().mac(frame_id, signed)
        return self.security.sent.get((frame_id, signed), bytes(MAC_BYTES))

    def genuine(self, frame_id: int, signed: bytes, mac: bytes) -> bool:
        security = self.security
        if security.key is not None:
            return super().genuine(frame_id, signed, mac)
        if security.sent.get((frame_id, signed)) == mac or (frame_id, signed + mac) in security.was_stale:
            return True  # sent in the run, or refused as stale in it (a genuine frame, made before)
        return (security.sender_of(frame_id) not in security.local
                and (frame_id, signed + mac) not in security.refused)

    def fresh(self, frame_id: int, freshness: int, data: bytes) -> bool:
        if (self.node, frame_id, data) in self.security.stale:
            return False
        return super().fresh(frame_id, freshness, data)
