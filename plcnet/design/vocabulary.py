"""The machine kinds' command vocabulary and status signals, read from the library's
`machine_kinds.yaml`, so that subnets are checked against what the firmware understands.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from plcnet.errors import InputError
from plcnet.yamldoc import Node, load

VOCABULARY_FILE = "machine_kinds.yaml"
POSITION_SIGNAL = "at_<position>"
# What a parameter's value must be: a robot position, a workplace with an approach position, a
# whole number. A parameter without a type takes any value.
PARAM_TYPES = ("position", "workplace", "integer")


@dataclass(frozen=True)
class KindVocabulary:
    """One machine kind: command code -> parameter names, status signals, the rest command."""

    kind: str
    commands: tuple[tuple[str, tuple[tuple[str, str | None], ...]], ...]  # code -> (param, type)
    signals: tuple[str, ...]
    rest: str | None = None

    @property
    def label(self) -> str:
        """"machining center", for sentences."""
        return self.kind.replace("_", " ")

    def accepts(self, code: str) -> bool:
        return any(name == code for name, _ in self.commands)

    def params(self, code: str) -> tuple[str, ...]:
        return tuple(name for name, _ in dict(self.commands)[code])

    def param_type(self, code: str, param: str) -> str | None:
        return dict(dict(self.commands)[code]).get(param)

    def reports(self, signal: str) -> bool:
        """Whether the kind reports `signal` (`at_<position>` itself stands for every position)."""
        return signal in self.signals


@dataclass(frozen=True)
class Vocabulary:
    kinds: tuple[KindVocabulary, ...]
    file: str

    def of(self, kind: str) -> KindVocabulary:
        for entry in self.kinds:
            if entry.kind == kind:
                return entry
        raise InputError(f"machine kind {kind!r} is not described", self.file)

    def has_signal(self, kind: str, signal: str, positions: frozenset[str]) -> bool:
        """Whether `signal` (without the machine prefix) is a status signal of the kind."""
        signals = self.of(kind).signals
        if signal in signals:
            return True
        prefix = POSITION_SIGNAL.split("<", 1)[0]
        return POSITION_SIGNAL in signals and signal.startswith(prefix) and (
            signal[len(prefix):] in positions
        )


def load_vocabulary(library_dir: Path) -> Vocabulary:
    path = library_dir / VOCABULARY_FILE
    root = load(path)
    kinds_node = root.mapping({"kinds"}).get("kinds")
    if kinds_node is None:
        raise root.error("the vocabulary needs 'kinds'")
    kinds = []
    for kind, node in kinds_node.items():
        fields = node.mapping({"commands", "signals", "rest"})
        commands = []
        for code, params in fields["commands"].items() if "commands" in fields else ():
            commands.append((code, _params(kind, code, params)))
        signals = tuple(item.text() for item in fields["signals"].sequence()) if "signals" in fields else ()
        rest = fields["rest"].text() if "rest" in fields else None
        if rest is not None and rest not in dict(commands):
            raise fields["rest"].error(f"kind {kind!r}: rest command {rest!r} is not one of its commands")
        kinds.append(KindVocabulary(kind, tuple(commands), signals, rest))
    return Vocabulary(tuple(kinds), str(path))


def _params(kind: str, code: str, node: Node) -> tuple[tuple[str, str | None], ...]:
    """`[target]` (untyped) or `{target: position}`."""
    if node.is_sequence:
        return tuple((item.text(), None) for item in node.sequence())
    typed = []
    for name, value in node.items():
        text = None if value.value() is None else value.text()
        if text is not None and text not in PARAM_TYPES:
            known = ", ".join(PARAM_TYPES)
            raise value.error(f"kind {kind!r}, command {code!r}: parameter type {text!r} is none of {known}")
        typed.append((name, text))
    return tuple(typed)
