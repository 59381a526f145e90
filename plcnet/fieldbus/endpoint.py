"""One node's view of the bus: E2E-protected encoding, and checked decoding that never raises.

A frame that fails a check is counted by reason and returned as `Rejected`, never acted on. The
per-identifier lookups are built once, so decoding a frame costs one dict lookup before cantools.

cantools stays the codec: what it encoded for a message's signal values and what it decoded from
a payload is remembered per message, a bounded table each, because a cell sends the same few
values again and again (a status, a heartbeat). The alive counter and the CRC are kept out of
those tables: the counter's bits for each of its 16 values are what cantools encodes for it on
its own (its field is disjoint from every other signal's), so a frame is the remembered payload
with the counter's bits laid over it and its CRC computed, and a received payload is looked up
with its counter and CRC bits masked. A received payload whose CRC was found good is remembered
whole (its signals and counter value), so a payload seen again costs no CRC. The checks that
depend on what came before (the alive counter) run on every frame.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import can
from cantools.database.can import Database, Message
from cantools.database.errors import Error as CantoolsError

from plcnet.errors import InputError
from plcnet.fieldbus.crc import TABLE, XOR_OUT, data_id_state
from plcnet.fieldbus.e2e import COUNTER, COUNTER_MODULO, CRC, check_e2e_layout, counter_layout
from plcnet.fieldbus.secoc import Authenticator, secured_length

Value = int | float | str
CODEC_KEPT = 4096  # payloads remembered per message (then forgotten, all at once)


class Reason(StrEnum):
    """Why a frame was rejected; the keys of `Endpoint.rejected`."""

    EXTENDED_ID = "extended_id"
    REMOTE_FRAME = "remote_frame"
    ERROR_FRAME = "error_frame"
    FD_FRAME = "fd_frame"
    UNKNOWN_ID = "unknown_id"
    WRONG_LENGTH = "wrong_length"
    BAD_CRC = "bad_crc"
    REPEATED_COUNTER = "repeated_counter"
    SKIPPED_COUNTER = "skipped_counter"
    UNDECODABLE = "undecodable"
    BAD_MAC = "bad_mac"  # a secured cell's frame without a MAC only the key's holders can make
    STALE = "stale"  # a secured frame whose freshness was seen before (a replay)


@dataclass(frozen=True, slots=True, eq=False)
class Frame:
    """A frame that passed every check: its message name, sender and plain signal values."""

    name: str
    sender: str
    signals: dict[str, Value]
    counter: int
    message: can.Message

    @property
    def timestamp(self) -> float:
        return self.message.timestamp

    @property
    def frame_id(self) -> int:
        return self.message.arbitration_id


@dataclass(frozen=True, slots=True, eq=False)
class Rejected:
    """A frame that failed a check, with the reason and a short detail for the record."""

    reason: Reason
    detail: str
    message: can.Message


class _Spec:
    """Everything decode and encode need about one message, looked up once by id or name."""

    __slots__ = (
        "checked", "choices", "counter_bits", "counter_mask", "counter_of", "crc_byte", "decoded", "defaults",
        "encoded", "frame_id", "keep_mask", "length", "message", "name", "names", "sealed", "secured",
        "sender", "start", "valid",
    )

    def __init__(self, message: Message) -> None:
        self.message = message
        self.name = message.name
        self.frame_id = message.frame_id
        self.length = message.length
        self.secured = secured_length(message.length)  # its FD length in a secured cell
        self.sender = message.senders[0] if message.senders else ""
        self.crc_byte = check_e2e_layout(message).crc_byte
        self.start = data_id_state(message.frame_id)
        self.choices = tuple(
            (signal.name, {key: str(value) for key, value in signal.choices.items()})
            for signal in message.signals
            if signal.choices and signal.name not in (COUNTER, CRC)
        )
        self.defaults = {
            signal.name: _default(signal) for signal in message.signals if signal.name not in (COUNTER, CRC)
        }
        self.names = frozenset(self.defaults)
        self.counter_bits: tuple[int, ...] = ()  # see lay_out, on first use
        self.counter_of: dict[int, int] = {}
        self.counter_mask = self.keep_mask = 0
        self.encoded: dict[tuple[Any, ...], int] = {}  # signal values -> payload, counter and CRC 0
        self.sealed: dict[int, bytes] = {}  # payload with its counter -> the frame's data, CRC filled in
        self.decoded: dict[int, dict[str, Value]] = {}  # payload, counter and CRC masked -> signals
        self.valid: dict[int, tuple[dict[str, Value], int]] = {}  # good CRC: payload -> signals, counter
        self.checked: set[tuple[str, Any]] = set()  # (signal, value) pairs cantools found encodable

    def lay_out(self) -> None:
        """Where the counter's bits lie (`counter_layout`) and the mask of every other bit. On
        first use, so that endpoints start without encoding."""
        zero = {**self.defaults, COUNTER: 0, CRC: 0}
        self.counter_bits, self.keep_mask = counter_layout(self.message, zero, self.crc_byte)
        self.counter_mask = self.counter_bits[COUNTER_MODULO - 1]
        self.counter_of = {bits: value for value, bits in enumerate(self.counter_bits)}

    def crc(self, data: bytes | bytearray) -> int:
        """CRC-8 over the data id and every data byte except the CRC byte."""
        table = TABLE
        state = self.start
        skip = self.crc_byte
        for index, byte in enumerate(data):
            if index != skip:
                state = table[state ^ byte]
        return state ^ XOR_OUT


def _default(signal: Any) -> Value:
    """The value a signal takes when the sender leaves it out: its initial value, else raw 0."""
    if signal.initial is not None:
        value = signal.initial
        return str(value) if not isinstance(value, int | float) else value
    value = signal.conversion.raw_to_scaled(0, decode_choices=False)
    if signal.minimum is not None and value < signal.minimum:
        value = signal.minimum
    if signal.maximum is not None and value > signal.maximum:
        value = signal.maximum
    return value


class Endpoint:
    """Encodes the frames one node sends and checks and decodes every frame it receives.

    `node` (a DBC node name) restricts encoding to the messages that node sends, so two senders can
    never share an identifier by mistake; None allows every message (tests, replay, injection).
    `counter_gap` is the largest counter step accepted (1: strict; 2 tolerates one lost frame).
    """

    def __init__(self, database: Database, node: str | None = None, counter_gap: int = 1) -> None:
        if not 1 <= counter_gap < COUNTER_MODULO:
            raise InputError(f"counter_gap {counter_gap} is outside 1..{COUNTER_MODULO - 1}")
        self.database = database
        self.node = node
        self.counter_gap = counter_gap
        specs = [_Spec(message) for message in database.messages]
        self._by_id: dict[int, _Spec] = {spec.frame_id: spec for spec in specs}
        self._by_name: dict[str, _Spec] = {spec.name: spec for spec in specs}
        self._tx_counter: dict[str, int] = {}
        self._rx_counter: dict[int, int] = {}
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.lost = 0  # frames missed inside an accepted counter gap
        self.authenticator: Authenticator | None = None  # see `secure`
        self.bitrate_switch = False

    def secure(self, authenticator: Authenticator | None, bitrate_switch: bool = False) -> None:
        """Send and accept only secured frames (`plcnet.fieldbus.secoc`): every frame this endpoint
        sends is signed, and a frame without a good MAC and a fresh freshness value is rejected
        before it is decoded. None: unsecured, as a cell without keys runs. `bitrate_switch`: the
        FD frames it sends switch to the bus's data bit rate after arbitration."""
        self.authenticator = authenticator
        self.bitrate_switch = bitrate_switch

    @property
    def message_names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def sends(self, name: str) -> bool:
        """Whether this endpoint's node is the sender of message `name`."""
        spec = self._by_name.get(name)
        return spec is not None and (self.node is None or spec.sender == self.node)

    def encode(self, name: str, signals: dict[str, Value] | None = None) -> can.Message:
        """A classic 11-bit frame of message `name`, its counter advanced and its CRC filled in.

        Signals left out take their default (initial value, else raw 0); choices may be given by
        name. A value cantools cannot encode is an InputError naming the message.
        """
        spec = self._by_name.get(name)
        if spec is None:
            raise InputError(f"unknown message {name!r}")
        if self.node is not None and spec.sender != self.node:
            raise InputError(f"{self.node} does not send {name} (its sender is {spec.sender})")
        counter = self._tx_counter.get(name, 0)
        try:  # the signals as given are the key: the same ones always encode the same
            key: tuple[Any, ...] | None = tuple(signals.items()) if signals else ()
            base = spec.encoded.get(key)  # type: ignore[arg-type]
        except TypeError:  # a value that cannot be a key (cantools will say whether it encodes)
            key, base = None, None
        if base is None:
            values = dict(spec.defaults)
            if signals:
                if not signals.keys() <= spec.names:
                    unknown = ", ".join(sorted(signals.keys() - spec.names))
                    raise InputError(f"{name}: unknown signal(s) {unknown}")
                values.update(signals)
            values[COUNTER] = 0
            values[CRC] = 0
            # cantools checks each signal's value on its own: once a value has passed its check
            # it is encoded without it (the check costs as much as the encoding).
            checked = spec.checked
            strict = key is None or not all(pair in checked for pair in values.items())
            try:
                base = int.from_bytes(spec.message.encode(values, strict=strict), "big")
            except (CantoolsError, KeyError, ValueError, TypeError) as exc:
                raise InputError(f"{name}: cannot encode: {exc}") from exc
            if strict and key is not None:
                if len(checked) >= CODEC_KEPT:
                    checked.clear()
                checked.update(values.items())
            if key is not None:
                if len(spec.encoded) >= CODEC_KEPT:
                    spec.encoded.clear()
                spec.encoded[key] = base
        if not spec.counter_bits:
            spec.lay_out()
        bits = base | spec.counter_bits[counter]
        data = spec.sealed.get(bits)
        if data is None:
            payload = bytearray(bits.to_bytes(spec.length, "big"))
            payload[spec.crc_byte] = spec.crc(payload)  # a plain, byte-aligned signal (the E2E layout)
            data = bytes(payload)
            if len(spec.sealed) >= CODEC_KEPT:
                spec.sealed.clear()
            spec.sealed[bits] = data
        self._tx_counter[name] = (counter + 1) % COUNTER_MODULO
        if self.authenticator is not None:
            sealed = self.authenticator.seal(spec.frame_id, data)
            return can.Message(
                arbitration_id=spec.frame_id, data=sealed, is_extended_id=False, dlc=len(sealed), is_fd=True,
                bitrate_switch=self.bitrate_switch,
            )
        return can.Message(
            arbitration_id=spec.frame_id, data=data, is_extended_id=False, dlc=spec.length
        )

    def decode(self, msg: can.Message) -> Frame | Rejected:
        """The checked, decoded frame, or why it was rejected (counted in `rejected`)."""
        try:
            return self._decode(msg)
        except Exception as exc:  # never let a frame's content escape as an exception
            return self._reject(msg, Reason.UNDECODABLE, f"{type(exc).__name__}: {exc}")

    def _decode(self, msg: can.Message) -> Frame | Rejected:
        if msg.is_error_frame:
            return self._reject(msg, Reason.ERROR_FRAME, "error frame")
        if msg.is_extended_id:
            return self._reject(msg, Reason.EXTENDED_ID, f"extended id 0x{msg.arbitration_id:08X}")
        if msg.is_remote_frame:
            return self._reject(msg, Reason.REMOTE_FRAME, f"remote frame 0x{msg.arbitration_id:03X}")
        authenticator = self.authenticator
        if msg.is_fd and authenticator is None:
            return self._reject(msg, Reason.FD_FRAME, f"CAN FD frame 0x{msg.arbitration_id:03X}")
        spec = self._by_id.get(msg.arbitration_id)
        if spec is None:
            return self._reject(msg, Reason.UNKNOWN_ID, f"unknown id 0x{msg.arbitration_id:03X}")
        data = msg.data
        if authenticator is not None:
            if not msg.is_fd:
                return self._reject(msg, Reason.BAD_MAC, f"{spec.name}: unsecured classic frame")
            if len(data) != spec.secured:
                return self._reject(
                    msg, Reason.WRONG_LENGTH, f"{spec.name}: {len(data)} bytes, expected {spec.secured}"
                )
            opened, verdict = authenticator.open(spec.frame_id, data, spec.length)
            if opened is None:
                return self._reject(msg, Reason(verdict), f"{spec.name}: {verdict}")
            data = opened  # the classic checks below see the payload the MAC covered
        elif len(data) != spec.length or msg.dlc != spec.length:
            return self._reject(
                msg, Reason.WRONG_LENGTH, f"{spec.name}: {len(data)} bytes, expected {spec.length}"
            )
        bits = int.from_bytes(data, "big")
        known = spec.valid.get(bits)  # a payload seen before with a good CRC: no CRC to compute
        if known is not None:
            signals, counter = known
        else:
            rejected = self._check_payload(spec, msg, data, bits)
            if rejected is not None:
                return rejected
            signals, counter = spec.valid[bits]
        last = self._rx_counter.get(spec.frame_id)
        if last is not None:
            step = (counter - last) % COUNTER_MODULO
            if step == 0:
                return self._reject(msg, Reason.REPEATED_COUNTER, f"{spec.name}: counter {counter} again")
            self._rx_counter[spec.frame_id] = counter
            if step > self.counter_gap:
                return self._reject(
                    msg,
                    Reason.SKIPPED_COUNTER,
                    f"{spec.name}: counter {counter} after {last}",
                )
            self.lost += step - 1
        else:
            self._rx_counter[spec.frame_id] = counter
        self.accepted += 1
        return Frame(spec.name, spec.sender, dict(signals), counter, msg)

    def _check_payload(
        self, spec: _Spec, msg: can.Message, data: bytes | bytearray, bits: int
    ) -> Rejected | None:
        """A payload not seen before: its CRC checked and its signals decoded (through cantools, or
        from a payload equal but for its counter and CRC); remembered in `spec.valid` if good."""
        if not spec.counter_bits:
            spec.lay_out()
        signals = spec.decoded.get(bits & spec.keep_mask)
        if signals is None:
            signals = spec.message.decode(data, decode_choices=False, scaling=True)
            del signals[CRC], signals[COUNTER]
            for signal, table in spec.choices:
                value = signals[signal]
                signals[signal] = table.get(value, value)
            if len(spec.decoded) >= CODEC_KEPT:
                spec.decoded.clear()
            spec.decoded[bits & spec.keep_mask] = signals
        crc, expected_crc = data[spec.crc_byte], spec.crc(data)
        if crc != expected_crc:
            return self._reject(
                msg, Reason.BAD_CRC, f"{spec.name}: CRC 0x{crc:02X}, expected 0x{expected_crc:02X}"
            )
        if len(spec.valid) >= CODEC_KEPT:
            spec.valid.clear()
        spec.valid[bits] = (signals, spec.counter_of[bits & spec.counter_mask])
        return None

    def _reject(self, msg: can.Message, reason: Reason, detail: str) -> Rejected:
        self.rejected[reason] += 1
        return Rejected(reason, detail, msg)

    def tx_counters(self) -> dict[str, int]:
        """The alive counter each message sent next will carry (what a restart must keep)."""
        return dict(self._tx_counter)

    def continue_counters(self, counters: dict[str, int]) -> None:
        """Send on from retained counters, so receivers see no gap after a restart."""
        for name, counter in counters.items():
            if not self.sends(name):
                raise ValueError(f"{self.node} does not send {name}")
            self._tx_counter[name] = int(counter) % COUNTER_MODULO

    def forget(self, frame_id: int | None = None) -> None:
        """Drop the counter expectation of one id (or all), e.g. after a node restarts."""
        if frame_id is None:
            self._rx_counter.clear()
        else:
            self._rx_counter.pop(frame_id, None)
