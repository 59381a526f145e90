"""YAML documents that remember where each value came from, for one-line error messages.

PyYAML's composed node tree carries line and column marks; `Node` wraps it so that loaders can
walk plain values and still say "cells/x.yaml:12:5: unknown machine 'R2'".
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

from plcnet.errors import InputError


class Node:
    """One value of a YAML document with its position in the file."""

    def __init__(self, node: yaml.Node, file: str, key: yaml.Node | None = None) -> None:
        self._node = node
        self.file = file
        self._key = key  # the key this value stands under in its mapping, if any

    @property
    def where(self) -> str:
        mark = self._node.start_mark
        return f"{mark.line + 1}:{mark.column + 1}"

    @property
    def key_where(self) -> str:
        """line:column of the key this value stands under (of the value itself without one)."""
        if self._key is None:
            return self.where
        mark = self._key.start_mark
        return f"{mark.line + 1}:{mark.column + 1}"

    def error(self, message: str) -> InputError:
        return InputError(message, self.file, self.where)

    @property
    def is_mapping(self) -> bool:
        return isinstance(self._node, yaml.MappingNode)

    @property
    def is_sequence(self) -> bool:
        return isinstance(self._node, yaml.SequenceNode)

    @property
    def is_scalar(self) -> bool:
        return isinstance(self._node, yaml.ScalarNode)

    def items(self) -> Iterator[tuple[str, Node]]:
        """Key/value pairs of a mapping; keys as strings; a repeated key is an error."""
        if not self.is_mapping:
            raise self.error("expected a mapping")
        seen: set[str] = set()
        for key_node, value_node in self._node.value:
            key = Node(key_node, self.file)
            name = str(key.value())
            if name in seen:
                raise key.error(f"duplicate key {name!r}")
            seen.add(name)
            yield name, Node(value_node, self.file, key_node)

    def mapping(self, allowed: set[str] | None = None) -> dict[str, Node]:
        result = dict(self.items())
        if allowed is not None:
            for key, value in result.items():
                if key not in allowed:
                    raise value.error(f"unknown key {key!r} (expected one of {sorted(allowed)})")
        return result

    def sequence(self) -> list[Node]:
        if not self.is_sequence:
            raise self.error("expected a list")
        return [Node(child, self.file) for child in self._node.value]

    def value(self) -> Any:
        """The plain Python value (scalars typed as YAML's safe loader types them)."""
        return _construct(self._node)

    def text(self) -> str:
        if not self.is_scalar:
            raise self.error("expected a scalar")
        return str(self.value())

    def integer(self) -> int:
        value = self.value()
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f"expected an integer, got {value!r}")
        return value

    def number(self) -> float:
        value = self.value()
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(f"expected a number, got {value!r}")
        return float(value)

    def boolean(self) -> bool:
        value = self.value()
        if not isinstance(value, bool):
            raise self.error(f"expected true or false, got {value!r}")
        return value


def _construct(node: yaml.Node) -> Any:
    loader = yaml.SafeLoader("")
    try:
        return loader.construct_object(node, deep=True)
    finally:
        loader.dispose()


# libyaml's parser when PyYAML has it (its wheels do): the same nodes and marks, 15x faster, which
# is most of the time a cell takes to load (the library's nets are YAML files too).
COMPOSER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def parse(text: str, file: str) -> Node:
    """Parse one YAML document; a syntax error becomes an `InputError` at its line."""
    try:
        node = yaml.compose(text, Loader=COMPOSER)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{mark.line + 1}:{mark.column + 1}" if mark else None
        raise InputError(f"YAML syntax error: {exc.problem or exc}", file, where) from None
    except yaml.YAMLError as exc:
        raise InputError(f"YAML error: {exc}", file) from None
    if node is None:
        raise InputError("the file is empty", file)
    return Node(node, file)


def locate(file: str, *keys: str) -> str | None:
    """line:column of the value at `keys` (mapping keys, outermost first) in a YAML file.

    For errors found on a model object that no longer holds its nodes: the place as deep as the
    keys lead (the last key that exists), None when the file cannot be read.
    """
    try:
        node = load(file)
    except InputError:
        return None
    for key in keys:
        if not node.is_mapping:
            break
        found = dict(node.items()).get(key)
        if found is None:
            break
        node = found
    return node.where


def load(path: str | Path) -> Node:
    """Read and parse a YAML file; a missing or unreadable file is an `InputError`."""
    return parse(read_text(path), str(path))


def read_text(path: str | Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError("no such file", str(path)) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a file", str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", str(path)) from None
