"""The machine kinds' command vocabulary and status signals, read from the library's
`machine_kinds.yaml`, so that subnets are checked against what the firmware understands.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from plcnet.errors import InputError
from plcnet.yamldoc import load

VOCABULARY_FILE = "machine_kinds.yaml"
POSITION_SIGNAL = "at_<position>"


@dataclass(frozen=True)
class KindVocabulary:
    """One machine kind: command code -> parameter names, status signals, the rest command."""

    kind: str
    commands: tuple[tuple[str, tuple[str, ...]], ...]
    signals: tuple[str, ...]
    rest: str | None = None

    def accepts(self, code: str) -> bool:
        return any(name == code for name, _ in self.commands)

    def params(self, code: str) -> tuple[str, ...]:
        return dict(self.commands)[code]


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
            commands.append((code, tuple(item.text() for item in params.sequence())))
        signals = tuple(item.text() for item in fields["signals"].sequence()) if "signals" in fields else ()
        rest = fields["rest"].text() if "rest" in fields else None
        if rest is not None and rest not in dict(commands):
            raise fields["rest"].error(f"kind {kind!r}: rest command {rest!r} is not one of its commands")
        kinds.append(KindVocabulary(kind, tuple(commands), signals, rest))
    return Vocabulary(tuple(kinds), str(path))
