"""The controllers of a cell (paper §4–§5): fixed-cycle PLC scans over nets, and the coordinator.

- `plan`: what each controller runs (its net, its parts of global transitions), from the design.
- `node`: the PLC scan itself (input image, evaluate, output image), heartbeats, health, stats.
- `machine`: a machine controller running its local net against its device.
- `system`: the system controller: conceptual net + coordinator.
- `coordinator`, `participant`, `direct`: the global-transition protocols, free of bus details.
- `conformance`: place-invariant checks after every firing.

Control talks to machines only in frames (`plcnet.fieldbus`); it never imports the emulated
devices, so the same controllers drive real firmware.
"""
