"""The paper's capacity control: "a direct path with a capacity control place is supplemented
between the beginning and ending transitions of the subsystem" (§3)."""

from __future__ import annotations

from dataclasses import replace

from plcnet.errors import NetError
from plcnet.net.model import Arc, Net, Place, Semantics


def add_capacity_place(net: Net, begin: str, end: str, capacity: int = 1, name: str | None = None) -> Net:
    """A new net where `begin` takes a token from a control place that `end` gives back, so at
    most `capacity` runs of the subsystem between them are under way at once.

    Safe nets hold one token a place, so their capacity is 1.
    """
    where = f"net {net.name}"
    first, last = net.transition(begin), net.transition(end)
    if begin == end:
        raise NetError("capacity place needs two different transitions", where=where)
    if capacity < 1:
        raise NetError(f"capacity {capacity}: at least 1", where=where)
    if net.semantics is Semantics.SAFE and capacity != 1:
        raise NetError(f"capacity {capacity} in a safe net: a place holds one token", where=where)
    name = name or f"cap_{begin}_{end}"
    if name in net.place_index:
        raise NetError(f"place {name!r} already exists", where=where)
    control = Place(name, capacity, label=f"capacity control between {begin} and {end}")
    transitions = []
    for transition in net.transitions:
        if transition.name == first.name:
            transition = replace(transition, inputs=(*transition.inputs, Arc(name)))
        if transition.name == last.name:
            transition = replace(transition, outputs=(*transition.outputs, Arc(name)))
        transitions.append(transition)
    return Net.build(net.name, (*net.places, control), transitions, net.arbitration, net.semantics, net.label)
