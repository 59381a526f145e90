"""Emulated machine firmware: the devices a cell's controllers drive over CAN (paper §5).

Each machine of a cell is its own bus node (`DeviceNode`) that answers only its `<M>_Command`
frames and publishes `<M>_Status` (on change and at the DBC cycle time), with the durations of the
cell file. The firmware (`Conveyor`, `Robot`, `MachiningCenter`) is strict: a command in the wrong
state is refused (State=error), an interlock violation is a fault latched until reset. All machines
of one process share a `Plant`, the physical world where workpieces are tracked from the entry to
the exit. Faults are injected from the cell file's `faults:` or by a test (`plcnet.devices.faults`).
`Emulator` builds the whole set; `plcnet emulate` runs it alone for controllers in other processes.

This package builds on plcnet.cell, plcnet.clock and plcnet.fieldbus and never imports
plcnet.control or plcnet.design: controllers must work against real hardware just the same.
"""

from plcnet.devices.conveyor import Conveyor
from plcnet.devices.emulator import FIRMWARE, Emulator, select_machines
from plcnet.devices.faults import FaultPlan, device_random, machine_faults, parse_faults
from plcnet.devices.firmware import Firmware
from plcnet.devices.machining_center import MachiningCenter
from plcnet.devices.node import DeviceNode, device_database
from plcnet.devices.plant import Plant, Workpiece
from plcnet.devices.robot import Robot
from plcnet.devices.route import RouteStep
from plcnet.devices.vocabulary import CODES, Error, State

__all__ = [
    "CODES",
    "FIRMWARE",
    "Conveyor",
    "DeviceNode",
    "Emulator",
    "Error",
    "FaultPlan",
    "Firmware",
    "MachiningCenter",
    "Plant",
    "Robot",
    "RouteStep",
    "State",
    "Workpiece",
    "device_database",
    "device_random",
    "machine_faults",
    "parse_faults",
    "select_machines",
]
