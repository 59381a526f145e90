"""The pieces every JSON schema of a plcnet recording is built from, and the `Topic` that names one.

Every channel is `json` encoded with a `jsonschema` (draft 2020-12) schema, so Foxglove and any
MCAP tool open a recording without plugins. Foxglove has no standard CAN schema; ours follow its
conventions: a `timestamp` of `{sec, nsec}` and bytes as base64 strings with
`"contentEncoding": "base64"`. Each topic's schema sits beside the record that writes and reads
it, in `plcnet.trace.records`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

DRAFT = "https://json-schema.org/draft/2020-12/schema"

TIME: dict[str, Any] = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
    },
    "required": ["sec", "nsec"],
}
BYTES: dict[str, Any] = {"type": "string", "contentEncoding": "base64"}
NAME: dict[str, Any] = {"type": "string"}
OPTIONAL_NAME: dict[str, Any] = {"type": ["string", "null"]}
SCALAR: dict[str, Any] = {"type": ["number", "string", "boolean", "null"]}
SECONDS: dict[str, Any] = {"type": "number"}
COUNT: dict[str, Any] = {"type": "integer", "minimum": 0}


def object_schema(
    title: str, description: str, properties: dict[str, Any], optional: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Every property required, `optional` ones besides (fields added later to a topic)."""
    return {
        "$schema": DRAFT,
        "title": title,
        "description": description,
        "type": "object",
        "properties": {**properties, **(optional or {})},
        "required": list(properties),
    }


@dataclass(frozen=True)
class Topic:
    """One channel of a recording: its topic name, schema name and JSON schema."""

    topic: str
    schema_name: str
    schema: dict[str, Any]

    def schema_bytes(self) -> bytes:
        return json.dumps(self.schema, separators=(",", ":")).encode()
