"""Hardware-in-the-loop style testing in one import: every name of the modules below.

- the cell under test, `HilCell` and `start_cell` (`plcnet.testing.hilcell`);
- the bus monitor, `BusMonitor` and `Seen` (`plcnet.testing.monitor`);
- controller-side frame faults, `inject_port_faults` and `FaultyBus` (`plcnet.testing.faulty_bus`);
- the oracles, `global_firing_problems`, `path_problems`, `route_problems`,
  `firing_sequence_problem`, ... (`plcnet.testing.oracles`);
- recorded runs read back, `recorded_log` (`plcnet.testing.recorded`).
"""

from plcnet.testing.faulty_bus import FaultyBus, PassThroughBus, inject_port_faults
from plcnet.testing.hilcell import HilCell, plan_of, private_bus, start_cell
from plcnet.testing.monitor import BusMonitor, Seen
from plcnet.testing.oracles import (
    COORDINATION,
    coordination_floor,
    coordination_frames,
    expected_route,
    fire_times,
    firing_sequence_problem,
    global_firing_problems,
    in_flight,
    interlock_problems,
    path_problems,
    route_problems,
    workpiece_paths,
)
from plcnet.testing.recorded import recorded_log

__all__ = [
    "COORDINATION",
    "BusMonitor",
    "FaultyBus",
    "HilCell",
    "PassThroughBus",
    "Seen",
    "coordination_floor",
    "coordination_frames",
    "expected_route",
    "fire_times",
    "firing_sequence_problem",
    "global_firing_problems",
    "in_flight",
    "inject_port_faults",
    "interlock_problems",
    "path_problems",
    "plan_of",
    "private_bus",
    "recorded_log",
    "route_problems",
    "start_cell",
    "workpiece_paths",
]
