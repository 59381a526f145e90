"""The key file: one AES-128 key per cell, kept outside the cell file and never recorded.

One key per cell, not per sender: every receiver must hold the key of every sender it reads
(a symmetric MAC), and in a cell each controller reads the system controller, its device and its
peers, so per-sender keys on one host would all sit in the same file anyway. A file others can
read is refused: whoever reads it can make any machine move.
"""

from __future__ import annotations

import json
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from plcnet.errors import InputError
from plcnet.fieldbus.secoc import KEY_BYTES

FORMAT = "plcnet-keys 1"


@dataclass(frozen=True)
class CellKey:
    """The key of one cell, and the file it came from (for messages)."""

    cell: str
    key: bytes
    file: str = ""


def new_key(cell: str) -> CellKey:
    return CellKey(cell, secrets.token_bytes(KEY_BYTES))


def write_key_file(path: str | Path, key: CellKey) -> Path:
    """Write a new key file readable by its owner only; an existing file is never overwritten."""
    target = Path(path)
    text = json.dumps({"format": FORMAT, "cell": key.cell, "key": key.key.hex()}) + "\n"
    try:
        fd = os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError as exc:
        raise InputError("exists already: a key file is never overwritten", file=str(target)) from exc
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror}", file=str(target)) from exc
    try:
        os.write(fd, text.encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    return target


def read_key_file(path: str | Path, cell: str | None = None) -> CellKey:
    """The key in `path`, checked: owner-only permissions, its format, its cell (if given)."""
    where = str(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError as exc:
        raise InputError("no such key file", file=where) from exc
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", file=where) from exc
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise InputError(
            f"key file is open to others (mode {stat.S_IMODE(mode):03o}): chmod 600 it", file=where
        )
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a plcnet key file: {' '.join(str(exc).split())}", file=where) from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InputError(f"not a plcnet key file (expected format {FORMAT!r})", file=where)
    name, text = data.get("cell"), data.get("key")
    if not isinstance(name, str) or not isinstance(text, str):
        raise InputError("a key file needs 'cell' and 'key' strings", file=where)
    try:
        key = bytes.fromhex(text)
    except ValueError as exc:
        raise InputError("'key' is not hexadecimal", file=where) from exc
    if len(key) != KEY_BYTES:
        raise InputError(f"'key' has {len(key)} bytes, an AES-128 key has {KEY_BYTES}", file=where)
    if cell is not None and name != cell:
        raise InputError(f"key of cell {name!r}, not of {cell!r}", file=where)
    return CellKey(name, key, where)
