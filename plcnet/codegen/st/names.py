"""IEC 61131-3 identifiers for a net's names, unique within one POU.

A net names its places and transitions freely (`load.picking.approaching`, `1`, `R.done`), but
an IEC identifier is letters, digits and single underscores, starts with a letter or an
underscore, never ends with one, and is compared without regard to case. `Namer` maps each name
once, keeps the mapping stable for the POU, and keeps two names apart that differ only by case
or punctuation by numbering the later one. The generated code keeps the net's own name in a
comment beside every declaration.
"""

from __future__ import annotations

import re

# Keywords of IEC 61131-3 (ST and declarations) that a bare mapped name could hit.
_KEYWORD_TEXT = """ABS ACTION AND ANY ARRAY AT BOOL BY BYTE CASE CONFIGURATION CONSTANT DATE DINT DO DT DWORD
    ELSE ELSIF END_ACTION END_CASE END_CONFIGURATION END_FOR END_FUNCTION END_FUNCTION_BLOCK END_IF
    END_PROGRAM END_REPEAT END_RESOURCE END_STEP END_STRUCT END_TRANSITION END_TYPE END_VAR
    END_WHILE EXIT FALSE FOR FROM FUNCTION FUNCTION_BLOCK IF INITIAL_STEP INT INTERVAL LINT LREAL
    LWORD MOD NOT OF ON OR PRIORITY PROGRAM READ_ONLY READ_WRITE REAL REPEAT RESOURCE RETAIN RETURN
    SINT STEP STRING STRUCT TASK THEN TIME TO TOD TRANSITION TRUE TYPE UDINT UINT ULINT UNTIL USINT
    VAR VAR_ACCESS VAR_CONFIG VAR_EXTERNAL VAR_GLOBAL VAR_INPUT VAR_IN_OUT VAR_OUTPUT VAR_TEMP
    WHILE WITH WORD WSTRING XOR"""
KEYWORDS = frozenset(_KEYWORD_TEXT.split())

_NOT_ALLOWED = re.compile(r"[^A-Za-z0-9]+")


def identifier(text: str, prefix: str = "") -> str:
    """`text` as an IEC identifier body (no uniqueness): runs of anything else become one `_`."""
    body = "_".join(part for part in _NOT_ALLOWED.split(text) if part)
    name = f"{prefix}_{body}" if prefix and body else (prefix or body)
    if not name:
        name = "X"
    if name[0].isdigit():
        name = "N" + name
    if name.upper() in KEYWORDS:
        name += "_1"
    return name


def comment(text: str) -> str:
    """`text` safe inside `(* ... *)`: a comment cannot hold its own closing bracket."""
    return text.replace("(*", "( *").replace("*)", "* )").replace("\n", " ")


class Namer:
    """Hands out identifiers unique (case-insensitively) within one POU."""

    def __init__(self, taken: tuple[str, ...] = ()) -> None:
        self._taken: set[str] = {name.upper() for name in taken}
        self._given: dict[tuple[str, str], str] = {}

    def name(self, text: str, prefix: str = "") -> str:
        """The identifier for (`prefix`, `text`), the same every time it is asked for."""
        key = (prefix, text)
        if key in self._given:
            return self._given[key]
        base = identifier(text, prefix)
        candidate, n = base, 1
        while candidate.upper() in self._taken:
            n += 1
            candidate = f"{base}_{n}"
        self._taken.add(candidate.upper())
        self._given[key] = candidate
        return candidate
