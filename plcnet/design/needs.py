"""What each role of a library net needs of the machine that plays it, through every refinement.

A role's places send commands (`command:`, or those of the nets that refine them) and wait for
status signals (`interlock: ["{taker}.holding"]`); only a machine kind that has those commands
and reports those signals can play it. Binding a conveyor to a handover's taker would otherwise
surface as "a conveyor reports no signal 'holding'" deep inside the library; here it is
"role 'taker' of 'handover' needs a robot" at the operation's line (rule `role-kind`). Elements
kept only for some machines (`when:`) are what adapts a net to its machines, so they need nothing.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from plcnet.cell.model import Cell, Operation
from plcnet.design.library import Library, LibraryNet
from plcnet.design.vocabulary import POSITION_SIGNAL, KindVocabulary
from plcnet.errors import InputError

RULE = "role-kind"
_ROLE_SIGNAL = re.compile(r"\{(\w+)\}\.(.+)")
_FIELD = re.compile(r"\{[^}]*\}")


@dataclass(frozen=True)
class RoleNeeds:
    """The commands a role sends and the signals (without the machine) its controller reads."""

    commands: frozenset[str] = frozenset()
    signals: frozenset[str] = frozenset()

    def __or__(self, other: RoleNeeds) -> RoleNeeds:
        return RoleNeeds(self.commands | other.commands, self.signals | other.signals)

    def met_by(self, kind: KindVocabulary) -> bool:
        return all(kind.accepts(c) for c in self.commands) and all(kind.reports(s) for s in self.signals)

    def missing(self, kind: KindVocabulary) -> str:
        """What the kind lacks, for the message."""
        commands = sorted(c for c in self.commands if not kind.accepts(c))
        signals = sorted(s for s in self.signals if not kind.reports(s))
        parts = [f"command {c!r}" for c in commands] + [f"signal {s!r}" for s in signals]
        return ", ".join(parts[:3]) + (f" and {len(parts) - 3} more" if len(parts) > 3 else "")


def role_needs(net: LibraryNet, library: Library, chain: tuple[str, ...] = ()) -> dict[str, RoleNeeds]:
    """Role -> what it needs, unconditional elements only, nested nets included."""
    needs = {role: RoleNeeds() for role in net.role_names}
    for place in net.places:
        if place.when is not None:
            continue
        mine = needs[place.role]
        if place.command is not None:
            mine = mine | RoleNeeds(commands=frozenset({place.command[0]}))
        if place.refine is not None and place.refine not in (*chain, net.name):
            child = library.get(place.refine)
            if len(child.roles) == 1:
                mine = mine | role_needs(child, library, (*chain, net.name))[child.roles[0].name]
        needs[place.role] = mine
        for spec in place.interlock:
            found = _role_signal(spec.signal, net.role_names) if spec.when is None else None
            if found is not None:
                role, signal = found
                needs[role] = needs[role] | RoleNeeds(signals=frozenset({signal}))
    return needs


def _role_signal(template: str, roles: tuple[str, ...]) -> tuple[str, str] | None:
    """`{taker}.holding` -> ("taker", "holding"); `{actor}.at_{x}` -> ("actor", "at_<position>")."""
    match = _ROLE_SIGNAL.fullmatch(template)
    if match is None or match.group(1) not in roles:
        return None
    signal = match.group(2)
    if "{" in signal:
        prefix = POSITION_SIGNAL.split("<", 1)[0]
        if not signal.startswith(prefix):
            return None  # a templated signal name of no known shape: nothing to say before binding
        signal = POSITION_SIGNAL
    return match.group(1), signal


def check_role_kinds(operation: Operation, net: LibraryNet, bindings: dict[str, str], cell: Cell,
                     library: Library, where: tuple[str | None, str | None]) -> None:
    """Every role played by a machine of a kind that can: else one line naming the role and kind."""
    vocabulary = library.vocabulary
    for role, need in role_needs(net, library).items():
        machine = bindings[role]
        kind = vocabulary.of(cell.machine(machine).kind.value)
        if need.met_by(kind):
            continue
        able = [k.label for k in vocabulary.kinds if need.met_by(k)]
        wanted = " or ".join(f"a {label}" for label in able) or "a kind no machine has"
        raise InputError(
            f"operation {operation.name!r}: role {role!r} of {net.name!r} needs {wanted}, and {machine} "
            f"is a {kind.label} (it has no {need.missing(kind)})",
            *where,
            rule=RULE,
        )
