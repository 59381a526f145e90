"""The library of subtask and operation nets (paper §3: "the database of net models of general
robotic subtasks and operations"). It lives in YAML files, one net a file, never in code.

A library net has roles; each place belongs to one role and may carry an output arc (`command`),
interlocks (internal gates on the transitions that enter it), a condition on the machine bound to
a role (`when`), or a reference to a finer library net (`refine`). The pseudo-transitions `begin`
and `end` stand for the transitions around the place the net replaces.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from plcnet.design.vocabulary import PARAM_TYPES, VOCABULARY_FILE, Vocabulary, load_vocabulary
from plcnet.errors import InputError
from plcnet.yamldoc import Node, load

BEGIN = "begin"
END = "end"

_TOP = {"name", "label", "roles", "params", "defaults", "places", "transitions"}
_PLACE = {"role", "label", "command", "refine", "with", "interlock", "when"}
_TRANSITION = {"in", "out", "label"}


@dataclass(frozen=True)
class Condition:
    """`when: {machine: "{target}", can: clamp}`: keep an element only for machines that (cannot)
    accept a command."""

    machine: str
    command: str
    accepted: bool
    where: str


@dataclass(frozen=True)
class SignalSpec:
    """An interlock: a status signal that must read 1 (or 0 with `not`) before entering a place."""

    signal: str
    inhibit: bool = False
    when: Condition | None = None


@dataclass(frozen=True)
class LibPlace:
    name: str
    role: str
    where: str
    label: str = ""
    command: tuple[str, tuple[tuple[str, Any], ...]] | None = None
    refine: str | None = None
    with_: tuple[tuple[str, Any], ...] = ()
    interlock: tuple[SignalSpec, ...] = ()
    when: Condition | None = None


@dataclass(frozen=True)
class LibTransition:
    name: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    where: str
    label: str = ""


@dataclass(frozen=True)
class ParamSpec:
    """A parameter the net takes from the operation (or from `with:` above it).

    `type` is one of `plcnet.design.vocabulary.PARAM_TYPES` (None: any value); `meets` names
    another parameter whose robot position this one's must meet (a handover's two poses).
    """

    name: str
    type: str | None = None
    meets: str | None = None
    label: str = ""
    where: str = ""


@dataclass(frozen=True)
class RoleSpec:
    """A role and how to bind it when the operation does not: `{kind: robot}`, `{owner: from}`."""

    name: str
    infer: tuple[tuple[str, str], ...] = ()
    label: str = ""


@dataclass(frozen=True)
class LibraryNet:
    name: str
    file: str
    roles: tuple[RoleSpec, ...]
    places: tuple[LibPlace, ...]
    transitions: tuple[LibTransition, ...]  # internal ones, without begin and end
    entry: tuple[str, ...]  # the places `begin` marks
    exit: tuple[str, ...]  # the places `end` takes
    params: tuple[ParamSpec, ...] = ()
    defaults: tuple[tuple[str, Any], ...] = ()
    label: str = ""
    where: str = ""

    @property
    def role_names(self) -> tuple[str, ...]:
        return tuple(role.name for role in self.roles)

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(param.name for param in self.params)

    def param(self, name: str) -> ParamSpec | None:
        for param in self.params:
            if param.name == name:
                return param
        return None


@dataclass
class Library:
    """A folder of library nets, read on first use."""

    directory: Path
    _cache: dict[str, LibraryNet] = field(default_factory=dict)
    _vocabulary: Vocabulary | None = None

    @property
    def vocabulary(self) -> Vocabulary:
        if self._vocabulary is None:
            self._vocabulary = load_vocabulary(self.directory)
        return self._vocabulary

    def get(self, name: str, file: str | None = None, where: str | None = None) -> LibraryNet:
        """The net `name`; an unknown one is an error at the place that asked for it."""
        if name not in self._cache:
            path = self.directory / f"{name}.yaml"
            if name == Path(VOCABULARY_FILE).stem or not path.is_file():
                raise InputError(f"unknown subtask {name!r}: no library file {path}", file, where)
            self._cache[name] = load_library_net(path)
        return self._cache[name]


def load_library_net(path: Path) -> LibraryNet:
    root = load(path)
    top = root.mapping(_TOP)
    for key in ("name", "roles", "places", "transitions"):
        if key not in top:
            raise root.error(f"a library net needs {key!r}")
    name = top["name"].text()
    if name != path.stem:
        raise top["name"].error(f"library net {name!r} must live in {name}.yaml, not {path.name}")
    roles = tuple(_role(role, node) for role, node in top["roles"].items())
    role_names = {role.name for role in roles}
    places = tuple(_place(place, node, role_names) for place, node in top["places"].items())
    place_names = {place.name for place in places}
    entry: tuple[str, ...] = ()
    exit_: tuple[str, ...] = ()
    transitions = []
    used: set[str] = set()
    for t_name, node in top["transitions"].items():
        transition = _transition(t_name, node, place_names)
        used.update(transition.inputs, transition.outputs)
        if t_name == BEGIN:
            if transition.inputs:
                raise node.error("'begin' stands for the transitions before the net: it has no 'in'")
            entry = transition.outputs
        elif t_name == END:
            if transition.outputs:
                raise node.error("'end' stands for the transitions after the net: it has no 'out'")
            exit_ = transition.inputs
        else:
            transitions.append(transition)
    if not entry or not exit_:
        raise top["transitions"].error("a library net needs 'begin' (with out) and 'end' (with in)")
    for place in places:
        if place.name not in used:
            raise InputError(f"place {place.name!r} is on no transition", str(path), place.where)
    params = _params(top["params"]) if "params" in top else ()
    defaults_raw = top["defaults"].value() if "defaults" in top else {}
    if not isinstance(defaults_raw, dict):
        raise top["defaults"].error("defaults must be a mapping")
    return LibraryNet(
        name=name,
        file=str(path),
        roles=roles,
        places=places,
        transitions=tuple(transitions),
        entry=entry,
        exit=exit_,
        params=params,
        defaults=tuple(sorted((str(k), v) for k, v in defaults_raw.items())),
        label=top["label"].text() if "label" in top else "",
        where=root.where,
    )


def _params(node: Node) -> tuple[ParamSpec, ...]:
    """`[target]`, or `{giver_at: {type: position}, taker_at: {type: position, meets: giver_at}}`."""
    if node.is_sequence:
        return tuple(ParamSpec(item.text(), where=f"{node.file}:{item.where}") for item in node.sequence())
    specs = []
    names = {name for name, _ in node.items()}
    for name, value in node.items():
        where = f"{value.file}:{value.where}"
        if value.value() is None:
            specs.append(ParamSpec(name, where=where))
            continue
        fields = value.mapping({"type", "meets", "label"})
        type_ = fields["type"].text() if "type" in fields else None
        if type_ is not None and type_ not in PARAM_TYPES:
            known = ", ".join(PARAM_TYPES)
            raise fields["type"].error(f"parameter {name!r}: type {type_!r} is none of {known}")
        meets = fields["meets"].text() if "meets" in fields else None
        if meets is not None and (meets not in names or meets == name):
            raise fields["meets"].error(f"parameter {name!r} meets {meets!r}, which is no other parameter")
        if meets is not None and type_ != "position":
            raise fields["meets"].error(f"parameter {name!r}: only a position can meet another")
        label = fields["label"].text() if "label" in fields else ""
        specs.append(ParamSpec(name, type_, meets, label, where))
    return tuple(specs)


def _role(name: str, node: Node) -> RoleSpec:
    if node.value() is None:
        return RoleSpec(name)
    fields = node.mapping({"infer", "label"})
    infer: tuple[tuple[str, str], ...] = ()
    if "infer" in fields:
        rule = fields["infer"].mapping({"kind", "owner"})
        if len(rule) != 1:
            raise fields["infer"].error(f"role {name!r}: infer by one of 'kind' or 'owner'")
        infer = tuple((key, value.text()) for key, value in rule.items())
    return RoleSpec(name, infer, fields["label"].text() if "label" in fields else "")


def _condition(node: Node) -> Condition:
    fields = node.mapping({"machine", "can", "cannot"})
    if "machine" not in fields or ("can" in fields) == ("cannot" in fields):
        raise node.error("a condition is {machine: ..., can: COMMAND} or {machine: ..., cannot: COMMAND}")
    accepted = "can" in fields
    command = fields["can" if accepted else "cannot"].text()
    return Condition(fields["machine"].text(), command, accepted, f"{node.file}:{node.where}")


def _signal(node: Node) -> SignalSpec:
    if node.is_scalar:
        text = node.text().strip()
        if text.startswith("not "):
            return SignalSpec(text[4:].strip(), inhibit=True)
        return SignalSpec(text)
    fields = node.mapping({"signal", "inhibit", "when"})
    if "signal" not in fields:
        raise node.error("an interlock needs 'signal'")
    return SignalSpec(
        fields["signal"].text(),
        fields["inhibit"].boolean() if "inhibit" in fields else False,
        _condition(fields["when"]) if "when" in fields else None,
    )


def _place(name: str, node: Node, roles: set[str]) -> LibPlace:
    fields = node.mapping(_PLACE)
    if "role" not in fields:
        raise node.error(f"place {name!r} needs a role")
    role = fields["role"].text()
    if role not in roles:
        known = ", ".join(sorted(roles))
        raise fields["role"].error(f"place {name!r}: unknown role {role!r} (roles: {known})")
    if "command" in fields and "refine" in fields:
        raise node.error(f"place {name!r}: a place has an output arc or a refinement, not both")
    command = None
    if "command" in fields:
        spec = fields["command"].mapping({"code", "params"})
        if "code" not in spec:
            raise fields["command"].error(f"place {name!r}: a command needs 'code'")
        params = spec["params"].value() if "params" in spec else {}
        if not isinstance(params, dict):
            raise spec["params"].error("command params must be a mapping")
        command = (spec["code"].text(), tuple(sorted((str(k), v) for k, v in params.items())))
    with_raw = fields["with"].value() if "with" in fields else {}
    if not isinstance(with_raw, dict):
        raise fields["with"].error("'with' must be a mapping")
    interlock = tuple(_signal(i) for i in fields["interlock"].sequence()) if "interlock" in fields else ()
    return LibPlace(
        name=name,
        role=role,
        where=node.where,
        label=fields["label"].text() if "label" in fields else "",
        command=command,
        refine=fields["refine"].text() if "refine" in fields else None,
        with_=tuple((str(k), v) for k, v in with_raw.items()),
        interlock=interlock,
        when=_condition(fields["when"]) if "when" in fields else None,
    )


def _transition(name: str, node: Node, places: set[str]) -> LibTransition:
    fields = node.mapping(_TRANSITION)

    def side(key: str) -> tuple[str, ...]:
        names = tuple(item.text() for item in fields[key].sequence()) if key in fields else ()
        for place in names:
            if place not in places:
                raise fields[key].error(f"transition {name!r}: unknown place {place!r}")
        if len(set(names)) != len(names):
            raise fields[key].error(f"transition {name!r}: a place listed twice")
        return names

    return LibTransition(
        name, side("in"), side("out"), node.where, fields["label"].text() if "label" in fields else ""
    )
