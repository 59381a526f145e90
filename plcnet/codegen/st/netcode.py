"""A local net as ST: marking variables, transition conditions, firings, the scan in rank order.

This is `plcnet.net.engine` written out for one net, with the same decisions:

- a place is a BOOL (`P_...`, retained); a transition is enabled when its input places are marked,
  its output-only places empty and its internal gates allow it (axiom 1), fireable when its
  external gates allow it too (axiom 2); firing empties its inputs and marks its outputs (axiom 3);
- the scan tries the transitions in the arbiter's rank order (`plcnet.net.arbitration`): a static
  rule is straight-line code in that order, a rotation is a FOR loop over its members starting
  after the last winner, which turns past its first winner of the scan once the scan is over;
- a place touched in the scan (`U_...`, a temporary) is not touched again in the same scan, so a
  token moves one step a scan and the scan's firings are an interleaving, as the engine's are;
  a transition whose places nothing touched yet reads the marking the scan started with, so
  testing it in turn equals testing it against the scan's first marking;
- a promised part of a global transition fires on its places alone (`Engine.fire_promised`);
  places that no longer allow it raise `Fault` and end the call (a broken reservation).
"""

from __future__ import annotations

from dataclasses import dataclass

from plcnet.codegen.st.names import Namer
from plcnet.codegen.st.pou import Var
from plcnet.net.arbitration import Arbiter
from plcnet.net.model import Arbitration, Net, Transition

INDENT = "    "


@dataclass(frozen=True)
class Rotation:
    """A ROTATION rule's members in listed order, and the variables that keep its turn."""

    members: tuple[str, ...]
    last: str  # retained: the listed position of the last winner, -1 before any
    snap: str  # the turn the scan (or the coordinator's choice) started with
    next: str  # the scan's first winner
    turned: str  # whether the scan had a winner


@dataclass(frozen=True)
class Unit:
    """A place in the rank order: one transition on its own, or a whole rotation block."""

    transitions: tuple[str, ...]
    rotation: Rotation | None = None


def rank_units(net: Net, namer: Namer) -> tuple[Unit, ...]:
    """The net's transitions in the arbiter's initial rank order, rotation blocks kept whole."""
    governed: dict[str, int] = {}
    members: dict[int, list[str]] = {}
    for number, rule in enumerate(net.arbitration):
        for name in rule.transitions:
            if name not in governed:
                governed[name] = number
                members.setdefault(number, []).append(name)
    order = [net.transitions[j].name for j in Arbiter(net).order]
    units: list[Unit] = []
    position = 0
    count = 0
    while position < len(order):
        name = order[position]
        number = governed.get(name)
        if number is None or net.arbitration[number].rule is not Arbitration.ROTATION:
            units.append(Unit((name,)))
            position += 1
            continue
        block = tuple(members[number])
        if tuple(order[position:position + len(block)]) != block:
            raise AssertionError(f"rotation {block} is not one block of the rank order")
        count += 1
        rotation = Rotation(
            block,
            last=namer.name(f"Rot{count}_Last"),
            snap=namer.name(f"Rot{count}_Snap"),
            next=namer.name(f"Rot{count}_Next"),
            turned=namer.name(f"Rot{count}_Turned"),
        )
        units.append(Unit(block, rotation))
        position += len(block)
    return tuple(units)


class NetCode:
    """Identifiers and ST fragments for one local net."""

    def __init__(self, net: Net, namer: Namer, own_done: str | None = None) -> None:
        self.net = net
        self.namer = namer
        self.place = {p.name: namer.name(p.name, "P") for p in net.places}
        self.used = {p.name: namer.name(p.name, "U") for p in net.places}
        self.signal = {s: namer.name(s, "S") for s in net.signals}
        # The own machine's done gate reads 0 from the moment this scan sent a command (as the
        # controller clears it when it commands), so conditions read it through `OwnDone`.
        self.own_done = own_done if own_done in self.signal else None
        self.done_var = namer.name("OwnDone") if self.own_done else None
        self.cmd_sent = namer.name("CmdSent")
        self.firings = namer.name("Firings")
        self.fault = namer.name("Fault")
        self.step = namer.name("Member")
        self.units = rank_units(net, namer)
        self.rotation_of: dict[str, tuple[Rotation, int]] = {
            name: (unit.rotation, k)
            for unit in self.units if unit.rotation is not None
            for k, name in enumerate(unit.rotation.members)
        }
        self.fired: dict[str, str] = {}
        self.commands: dict[tuple[str, int], str] = {}

    # -- declarations ------------------------------------------------------------------------

    def marking_vars(self) -> tuple[Var, ...]:
        return tuple(
            Var(self.place[p.name], "BOOL", "TRUE" if p.tokens else "FALSE",
                f"place {p.name!r}" + (f": {p.label}" if p.label else ""))
            for p in self.net.places
        )

    def gate_inputs(self) -> tuple[Var, ...]:
        return tuple(Var(ident, "BOOL", None, f"gate signal {s!r}") for s, ident in self.signal.items())

    def command_outputs(self, machine: str) -> tuple[Var, ...]:
        """One pulse per output arc to `machine`: TRUE in the scan a token entered its place."""
        out = []
        for p in self.net.places:
            own = [c for c in p.commands if c.machine == machine]
            for i, c in enumerate(own):
                ident = self.namer.name(p.name if len(own) == 1 else f"{p.name}_{i + 1}", "C")
                self.commands[(p.name, i)] = ident
                what = " ".join((c.machine, c.code, *(f"{k}={v}" for k, v in c.params)))
                out.append(Var(ident, "BOOL", None, f"place {p.name!r}: command {what}"))
        return tuple(out)

    def fired_outputs(self, names: tuple[str, ...]) -> tuple[Var, ...]:
        """One pulse per transition with a body: TRUE in the scan it fired."""
        out = []
        for name in names:
            t = self.net.transition(name)
            self.fired[name] = self.namer.name(name, "T")
            out.append(Var(self.fired[name], "BOOL", None,
                           f"transition {name!r}" + (f": {t.label}" if t.label else "")))
        return tuple(out)

    def rotation_vars(self) -> tuple[tuple[Var, ...], tuple[Var, ...]]:
        """(retained, temporary) variables of the rotation rules."""
        kept, temp = [], []
        for unit in self.units:
            r = unit.rotation
            if r is None:
                continue
            listed = ", ".join(r.members)
            kept.append(Var(r.last, "INT", "-1", f"rotation over {listed}: position of the last winner"))
            temp += [Var(r.snap, "INT", None, "the turn this scan started with"),
                     Var(r.next, "INT", None, "this scan's first winner"),
                     Var(r.turned, "BOOL", None, "this scan had a winner")]
        if kept:
            temp.append(Var(self.step, "INT", None, "counts through a rotation's members"))
        return tuple(kept), tuple(temp)

    def used_temps(self) -> tuple[Var, ...]:
        return tuple(Var(self.used[p.name], "BOOL", None, f"place {p.name!r} touched in this scan")
                     for p in self.net.places)

    # -- expressions ---------------------------------------------------------------------------

    def _signal_ref(self, signal: str) -> str:
        return self.done_var if signal == self.own_done and self.done_var else self.signal[signal]

    def places_allow(self, t: Transition) -> list[str]:
        inputs = set(t.input_places)
        terms = [self.place[p] for p in t.input_places]
        terms += [f"NOT {self.place[p]}" for p in t.output_places if p not in inputs]
        return terms

    def fireable(self, t: Transition) -> str:
        """Axioms 1 and 2 as one expression (TRUE for a transition nothing holds back)."""
        terms = self.places_allow(t)
        for gate in t.gates:
            ref = self._signal_ref(gate.signal)
            terms.append(ref if gate.kind.permissive else f"NOT {ref}")
        return " AND ".join(terms) or "TRUE"

    def refresh_done(self) -> list[str]:
        if not self.done_var:
            return []
        return [f"{self.done_var} := {self.signal[self.own_done]} AND NOT {self.cmd_sent};"]

    # -- statements ----------------------------------------------------------------------------

    def fire(self, t: Transition, scan: bool) -> list[str]:
        """Axiom 3 for `t`, its commands and its fired flag (and in a scan, its touched places)."""
        inputs, outputs = set(t.input_places), set(t.output_places)
        lines = [f"{self.place[p]} := FALSE;" for p in t.input_places if p not in outputs]
        lines += [f"{self.place[p]} := TRUE;" for p in t.output_places if p not in inputs]
        if scan:
            lines += [f"{self.used[p]} := TRUE;" for p in dict.fromkeys((*t.input_places, *t.output_places))]
        for p in t.output_places:
            if p in inputs:
                continue
            i = 0
            while (p, i) in self.commands:
                lines += [f"{self.commands[(p, i)]} := TRUE;", f"{self.cmd_sent} := TRUE;"]
                i += 1
        lines += [f"{self.fired[t.name]} := TRUE;", f"{self.firings} := {self.firings} + 1;"]
        return lines

    def commit(self, name: str) -> list[str]:
        """A promised part fires on its places alone; places that lost it are a fault."""
        t = self.net.transition(name)
        lines = [f"(* part {name!r} fires: its places were reserved *)",
                 f"IF {' AND '.join(self.places_allow(t)) or 'TRUE'} THEN"]
        lines += [INDENT + s for s in self.fire(t, scan=False)]
        entry = self.rotation_of.get(name)
        if entry is not None:
            lines.append(f"{INDENT}{entry[0].last} := {entry[1]};")
        lines += ["ELSE", f"{INDENT}{self.fault} := TRUE; (* broken reservation *)",
                  f"{INDENT}RETURN;", "END_IF;"]
        return lines

    def scan(self, excluded: set[str], reserved: list[tuple[str, str]]) -> list[str]:
        """The local scan: `excluded` transitions never fire here; each (flag, part) of
        `reserved` holds the part's places while the flag is TRUE."""
        lines = ["(* the scan: places touched once, transitions in rank order *)"]
        lines += [f"{self.used[p.name]} := FALSE;" for p in self.net.places]
        for flag, part in reserved:
            t = self.net.transition(part)
            touch = dict.fromkeys((*t.input_places, *t.output_places))
            lines.append(f"IF {flag} THEN {' '.join(f'{self.used[p]} := TRUE;' for p in touch)} END_IF;")
        lines += self.refresh_done()
        for unit in self.units:
            if unit.rotation is None:
                lines += self._try(unit.transitions[0], excluded, None)
                continue
            r = unit.rotation
            n = len(r.members)
            lines += [f"(* rotation over {', '.join(r.members)} *)",
                      f"{r.snap} := {r.last};", f"{r.turned} := FALSE;",
                      f"FOR {self.step} := 0 TO {n - 1} DO",
                      f"{INDENT}CASE ({r.snap} + 1 + {self.step}) MOD {n} OF"]
            for k, name in enumerate(r.members):
                lines.append(f"{INDENT * 2}{k}:")
                body = self._try(name, excluded, (r, k))
                lines += [INDENT * 3 + s for s in body]
            lines += [f"{INDENT}END_CASE;", "END_FOR;",
                      f"IF {r.turned} THEN {r.last} := {r.next}; END_IF;"]
        return lines

    def _try(self, name: str, excluded: set[str], rotation: tuple[Rotation, int] | None) -> list[str]:
        t = self.net.transition(name)
        if name in excluded:
            return [f"; (* {name!r} is a part of a global transition: it fires on its decision *)"]
        touch = dict.fromkeys((*t.input_places, *t.output_places))
        free = " OR ".join(self.used[p] for p in touch)
        cond = self.fireable(t)
        head = f"NOT ({free}) AND {cond}" if free else cond
        lines = [f"(* transition {name!r}{': ' + t.label if t.label else ''} *)", f"IF {head} THEN"]
        lines += [INDENT + s for s in self.fire(t, scan=True)]
        if rotation is not None:
            r, k = rotation
            lines.append(f"{INDENT}IF NOT {r.turned} THEN {r.turned} := TRUE; {r.next} := {k}; END_IF;")
        lines.append("END_IF;")
        return lines
