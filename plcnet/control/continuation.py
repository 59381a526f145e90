"""What a running controller holds beyond its retained state, so a replay continues it mid-run.

The retained state (`plcnet.control.retain`) is what a controller needs after a restart: the rest
it must forget (inputs are read again, clocks start again, the machine is reconciled). A part of a
rotated recording does not begin with a restart: the controllers ran on. To re-execute that part
alone, a replay needs the controller as it was at that scan boundary, so `live_state(node)` adds
what a restart forgets, as plain JSON data: the node's heartbeat state, start count and start
time, the gate values of its engine, the alive counters it sends and expects, the scan timing its
heartbeat reports, and its kind's
bookkeeping (a machine controller's input image, command and status clocks; the system
controller's view of every node's heartbeat and the Fires it may send again).

`continue_live(node, live)` applies it to a controller built on the same plan that was restored
from the retained state and started: afterwards it is, for every input, the controller that ran.

Not covered: a timer a controller set on its scheduler (the command repeated a heartbeat after a
reset); a snapshot taken inside that heartbeat does not bring it back.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

from plcnet.control.machine import MachineController
from plcnet.control.node import ControllerNode
from plcnet.control.system import SystemController
from plcnet.fieldbus import NodeState
from plcnet.fieldbus.signals import status_signals


def _gates(node: ControllerNode) -> list[str]:
    return sorted({gate.signal for t in node.me.net.transitions for gate in t.gates})


def live_state(node: ControllerNode) -> dict[str, Any]:
    """What `node` holds now beyond `node.retained()` (fresh containers: JSON data)."""
    endpoint = node.port.endpoint
    live: dict[str, Any] = {
        "state": node.state.value,
        "starts": node.starts,
        "restored": node.restored,
        "started_at": node.started_at,
        "suspended": node.suspended,
        "failures": sorted(node._failures),
        "gates": {name: node.engine.signal(name) for name in _gates(node)},
        "tx_counters": endpoint.tx_counters(),
        "rx_counters": {str(frame_id): counter for frame_id, counter in endpoint._rx_counter.items()},
        # What the heartbeat says of the scans so far (its Lateness and Overruns).
        "lateness_max_s": node.stats.lateness_max_s,
        "overruns": node.stats.overruns,
    }
    if isinstance(node, MachineController):
        live.update(_machine(node))
    elif isinstance(node, SystemController):
        live.update(_system(node))
    return live


def _machine(node: MachineController) -> dict[str, Any]:
    fires, releases, syncs = node._held_inputs
    return {
        "status": {machine: dict(signals) for machine, signals in node.status.items()},
        "signals": dict(node._signals),
        "command_sent_at": node.command_sent_at,
        "command_resent_at": node._command_resent_at,
        "last_status_at": node.last_status_at,
        "rejoining": node.rejoining,
        "held": {"fires": [dict(s) for s in fires], "releases": [dict(s) for s in releases],
                 "syncs": [[sender, dict(s)] for sender, s in syncs]},
        "resync": node._resync,  # the system's ask for its reports, not served yet (rejoining)
        "pending_since": {gid: p.since for gid, p in node.participant.pending.items()},
    }


def _system(node: SystemController) -> dict[str, Any]:
    return {
        "last_seen": dict(node.last_seen),
        "node_state": dict(node.node_state),
        "down": sorted(node.down),
        "waiting": sorted(node.waiting),
        "fires_at_beat": dict(node.fires_at_beat),
        "fire_log": {m: [[t, gid, seq] for t, gid, seq in log] for m, log in node.fire_log.items() if log},
        "refired": {m: [[gid, seq, n] for (gid, seq), n in c.items()] for m, c in node.refired.items() if c},
        "exhausted_at": dict(node.exhausted_at),
        "starts_seen": dict(node.starts_seen),
        "resync_asked": {m: list(asked) for m, asked in node.resync_asked.items()},
    }


def continue_live(node: ControllerNode, live: dict[str, Any]) -> None:
    """Make a restored, started `node` the controller that ran (see the module docstring); a
    malformed `live` raises KeyError, TypeError or ValueError."""
    node.state = NodeState(live["state"])
    node.starts = int(live["starts"])
    node.restored = bool(live["restored"])
    node.started_at = float(live["started_at"])
    node.suspended = bool(live["suspended"])
    node._failures = {str(f) for f in live["failures"]}
    node.engine.set_signals({str(k): bool(v) for k, v in live["gates"].items()})
    endpoint = node.port.endpoint
    endpoint.continue_counters(dict(live["tx_counters"]))
    endpoint.forget()
    endpoint._rx_counter.update({int(k): int(v) for k, v in live["rx_counters"].items()})
    node.stats.lateness_max_s = float(live["lateness_max_s"])
    node.stats.overruns = int(live["overruns"])
    if isinstance(node, MachineController):
        _continue_machine(node, live)
    elif isinstance(node, SystemController):
        _continue_system(node, live)


def _optional_time(value: Any) -> float | None:
    return None if value is None else float(value)


def _continue_machine(node: MachineController, live: dict[str, Any]) -> None:
    node.status = {str(m): dict(s) for m, s in live["status"].items()}
    node._status_signals = {m: status_signals(m, s, node.positions) for m, s in node.status.items()}
    node._signals = {str(k): bool(v) for k, v in live["signals"].items()}
    node.command_sent_at = _optional_time(live["command_sent_at"])
    node._command_resent_at = float(live["command_resent_at"])
    node.last_status_at = _optional_time(live["last_status_at"])
    node.rejoining = live["rejoining"]
    held = live["held"]
    node._held_inputs = ([dict(s) for s in held["fires"]], [dict(s) for s in held["releases"]],
                         [(str(sender), dict(s)) for sender, s in held["syncs"]])
    node._resync = bool(live.get("resync", False))  # (snapshots made before it was kept: none)
    pending = node.participant.pending
    for gid, since in live["pending_since"].items():
        pending[gid].since = float(since)


def _continue_system(node: SystemController, live: dict[str, Any]) -> None:
    node.last_seen = {str(m): float(t) for m, t in live["last_seen"].items()}
    node.node_state = {str(m): str(s) for m, s in live["node_state"].items()}
    node.down = {str(m) for m in live["down"]}
    node.waiting = {str(m) for m in live["waiting"]}
    node.fires_at_beat = Counter({str(m): int(n) for m, n in live["fires_at_beat"].items()})
    for machine, log in node.fire_log.items():
        log.clear()
        log.extend((float(t), str(gid), int(seq)) for t, gid, seq in live["fire_log"].get(machine, ()))
    for machine, budget in node.refired.items():
        budget.clear()
        budget.update({(str(gid), int(seq)): int(n) for gid, seq, n in live["refired"].get(machine, ())})
    node.exhausted_at = {str(m): float(t) for m, t in live["exhausted_at"].items()}
    node.resync_asked = {str(m): (int(a), int(b), int(c))  # (snapshots made before: none)
                         for m, (a, b, c) in live.get("resync_asked", {}).items()}
    node.starts_seen = {str(m): int(n) for m, n in live["starts_seen"].items()}
