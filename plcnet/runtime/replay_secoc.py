"""Replaying a secured recording (`plcnet.fieldbus.secoc`): the MACs are in its frames, the key is not.

Every node the replay re-executes sends from the freshness its first recorded frame carries, so
its frames are the run's byte for byte. With the cell's key (`--keys`) the replayed nodes sign
and check exactly as the run's did: each MAC they make is compared with the recorded one, and
what they refused (`bad_mac`, `stale`, an intrusion) they refuse again; every frame the run's
nodes sent is also checked on its own (`checked`, `bad`). Without the key the MACs cannot be
checked (`verified` is False, and the replay says so): a replayed node takes the MAC of a frame
from the recording where the run sent the same bytes before the MAC, and a frame it receives is
taken as genuine where the run's sender sent it (or, for a sender outside the recording, where no
controller refused it), so the run's verdicts are re-executed, not re-computed.
"""

from __future__ import annotations

from collections.abc import Iterable

from cantools.database.can import Database

from plcnet.fieldbus.secoc import MAC_BYTES, TRAILER_BYTES, Authenticator, secured_length
from plcnet.trace.records import CanFrame, CanRejected
from plcnet.trace.replay import RecordedRun


class RecordedSecurity:
    """What the replay of one recording needs to know about its secured frames."""

    def __init__(self, run: RecordedRun, database: Database, key: bytes | None,
                 local_senders: Iterable[str]) -> None:
        self.key = key
        self.local = frozenset(local_senders)
        self._sender = {m.frame_id: (m.senders[0] if m.senders else "", m.length) for m in database.messages}
        self.first: dict[str, int] = {}  # DBC sender -> freshness of its first frame sent
        self.sent: dict[tuple[int, bytes], bytes] = {}  # (id, bytes before the MAC) -> MAC, as sent
        self.refused: set[tuple[int, bytes]] = set()  # frames a controller refused as bad_mac
        self.secured = False
        self.checked = 0  # frames sent in the run whose MAC was checked with the key
        self.bad: list[str] = []  # frames sent in the run whose MAC is not the key's (first few)
        checker = Authenticator(key) if key is not None else None
        for record in run.records(CanFrame, CanRejected):
            frame = record.frame
            known = self._sender.get(frame.frame_id)
            if not frame.fd or known is None or len(frame.data) != secured_length(known[1]):
                continue
            self.secured = True
            data = bytes(frame.data)
            signed, mac = data[:-MAC_BYTES], data[-MAC_BYTES:]
            if isinstance(record, CanRejected):
                if record.reason == "bad_mac":
                    self.refused.add((frame.frame_id, data))
                continue
            if record.direction != "tx":
                continue
            sender = known[0]
            self.first.setdefault(sender, int.from_bytes(data[-TRAILER_BYTES:-MAC_BYTES], "big"))
            self.sent[(frame.frame_id, signed)] = mac
            if checker is not None:
                self.checked += 1
                if not checker.genuine(frame.frame_id, signed, mac) and len(self.bad) < 3:
                    at = record.time_ns / 1e9
                    self.bad.append(f"0x{frame.frame_id:03X} sent by {sender} at {at:.6f} s")

    @property
    def verified(self) -> bool:
        return self.key is not None

    def authenticator(self, sender: str) -> Authenticator | None:
        """The authenticator the replayed node `sender` (a DBC node) sends and checks with."""
        if not self.secured:
            return None
        first = self.first.get(sender, 0)
        if self.key is not None:
            return Authenticator(self.key, floor=lambda: first)
        return _Recorded(self, first)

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


class _Recorded(Authenticator):
    """Signs and checks as the recording shows, without the key."""

    def __init__(self, security: RecordedSecurity, first: int) -> None:
        self.security = security
        self._next = first
        self._last = {}
        self.checked = 0

    def mac(self, frame_id: int, signed: bytes) -> bytes:
        return self.security.sent.get((frame_id, signed), bytes(MAC_BYTES))

    def genuine(self, frame_id: int, signed: bytes, mac: bytes) -> bool:
        security = self.security
        if security.sent.get((frame_id, signed)) == mac:
            return True
        return (security.sender_of(frame_id) not in security.local
                and (frame_id, signed + mac) not in security.refused)


