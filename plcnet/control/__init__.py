"""The controllers of a cell (paper §4–§5): fixed-cycle PLC scans over nets, and the coordinator.

- `plan`: what each controller runs (its net, its parts of global transitions), from the design.
- `node`: the PLC scan itself (input image, evaluate, output image), heartbeats, health, stats,
  and the public methods that step a controller from outside (`run_scan`, `run_heartbeat`,
  `request_reset`, `snapshot`).
- `machine`: a machine controller running its local net against its device.
- `system`: the system controller: conceptual net + coordinator.
- `build`: the one builder of a controller from the plan (`build_controller`, `controller_port`),
  used by the runtime, the replay and tests.
- `stepping`: a controller on its own clock and bus, stepped by a replay or a test.
- `snapshot`: what a controller is, read from outside (state, marking, faults, counts).
- `protocol`: the global-transition protocols (coordinator, participant, direct), free of bus details.
- `conformance`: place-invariant checks after every firing.

Control talks to machines only in frames (`plcnet.fieldbus`, whose `names` and `vocabulary` say
what each frame is called and what its values mean); it never imports the emulated devices, so the
same controllers drive real firmware.
"""
