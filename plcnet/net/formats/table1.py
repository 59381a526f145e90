"""The paper's Table 1 notation: `2: 2,-1,7,-8` (positive = output place, negative = input place).

A Table 1 text file holds one transition a line (`2: 2,-1,7,-8` or `2  2,-1,7,-8`), `#` comments,
and a `marking: 6,8,9` line. Place names are whatever the signed entries name.
"""

from __future__ import annotations

import re

from plcnet.errors import InputError
from plcnet.net.model import Arc, Net, Place, Transition

_ENTRY = re.compile(r"^([+-]?)\s*([A-Za-z0-9_.]+)$")


def parse_connection(text: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Split a Table 1 entry into (input places, output places), keeping the written order."""
    inputs: list[str] = []
    outputs: list[str] = []
    parts = [part.strip() for part in str(text).split(",")]
    if parts == [""]:
        return (), ()
    for part in parts:
        match = _ENTRY.match(part)
        if not match:
            raise InputError(f"malformed Table 1 entry {part!r} in {text!r}")
        sign, name = match.groups()
        (inputs if sign == "-" else outputs).append(name)
    for side in (inputs, outputs):
        if len(set(side)) != len(side):
            raise InputError(f"a place repeated in {text!r}")
    return tuple(inputs), tuple(outputs)


def format_connection(transition: Transition) -> str:
    """The Table 1 entry of a transition: places in ascending order, inputs negative."""
    entries = [(arc.place, arc.place) for arc in transition.outputs]
    entries += [(arc.place, f"-{arc.place}") for arc in transition.inputs]
    return ",".join(text for _, text in sorted(entries, key=lambda e: _place_key(e[0])))


def _place_key(name: str) -> tuple[int, int | str]:
    return (0, int(name)) if name.isdigit() else (1, name)


def format_table(net: Net) -> str:
    """The net as a Table 1 text file that `parse_table` reads back into the same structure. The
    notation has no arc weights and no token counts: a P/T net that needs them is an InputError,
    not a different net printed."""
    for place in net.places:
        if place.tokens > 1:
            raise InputError(f"place {place.name} holds {place.tokens} tokens: the Table 1 notation marks "
                             "a place or not")
    for transition in net.transitions:
        for arc in (*transition.inputs, *transition.outputs):
            if arc.weight != 1:
                raise InputError(f"transition {transition.name}'s arc with {arc.place} weighs {arc.weight}: "
                                 "the Table 1 notation has no arc weights")
    lines = [f"# {net.name}: transition, places (positive = output, negative = input)"]
    lines += [f"{t.name}: {format_connection(t)}" for t in net.transitions]
    marked = sorted(net.initial_marking, key=_place_key)
    lines.append("marking: " + ",".join(marked))
    return "\n".join(lines) + "\n"


def parse_table(text: str, file: str, name: str = "net") -> Net:
    """Read a Table 1 text file; places are created in first-mention order, sorted numerically."""
    transitions: list[tuple[str, tuple[str, ...], tuple[str, ...]]] = []
    marking: list[str] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        head, sep, rest = line.partition(":")
        if not sep:
            head, _, rest = line.partition(" ")
        head, rest = head.strip(), rest.strip()
        try:
            if head == "marking":
                marking = [m.strip() for m in rest.split(",") if m.strip()]
            elif head == "name":
                name = rest
            else:
                if not re.fullmatch(r"[A-Za-z0-9_.]+", head):
                    raise InputError(f"malformed transition name {head!r}")
                inputs, outputs = parse_connection(rest)
                transitions.append((head, inputs, outputs))
        except InputError as exc:
            raise exc.located(file, f"{number}") from None
    return net_from_connections(name, transitions, marking, file)


def net_from_connections(
    name: str,
    transitions: list[tuple[str, tuple[str, ...], tuple[str, ...]]],
    marking: list[str],
    file: str | None = None,
) -> Net:
    """Build a safe net whose places are exactly the ones the connections and marking name."""
    mentioned = {p for _, ins, outs in transitions for p in (*ins, *outs)}
    for place in marking:
        if place not in mentioned:
            raise InputError(f"marking names {place!r}, which no transition uses", file, "marking")
    places = [Place(p, 1 if p in marking else 0) for p in sorted(mentioned, key=_place_key)]
    built = [
        Transition(t, tuple(Arc(p) for p in ins), tuple(Arc(p) for p in outs))
        for t, ins, outs in transitions
    ]
    try:
        return Net.build(name, places, built)
    except InputError as exc:
        raise exc.located(file) from None
