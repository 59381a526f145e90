"""Every signal of a frame decoded as a recording keeps it: cantools' decode, choices by name.

The recorder writes the decoded signals of every frame (`/can/decoded`) and replay decodes every
frame again to check them, so this is on the path of every frame twice. Nearly every payload is
new only in its alive counter and CRC (a status or a heartbeat sent again), so for a message with
the E2E layout the decode is remembered by the payload with those two fields masked, as the
endpoint does (`plcnet.fieldbus.endpoint`), and the two values are read off their bits. Any other
message (no E2E layout, a multiplexed one, a counter or CRC with choices, a payload of another
length) is remembered by its whole payload. cantools stays the codec: every remembered decode is
one it made.
"""

from __future__ import annotations

from typing import Any

from cantools.database.can import Database, Message

from plcnet.errors import InputError
from plcnet.fieldbus.e2e import COUNTER, CRC, check_e2e_layout, counter_layout
from plcnet.fieldbus.names import messages_by_id

KEPT = 16_384  # payloads remembered, every message together (then forgotten, all at once)


def plain(value: Any) -> Any:
    """A decoded signal value as a recording keeps it (a named value as its name)."""
    name = getattr(value, "name", None)
    return name if isinstance(name, str) else value


class _Layout:
    """Where one E2E message's counter and CRC lie, to read them off a payload's bits."""

    __slots__ = ("counter_mask", "counter_of", "crc_byte", "keep_mask", "length")

    def __init__(self, message: Message, crc_byte: int) -> None:
        zero = {signal.name: 0 for signal in message.signals}
        bits, self.keep_mask = counter_layout(message, zero, crc_byte)
        self.counter_mask = bits[-1]
        self.counter_of = {value_bits: value for value, value_bits in enumerate(bits)}
        self.crc_byte = crc_byte
        self.length = message.length


def _layout(message: Message) -> _Layout | None:
    """The message's E2E layout if its decode can be remembered past counter and CRC."""
    if message.is_multiplexed():
        return None
    try:
        crc_byte = check_e2e_layout(message).crc_byte
    except InputError:
        return None
    signals = {signal.name: signal for signal in message.signals}
    if signals[COUNTER].choices or signals[CRC].choices:
        return None
    try:
        return _Layout(message, crc_byte)
    except Exception:  # cantools cannot encode a zero payload of it: decode it as it is
        return None


class DecodedSignals:
    """The decoded signals of base frames of one database's messages, remembered per message."""

    def __init__(self, database: Database, kept: int = KEPT) -> None:
        self._messages = messages_by_id(database)
        self._layouts: dict[int, _Layout | None] = {}
        self._kept = kept
        self._known: dict[tuple[int, int], dict[str, Any]] = {}  # (id, masked bits) -> signals
        self._whole: dict[tuple[int, bytes], dict[str, Any]] = {}  # (id, payload) -> signals

    def of(self, frame_id: int, data: bytes) -> dict[str, Any] | None:
        """The signals (a fresh dict) of a base frame's identifier and payload; None for an
        identifier the database does not know. A payload cantools cannot decode raises its error."""
        message = self._messages.get(frame_id)
        if message is None:
            return None
        layout = self._layouts.get(frame_id, False)
        if layout is False:
            layout = self._layouts[frame_id] = _layout(message)
        if layout is None or len(data) != layout.length:
            return dict(self._decoded_whole(message, frame_id, data))
        bits = int.from_bytes(data, "big")
        key = (frame_id, bits & layout.keep_mask)
        known = self._known.get(key)
        if known is None:
            known = self._remember(self._known, key, _decode(message, data))
        signals = dict(known)  # the counter and CRC keep their places in the message's order
        signals[COUNTER] = layout.counter_of[bits & layout.counter_mask]
        signals[CRC] = data[layout.crc_byte]
        return signals

    def _decoded_whole(self, message: Message, frame_id: int, data: bytes) -> dict[str, Any]:
        key = (frame_id, data)
        known = self._whole.get(key)
        if known is None:
            known = self._remember(self._whole, key, _decode(message, data))
        return known

    def _remember(self, table: dict[Any, Any], key: Any, signals: dict[str, Any]) -> dict[str, Any]:
        if len(table) >= self._kept:
            table.clear()
        table[key] = signals
        return signals


def _decode(message: Message, data: bytes) -> dict[str, Any]:
    decoded = message.decode(data, decode_choices=True, scaling=True)
    return {name: plain(value) for name, value in decoded.items()}
