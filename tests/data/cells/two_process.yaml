# One machining center, two process operations in a row on each part: rough (program 1), then
# finish (program 2), the same machine in two operations at one workplace.
name: two_process
system: {node: 1, scan_ms: 10, heartbeat_ms: 100}
library: ../../../cells/library
machines:
  CV1: {kind: conveyor, node: 2, timings: {carry_s: 1.0}}
  R: {kind: robot, node: 3, home: S11}
  MC: {kind: machining_center, node: 4}
  CV2: {kind: conveyor, node: 5}
positions:
  S11: front of CV1
  S31: front of MC
  S42: front of CV2
workplaces:
  S12: {machine: CV1, approach: S11}
  S32: {machine: MC, approach: S31}
  S41: {machine: CV2, approach: S42}
task:
  entry: in
  exit: out
  operations:
    - {name: carry_in, subtask: carry_in, from: in, to: S12, machines: [CV1]}
    - {name: load, subtask: transfer, from: S12, to: S32, machines: [CV1, R, MC]}
    - {name: rough, subtask: process, at: S32, machines: [MC], params: {program: 1}}
    - {name: finish, subtask: process, at: S32, machines: [MC], params: {program: 2}}
    - {name: unload, subtask: transfer, from: S32, to: S41, machines: [R, MC, CV2]}
    - {name: carry_out, subtask: carry_out, from: S41, to: out, machines: [CV2]}
