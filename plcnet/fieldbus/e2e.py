"""Where a message keeps its E2E signals (Counter, CRC), checked once per message."""

from __future__ import annotations

from dataclasses import dataclass

from cantools.database.can import Message, Signal

from plcnet.errors import InputError

COUNTER = "Counter"
CRC = "CRC"
E2E_SIGNALS = frozenset({COUNTER, CRC})  # in every message; not part of what a frame says
COUNTER_BITS = 4
COUNTER_MODULO = 1 << COUNTER_BITS
# The largest alive-counter step a node on the cell's bus accepts (AUTOSAR E2E profile 1's
# MaxDeltaCounter): up to three frames of a sender lost in a row are counted as lost, and the next
# good frame is taken. With a strict step of 1 every lost frame cost the next good one too, so two
# lost Status frames close together made a healthy device look silent. A repeated counter is
# still rejected, and a sender silent for longer is the heartbeat's and the silence check's.
NODE_COUNTER_GAP = 4
MAX_CLASSIC_LENGTH = 8


@dataclass(frozen=True)
class E2ELayout:
    """The data byte holding the CRC (excluded from the checksum) of one message."""

    crc_byte: int


def _plain(signal: Signal) -> bool:
    """Unsigned, unscaled, integer: the raw value is the value."""
    return (
        not signal.is_signed
        and signal.conversion.scale == 1
        and signal.conversion.offset == 0
        and not signal.conversion.is_float
    )


def _crc_byte(signal: Signal) -> int | None:
    if signal.length != 8 or not _plain(signal):
        return None
    if signal.byte_order == "little_endian" and signal.start % 8 == 0:
        return signal.start // 8
    if signal.byte_order == "big_endian" and signal.start % 8 == 7:
        return signal.start // 8
    return None


def check_e2e_layout(message: Message, file: str | None = None) -> E2ELayout:
    """The message's E2E layout, or an InputError saying what the message lacks."""
    where = f"message {message.name!r}"
    if message.is_extended_frame or message.frame_id > 0x7FF:
        raise InputError(f"{where}: only 11-bit identifiers are used", file=file)
    if message.is_fd or message.length > MAX_CLASSIC_LENGTH:
        raise InputError(f"{where}: classic CAN carries at most 8 data bytes", file=file)
    signals = {signal.name: signal for signal in message.signals}
    counter = signals.get(COUNTER)
    if counter is None or counter.length != COUNTER_BITS or not _plain(counter):
        raise InputError(f"{where}: needs a 4-bit unsigned signal {COUNTER!r}", file=file)
    crc = signals.get(CRC)
    crc_byte = None if crc is None else _crc_byte(crc)
    if crc_byte is None:
        raise InputError(f"{where}: needs an 8-bit unsigned byte-aligned signal {CRC!r}", file=file)
    if crc_byte >= message.length:
        raise InputError(f"{where}: {CRC!r} lies outside the message", file=file)
    return E2ELayout(crc_byte=crc_byte)


def counter_layout(message: Message, zero: dict[str, object], crc_byte: int) -> tuple[tuple[int, ...], int]:
    """Where the alive counter's bits lie, for each of its values, as big-endian numbers of the
    payload (what cantools encodes for that value alone: its field is disjoint from every other
    signal's), and the mask of every bit but the counter's and the CRC's. `zero`: a value for
    every signal, the counter and the CRC 0."""
    base = int.from_bytes(message.encode(zero, strict=False), "big")
    single = [int.from_bytes(message.encode({**zero, COUNTER: 1 << k}, strict=False), "big") ^ base
              for k in range(COUNTER_BITS)]
    bits = tuple(sum(b for k, b in enumerate(single) if value >> k & 1) for value in range(COUNTER_MODULO))
    crc_mask = 0xFF << (8 * (message.length - 1 - crc_byte))
    return bits, ((1 << (8 * message.length)) - 1) & ~(bits[COUNTER_MODULO - 1] | crc_mask)

