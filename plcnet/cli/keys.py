"""`plcnet keys CELL -o FILE`: a new key file for the cell's secured frames (SecOC).

One AES-128 key per cell, from the operating system's random source, written readable by its
owner only (an existing file is never overwritten). Give it to `plcnet run`, `plcnet emulate` and
`plcnet replay` with `--keys FILE`: every frame then carries a truncated CMAC-AES-128 and a
freshness value (CAN FD), and a frame without a good MAC, or one seen before, is refused. The key
is never written into a recording.
"""

from __future__ import annotations

import argparse
import sys

from plcnet.fieldbus.keyfile import new_key, read_key_file, write_key_file
from plcnet.rulebook import load


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "keys", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("cell", help="cell file (.yaml)")
    parser.add_argument("-o", "--output", required=True, metavar="FILE", help="the new key file")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    cell = load(args.cell).cell
    path = write_key_file(args.output, new_key(cell.name))
    print(f"plcnet keys: key of cell {cell.name} written to {path} (mode 600)", file=sys.stderr)
    return 0


UNAUTHENTICATED = ("unauthenticated: frames carry no MAC, any node on the bus can send them "
                   "(give --keys FILE, made by `plcnet keys`)")


def cell_key(path: str | None, cell: str | None) -> bytes | None:
    """The key `--keys` names, checked (an owner-only file; of `cell`, when given); None without
    one (the command then says `UNAUTHENTICATED` when it starts)."""
    return read_key_file(path, cell).key if path is not None else None


def check_key_cell(path: str, cell: str) -> None:
    """`path` is the key file of `cell` (after the cell was loaded without it)."""
    read_key_file(path, cell)
