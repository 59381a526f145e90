"""Reading and writing nets: YAML (Table 1 or full form), Table 1 text, PNML.

`load_net` picks the reader by the file's suffix, like python-can's `LogReader` does.
"""

from __future__ import annotations

from pathlib import Path

from plcnet.net.formats.table1 import format_table, parse_table
from plcnet.net.formats.yaml_net import dump_yaml_net, load_yaml_net
from plcnet.net.model import Net
from plcnet.yamldoc import read_text

__all__ = ["dump_yaml_net", "format_table", "load_net", "save_net"]


def load_net(path: str | Path) -> Net:
    """Read a net from `.yaml`/`.yml`, `.pnml` or Table 1 text (any other suffix)."""
    path = Path(path)
    text = read_text(path)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return load_yaml_net(text, str(path))
    if suffix == ".pnml":
        from plcnet.net.formats.pnml import load_pnml

        return load_pnml(text, str(path))
    return parse_table(text, str(path), name=path.stem)


def save_net(net: Net, path: str | Path) -> None:
    """Write a net in the format its suffix names."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        text = dump_yaml_net(net)
    elif suffix == ".pnml":
        from plcnet.net.formats.pnml import dump_pnml

        text = dump_pnml(net)
    else:
        text = format_table(net)
    path.write_text(text, encoding="utf-8")
