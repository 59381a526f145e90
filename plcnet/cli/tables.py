"""`plcnet tables NET`: print a net in the paper's Table 1 notation."""

from __future__ import annotations

import argparse

from plcnet.net.formats import format_table, load_net


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("tables", help="print a net in Table 1 notation")
    parser.add_argument("net", help="net file (.yaml, .pnml or Table 1 text)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    print(format_table(load_net(args.net)), end="")
    return 0
