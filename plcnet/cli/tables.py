"""`plcnet tables NET`: print a net in the paper's Table 1 notation.

One line per transition, `T: p,-q,...`: positive numbers are the places it marks (output places),
negative ones the places it takes from (input places), then `marking: ...`, the initially marked
places. The net may be YAML, PNML or Table 1 text; places and transitions keep their names. The
notation holds the structure only: gates, output arcs and arbitration rules are not printed, and
a P/T net with arc weights or more than one token in a place is refused (exit 2).
"""

from __future__ import annotations

import argparse

from plcnet.errors import InputError
from plcnet.net.formats import format_table, load_net


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "tables",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("net", help="net file (.yaml, .pnml or Table 1 text)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    net = load_net(args.net)
    try:
        text = format_table(net)
    except InputError as exc:  # a P/T net the notation cannot hold: said of its file
        raise exc.located(args.net) from None
    print(text, end="")
    return 0
