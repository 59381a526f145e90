"""`plcnet graph NET -o FILE.svg|FILE.dot`: a picture of a net (SVG needs no graphviz)."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from pathlib import Path

from plcnet.cell import is_cell_file
from plcnet.cli.design import cell_picture
from plcnet.errors import InputError
from plcnet.net.formats import load_net
from plcnet.net.model import Net
from plcnet.net.render import render_dot, render_svg

Renderer = Callable[..., str]
RENDERERS: dict[str, Renderer] = {".svg": render_svg, ".dot": render_dot}
LEVELS = ("conceptual", "detailed", "local")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "graph",
        description="Draw a net: places, transitions, arcs, gate arcs and output arcs, with a legend.",
    )
    parser.add_argument("net", help="net file (.yaml, .pnml or Table 1 text), or a cell file")
    parser.add_argument(
        "-o", "--output", required=True, metavar="FILE",
        help="FILE.svg or FILE.dot: the suffix picks the format",
    )
    parser.add_argument(
        "--level", choices=LEVELS, help="for a cell file: which refinement of the cell to draw"
    )
    parser.add_argument("--title", help="a title drawn above the picture (default: the net's label or name)")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    output = Path(args.output)
    renderer = RENDERERS.get(output.suffix.lower())
    if renderer is None:
        known = " or ".join(RENDERERS)
        suffix = output.suffix or "(no suffix)"
        raise InputError(f"unknown picture format {suffix!r}: use {known}", str(output))
    if is_cell_file(args.net):
        text = render_cell(args.net, args.level, renderer, args.title)
    else:
        if args.level:
            raise InputError(
                f"--level {args.level} applies to cell files (YAML with 'machines:'), not to a plain net",
                args.net,
            )
        net = load_net(args.net)
        text = draw(net, renderer, None, args.title)
    try:
        output.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", str(output)) from None
    return 0


def render_cell(path: str, level: str | None, renderer: Renderer, title: str | None) -> str:
    """The picture of a cell file at a refinement level, global transitions tagged G1, G2, ..."""
    net, tags = cell_picture(path, level)
    return draw(net, renderer, tags, title)


def draw(net: Net, renderer: Renderer, highlight: Mapping[str, str] | None, title: str | None) -> str:
    """Render with the net's label or name as the default title."""
    return renderer(net, highlight=highlight, title=title or net.label or net.name)
