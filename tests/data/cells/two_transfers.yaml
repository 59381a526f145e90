# The robot carries each part twice in a row: CV1 -> MC1 (it only clamps the part, a fixture
# station) -> MC2 (process) -> CV2. While a part waits in MC1 the robot is free to unload MC2.
name: two_transfers
system: {node: 1, scan_ms: 10, heartbeat_ms: 100}
library: ../../../cells/library
machines:
  CV1: {kind: conveyor, node: 2, timings: {carry_s: 1.0}}
  R: {kind: robot, node: 3, home: S11}
  MC1: {kind: machining_center, node: 4}
  MC2: {kind: machining_center, node: 6}
  CV2: {kind: conveyor, node: 5}
positions:
  S11: front of CV1
  S31: front of MC1
  S51: front of MC2
  S42: front of CV2
workplaces:
  S12: {machine: CV1, approach: S11}
  S32: {machine: MC1, approach: S31}
  S52: {machine: MC2, approach: S51}
  S41: {machine: CV2, approach: S42}
task:
  entry: in
  exit: out
  operations:
    - {name: carry_in, subtask: carry_in, from: in, to: S12, machines: [CV1]}
    - {name: load1, subtask: transfer, from: S12, to: S32, machines: [CV1, R, MC1]}
    - {name: move12, subtask: transfer, from: S32, to: S52, machines: [R, MC1, MC2]}
    - {name: process2, subtask: process, at: S52, machines: [MC2]}
    - {name: unload, subtask: transfer, from: S52, to: S41, machines: [R, MC2, CV2]}
    - {name: carry_out, subtask: carry_out, from: S41, to: out, machines: [CV2]}
