"""The rule book and the one loader that `check`, `design`, `run`, `emulate` and `dbc` share.

Every rule the emulated plant or the bus would enforce that follows from the cell file alone is
checked when the cell is loaded, so a cell that passes `plcnet check` does not fail for it at run
time. The rules are listed in `RULES` (and in docs/design.md, "The rule book"); each error is one
line with the user's file, line and rule.

    loaded = load("cells/robot_cell.yaml")
    loaded.design.local["R"], loaded.database
"""

from plcnet.rulebook.book import RULES, Rule, rule
from plcnet.rulebook.loader import LoadedCell, checked, load

__all__ = ["RULES", "LoadedCell", "Rule", "checked", "load", "rule"]
