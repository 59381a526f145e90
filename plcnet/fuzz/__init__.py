"""Deterministic simulation testing (`plcnet fuzz`): the real controllers and emulated devices
of a cell on the simulated clock and wire, under fault schedules drawn from seeds, judged by
invariants read from the plant and the run's log, failures shrunk to their fewest faults.

`schedule` draws what goes wrong, `inject` puts it into a run with the project's injectors,
`runner` runs and judges one schedule (`invariants`, and `promises` on the wire), `shrink` cuts a
failing schedule down (fewest faults, then shortest windows),
`exhaustive` runs every small fault pattern of each global transition's round, `campaign` many
seeds over many cells.
"""
