"""`plcnet dbc CELL [-o FILE]`: the cell's DBC file, generated from the cell file and dbc/ templates.

Every frame of the cell's bus: the coordination messages of dbc/coordination.dbc for the system
controller and each machine controller, and each machine's Command and Status from
dbc/kinds/<kind>.dbc, at the node ids of the cell file. Any CAN tool reads it, e.g.
`python -m cantools decode robot_cell.dbc < candump.log`. Generated, never edited by hand.
"""

from __future__ import annotations

import argparse
import sys

from plcnet.fieldbus import cell_dbc_text, write_cell_dbc
from plcnet.rulebook import load


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "dbc",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("cell", help="cell file (.yaml)")
    parser.add_argument("-o", "--output", help="write the DBC here instead of standard output")
    parser.add_argument(
        "--dbc-dir", help="folder with coordination.dbc and kinds/ (default: the repository's dbc/)"
    )
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    cell = load(args.cell).cell  # through the rule book, as check and run read it
    if args.output:
        write_cell_dbc(cell, args.output, args.dbc_dir)
    else:
        sys.stdout.write(cell_dbc_text(cell, args.dbc_dir))
    return 0
