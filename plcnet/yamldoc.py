"""YAML documents that remember where each value came from, for one-line error messages.

PyYAML's composed node tree carries line and column marks; `Node` wraps it so that loaders can
walk plain values and still say "cells/x.yaml:12:5: unknown machine 'R2'".
"""

from __future__ import annotations

import math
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
        """The plain Python value (scalars typed as YAML's safe loader types them). A tag the safe
        loader does not know, or one whose text it cannot make (`!!int "abc"`), is bad input here."""
        if self._node.tag == MERGE_TAG:
            raise self.error("YAML merge keys (<<) are not supported: write the keys out")
        try:
            return _construct(self._node)
        except yaml.YAMLError as exc:
            problem = getattr(exc, "problem", None) or str(exc)
            raise self.error(" ".join(str(problem).split())) from None
        except (ValueError, TypeError, OverflowError) as exc:
            raise self.error(f"{self._node.tag} cannot hold {self._node.value!r}: {exc}") from None

    def _expected(self, what: str) -> InputError:
        """A list or mapping where a scalar belongs, named without building it (it may be an alias bomb)."""
        return self.error(f"expected {what}, got a {'list' if self.is_sequence else 'mapping'}")

    def text(self) -> str:
        if not self.is_scalar:
            raise self.error("expected a scalar")
        return str(self.value())

    def integer(self) -> int:
        if not self.is_scalar:
            raise self._expected("an integer")
        value = self.value()
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(f"expected an integer, got {value!r}")
        return value

    def number(self) -> float:
        if not self.is_scalar:
            raise self._expected("a number")
        value = self.value()
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.error(f"expected a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:  # an integer no float holds
            number = math.inf
        if not math.isfinite(number):  # YAML's .nan and .inf: no timing, rate or cycle means them
            raise self.error(f"expected a finite number, got {value!r}")
        return number

    def boolean(self) -> bool:
        if not self.is_scalar:
            raise self._expected("true or false")
        value = self.value()
        if not isinstance(value, bool):
            raise self.error(f"expected true or false, got {value!r}")
        return value


MERGE_TAG = "tag:yaml.org,2002:merge"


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
    except yaml.reader.ReaderError as exc:  # a character YAML forbids: PyYAML gives no mark, only a position
        where = _place_of(text, exc.position)
        raise InputError(f"YAML error: character #x{exc.character:04x} is not allowed ({exc.reason})",
                         file, where) from None
    except yaml.YAMLError as exc:
        raise InputError(f"YAML error: {exc}", file) from None
    if node is None:
        raise InputError("the file is empty", file)
    _check_expansion(node, file)
    return Node(node, file)


MAX_VALUES = 1_000_000  # values a document may expand to through its aliases


def _check_expansion(root: yaml.Node, file: str) -> None:
    """Refuse a document whose aliases expand it past `MAX_VALUES` values (an alias bomb: a few
    lines that a walk or a message would take hours and gigabytes to spell out) or into itself.

    The composer gives an alias the node of its anchor, so sizes are counted once per node.
    """
    sizes: dict[int, int] = {}
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        if id(node) in sizes and not done:
            if sizes[id(node)] < 0:
                raise Node(node, file).error("an alias that contains itself")
            continue
        children = [c for pair in node.value for c in pair] if isinstance(node, yaml.MappingNode) else (
            node.value if isinstance(node, yaml.SequenceNode) else [])
        if not done:
            sizes[id(node)] = -1  # being counted
            stack.append((node, True))
            stack.extend((child, False) for child in children)
            continue
        size = 1 + sum(sizes[id(child)] for child in children)
        if size > MAX_VALUES:
            raise Node(node, file).error(
                f"the aliases in this value expand it to more than {MAX_VALUES:,} values")
        sizes[id(node)] = size


def _place_of(text: str, position: int) -> str:
    """line:column of a reader error's position: libyaml counts UTF-8 bytes, PyYAML characters."""
    libyaml = COMPOSER is not yaml.SafeLoader
    before = text.encode()[:position].decode(errors="ignore") if libyaml else text[:position]
    return f"{before.count(chr(10)) + 1}:{len(before) - before.rfind(chr(10))}"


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
    except UnicodeDecodeError as exc:  # the place of the first byte that is not UTF-8
        data = exc.object
        line = data.count(b"\n", 0, exc.start) + 1
        column = len(data[data.rfind(b"\n", 0, exc.start) + 1:exc.start].decode(errors="replace")) + 1
        raise InputError(f"not UTF-8: byte 0x{data[exc.start]:02x} ({exc.reason})", str(path),
                         f"{line}:{column}") from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc}", str(path)) from None
