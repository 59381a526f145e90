"""Templated text in library subnets: `"{from.approach}"`, `"{carrier}.at_{to.approach}"`.

A library subnet is written once for every cell; the names it needs (workplaces, the machines
bound to its roles, the operation's params) are filled in from a `Context` when it is used.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from plcnet.errors import InputError

_FIELD = re.compile(r"\{([A-Za-z_]\w*)((?:\.\w+)*)\}")


@dataclass(frozen=True)
class Spot:
    """A positional state as templates see it: `{from}`, `{from.approach}`, `{from.owner}`."""

    name: str
    approach: str | None = None
    owner: str | None = None
    label: str = ""

    def __str__(self) -> str:
        return self.name


Context = Mapping[str, Any]


def render(template: Any, context: Context, where: str) -> Any:
    """Fill in a template; a template that is one whole `{x}` keeps the value's type."""
    if not isinstance(template, str):
        return template
    whole = _FIELD.fullmatch(template)
    if whole:
        return _lookup(whole, context, where)
    return _FIELD.sub(lambda match: str(_lookup(match, context, where)), template)


def _lookup(match: re.Match[str], context: Context, where: str) -> Any:
    name, path = match.group(1), match.group(2)
    if name not in context:
        known = ", ".join(sorted(context))
        raise InputError(f"template {match.group(0)!r}: no value for {name!r} (known: {known})", where=where)
    value = context[name]
    for attribute in filter(None, path.split(".")):
        value = getattr(value, attribute, None) if not isinstance(value, Mapping) else value.get(attribute)
        if value is None:
            raise InputError(f"template {match.group(0)!r}: {name} has no {attribute}", where=where)
    return value
