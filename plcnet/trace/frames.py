"""CAN frames to and from the JSON of the `/can/frames` topic.

The recorder's hot path builds the frame JSON with one string format instead of `json.dumps`: it is
about five times faster and the only free-form strings (node and channel names) go through
`json.dumps` once each and are cached. The reader parses it with `json.loads` like any other
message, and the round trip is tested against the schema.
"""

from __future__ import annotations

import base64
import json
from typing import Any

import can

NS_PER_S = 1_000_000_000


def split_time(seconds: float) -> tuple[int, int]:
    """Float seconds to (sec, nsec), rounded to the nearest nanosecond."""
    sec = int(seconds)
    nsec = round((seconds - sec) * NS_PER_S)
    if nsec >= NS_PER_S:
        return sec + 1, nsec - NS_PER_S
    return sec, nsec


def time_json(seconds: float) -> dict[str, int]:
    sec, nsec = split_time(seconds)
    return {"sec": sec, "nsec": nsec}


def json_seconds(stamp: dict[str, int]) -> float:
    return stamp["sec"] + stamp["nsec"] / NS_PER_S


class FrameEncoder:
    """Encodes frames for `/can/frames`; caches the JSON of node and channel names it has seen."""

    __slots__ = ("_names",)

    def __init__(self) -> None:
        self._names: dict[object, str] = {None: "null"}

    def name(self, value: object) -> str:
        encoded = self._names.get(value)
        if encoded is None:
            encoded = json.dumps(value)
            self._names[value] = encoded
        return encoded

    def encode(self, msg: can.Message, sec: int, nsec: int, node: str | None, direction: str) -> bytes:
        names = self._names
        node_json = names.get(node) or self.name(node)
        channel = msg.channel
        channel_json = names.get(channel) or self.name(channel)
        return (
            f'{{"timestamp":{{"sec":{sec},"nsec":{nsec}}},"id":{msg.arbitration_id},'
            f'"extended":{"true" if msg.is_extended_id else "false"},'
            f'"remote":{"true" if msg.is_remote_frame else "false"},'
            f'"error":{"true" if msg.is_error_frame else "false"},'
            f'"fd":{"true" if msg.is_fd else "false"},'
            f'"brs":{"true" if msg.bitrate_switch else "false"},'
            f'"esi":{"true" if msg.error_state_indicator else "false"},'
            f'"dlc":{msg.dlc},"data":"{base64.b64encode(msg.data).decode()}",'
            f'"channel":{channel_json},"node":{node_json},"direction":"{direction}"}}'
        ).encode()


def frame_fields(msg: can.Message) -> dict[str, Any]:
    """The frame fields shared by `/can/frames` and `/can/rejected`, as a JSON-ready dict."""
    return {
        "timestamp": time_json(msg.timestamp),
        "id": msg.arbitration_id,
        "extended": msg.is_extended_id,
        "remote": msg.is_remote_frame,
        "error": msg.is_error_frame,
        "fd": msg.is_fd,
        "brs": msg.bitrate_switch,
        "esi": msg.error_state_indicator,
        "dlc": msg.dlc,
        "data": base64.b64encode(msg.data).decode(),
        "channel": msg.channel,
    }


def message_from_json(frame: dict[str, Any]) -> can.Message:
    """The python-can message a `/can/frames` (or `/can/rejected`) record describes."""
    return can.Message(
        timestamp=json_seconds(frame["timestamp"]),
        arbitration_id=frame["id"],
        is_extended_id=frame["extended"],
        is_remote_frame=frame["remote"],
        is_error_frame=frame["error"],
        is_fd=frame["fd"],
        bitrate_switch=frame["brs"],
        error_state_indicator=frame["esi"],
        dlc=frame["dlc"],
        data=base64.b64decode(frame["data"]),
        channel=frame["channel"],
        is_rx=frame.get("direction", "rx") != "tx",
        check=False,
    )
