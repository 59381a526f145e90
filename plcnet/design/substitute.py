"""Place substitution (paper §4: "places of the net are substituted by a subnet in a manner which
maintains the structural properties such as liveness and safeness").

The transitions before the place mark the subnet's entry places instead, the transitions after it
take its exit places; the subnet's own transitions follow the first transition before it, so the
net still reads in task order.
"""

from __future__ import annotations

from dataclasses import replace

from plcnet.design.draft import Draft, DraftPlace, DraftTransition
from plcnet.design.instantiate import Instance
from plcnet.errors import InputError


def substitute(draft: Draft, name: str, instance: Instance) -> Draft:
    target = draft.place(name)
    places: list[DraftPlace] = []
    for place in draft.places:
        if place.name != name:
            places.append(place)
            continue
        for new in instance.places:
            marked = target.tokens and new.name in instance.entry
            places.append(replace(new, tokens=1) if marked else new)
    transitions: list[DraftTransition] = []
    inserted = False
    for t in draft.transitions:
        inputs, outputs, gates = t.inputs, t.outputs, t.gates
        if name in outputs:
            outputs = _swap(outputs, name, instance.entry)
            gates = gates + instance.begin_gates
        if name in inputs:
            inputs = _swap(inputs, name, instance.exit)
            gates = gates + instance.end_gates
        transitions.append(replace(t, inputs=inputs, outputs=outputs, gates=gates))
        if not inserted and name in t.outputs:
            transitions.extend(instance.transitions)
            inserted = True
    if not inserted:
        transitions.extend(instance.transitions)
    _unique(places, transitions, instance)
    return replace(draft, places=tuple(places), transitions=tuple(transitions))


def _swap(side: tuple[str, ...], name: str, new: tuple[str, ...]) -> tuple[str, ...]:
    at = side.index(name)
    return side[:at] + new + side[at + 1:]


def _unique(places: list[DraftPlace], transitions: list[DraftTransition], instance: Instance) -> None:
    for kind, names in (("place", [p.name for p in places]), ("transition", [t.name for t in transitions])):
        seen: set[str] = set()
        for item in names:
            if item in seen:
                raise InputError(f"substituting {instance.net.name!r} makes a second {kind} {item!r}",
                                 instance.net.file)
            seen.add(item)
