"""The protobuf messages of plcnet's binary channels, built in code, and the schema MCAP stores.

Each binary channel holds batches: one message carries many records of one topic, in columns
(every repeated number packed, so a column of small deltas is a byte per value before
compression). Per batch:

- `time`: each record's log time in ns, the first absolute and the rest as differences from the
  record before (zigzag, so a time earlier than the one before is allowed);
- `seq`: each record's place in the recording's write order across all topics, the same way: at
  equal times the reader orders records of different topics by it, as the recorder wrote them;
- `strings`: every name the batch uses, once (node, controller, signal, DBC message names); other
  columns point into it. A name that may be absent is its index + 1, 0 meaning null.

A channel's schema is a `FileDescriptorSet` (schema encoding "protobuf", message encoding
"protobuf"), which Foxglove decodes without a plugin. The descriptors are built here with
`descriptor_pb2`, and the message classes come from protobuf's own `message_factory`.
"""

from __future__ import annotations

from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "plcnet"
FILE_NAME = "plcnet/trace.proto"

_F = descriptor_pb2.FieldDescriptorProto
_TYPES = {
    "uint32": _F.TYPE_UINT32, "uint64": _F.TYPE_UINT64, "sint64": _F.TYPE_SINT64,
    "double": _F.TYPE_DOUBLE, "string": _F.TYPE_STRING, "bytes": _F.TYPE_BYTES,
}

# Columns of a scalar value (a decoded signal, a gate's value): its kind, and per kind its column.
SCALAR_COLUMNS = (
    ("kind", "uint32"),  # 0 null, 1 false, 2 true, 3 int, 4 float, 5 text, 6 int beyond 64 bits (text)
    ("ints", "sint64"),
    ("floats", "double"),
    ("texts", "uint32"),  # index into strings
)
# Columns of raw CAN frames (a frame batch, the frames of the input images).
FRAME_COLUMNS = (
    ("id", "uint32"),
    ("flags", "uint32"),  # 1 extended, 2 remote, 4 error, 8 fd, 16 brs, 32 esi, 64 tx (frames only)
    ("dlc", "uint32"),
    ("size", "uint32"),  # bytes of data of each frame, in `data` one after the other
    ("data", "bytes"),
    ("channels", "plcnet.Channel[]"),  # the bus channels the batch uses
    ("channel", "uint32"),  # index into channels
)
HEAD = (("time", "sint64"), ("seq", "uint64"), ("strings", "string[]"))

MESSAGES: dict[str, tuple[tuple[str, str], ...]] = {
    # A bus channel name: text, a number, or neither (null).
    "Channel": (("text", "string?"), ("number", "sint64?")),
    "CanFrameBatch": (*HEAD, ("node", "uint32"), *FRAME_COLUMNS),
    "CanDecodedBatch": (
        *HEAD, ("id", "uint32"), ("name", "uint32"), ("node", "uint32"),
        ("signals", "uint32"),  # how many signals each record has
        ("signal", "uint32"),  # each signal's name, index into strings
        *SCALAR_COLUMNS,
    ),
    "NetGateBatch": (*HEAD, ("controller", "uint32"), ("signal", "uint32"), *SCALAR_COLUMNS),
    "ControlInputsBatch": (
        *HEAD, ("node", "uint32"),
        ("frames", "uint32"),  # how many frames each scan read
        ("frame_time", "sint64"),  # each frame's time minus its scan's
        *FRAME_COLUMNS,
        ("lateness", "double"),  # each scan's, in seconds
        ("skipped", "uint32"),  # deadlines each scan's task missed
        ("marks", "uint32"),  # 1: the scan before overran, 2: a resumed controller's stale drain
    ),
    "WireTimingBatch": (
        *HEAD, ("id", "uint32"), ("extended", "uint32"),  # 1: a 29-bit identifier
        ("node", "uint32"),  # the sender, index into strings (0: not known)
        ("waited", "uint64"),  # ns from queued to the end (the record's time)
        ("on_wire", "uint64"),  # ns from winning the wire to the end
        ("busy", "double"),  # seconds of wire, error frames and resends included
        ("losses", "uint32"), ("errors", "uint32"),
    ),
}


def _file() -> descriptor_pb2.FileDescriptorProto:
    proto = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3")
    for name, fields in MESSAGES.items():
        message = proto.message_type.add(name=name)
        oneof = None
        for number, (field_name, spec) in enumerate(fields, start=1):
            field = message.field.add(name=field_name, number=number)
            base = spec.rstrip("[]?")
            if base.startswith(PACKAGE + "."):
                field.type = _F.TYPE_MESSAGE
                field.type_name = "." + base
            else:
                field.type = _TYPES[base]
            if spec.endswith("?"):  # one of the message's alternatives
                if oneof is None:
                    message.oneof_decl.add(name="value")
                    oneof = 0
                field.label = _F.LABEL_OPTIONAL
                field.oneof_index = oneof
            elif spec.endswith("[]") or base not in ("bytes",):
                field.label = _F.LABEL_REPEATED
            else:
                field.label = _F.LABEL_OPTIONAL
    return proto


def _build() -> tuple[bytes, dict[str, Any]]:
    proto = _file()
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    classes = {
        name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{name}"))
        for name in MESSAGES
    }
    schema = descriptor_pb2.FileDescriptorSet(file=[proto]).SerializeToString()
    return schema, classes


SCHEMA_DATA, CLASSES = _build()


def schema_name(message: str) -> str:
    return f"{PACKAGE}.{message}"
