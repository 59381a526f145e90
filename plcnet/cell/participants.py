"""Who takes part in a cell's control, and how a global transition is synchronised between them.

A cell file describes one system controller (its `system:` section) and one controller per
machine; the design layer derives which of them take part in each global transition and how it is
synchronised, the control layer runs them, and the fieldbus layer names their bus nodes. All three
need the same two words, and the layer table (tests/test_layers.py) lets design import only `net`
and `cell`, and control only `net`, `cell` and `fieldbus`. `net` is the pure P/T model and knows
nothing of controllers, so the lowest layer they share that speaks of controllers is this one.

`Via` is a `StrEnum`, so it reads and prints as the words the coordinator table and
`plcnet design --json` have always shown ("coordinator", "direct").
"""

from __future__ import annotations

from enum import StrEnum

SYSTEM = "system"  # the system controller's name among a cell's controllers and participants


class Via(StrEnum):
    """How a global transition is synchronised (paper §4, Fig. 8)."""

    COORDINATOR = "coordinator"  # participants report, the coordinator fires
    DIRECT = "direct"  # two machine controllers, request and reply, no coordinator
