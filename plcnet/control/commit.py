"""Firing a promised part of a global transition.

A participant that reported its part enabled has reserved the part's places, so when the Fire
arrives the place conditions of axiom 1 still hold; its gates may have moved since the report.
The promise wins: firing only part of a global transition would be worse than firing on a gate
that changed after the decision. The engine fires it (`Engine.fire_promised`, axiom 3 as for any
firing); places that no longer allow it are a broken reservation, a bug (`EngineError`).
"""

from __future__ import annotations

from plcnet.net.engine import Engine, Firing


def commit(engine: Engine, name: str) -> Firing:
    return engine.fire_promised(name)
