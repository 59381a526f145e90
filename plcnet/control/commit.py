"""Firing a promised part of a global transition.

A participant that reported its part enabled has reserved the part's places, so when the Fire
arrives the place conditions of axiom 1 still hold; its gates may have moved since the report.
The promise wins: firing only part of a global transition would be worse than firing on a gate
that changed after the decision. Anything but the gates not holding is an error.
"""

from __future__ import annotations

from plcnet.errors import InternalError
from plcnet.net.engine import Engine, Firing


def commit(engine: Engine, name: str) -> Firing:
    if engine.is_fireable(name):
        return engine.fire(name)
    transition = engine.net.transition(name)
    marking = engine.marking
    inputs = set(transition.input_places)
    outputs = set(transition.output_places)
    missing = sorted(inputs - marking)
    occupied = sorted((outputs - inputs) & marking)
    if missing or occupied:
        raise InternalError(
            f"net {engine.net.name}: promised part {name!r} lost its places: empty {missing}, "
            f"marked {occupied}"
        )
    for place in sorted(inputs - outputs):
        engine.take(place)
    for place in sorted(outputs - inputs):
        engine.put(place)
    order = engine.net.place_index
    emptied = tuple(sorted(inputs - outputs, key=order.__getitem__))
    marked = tuple(sorted(outputs - inputs, key=order.__getitem__))
    commands = tuple(c for p in marked for c in engine.net.place(p).commands)
    names = tuple(p.name for p in engine.net.places)
    return Firing(name, emptied, marked, commands, engine.marking_bits, names)
