# The paper's example cell (Fig. 1): conveyor CV1 carries raw parts in to S12, robot R loads them
# into the machining center MC (S32), MC processes them, R unloads them onto conveyor CV2 (S41),
# and CV2 carries them out.
name: robot_cell
label: one robot, one machining center, two conveyors
system: {node: 1, scan_ms: 10, heartbeat_ms: 100}
machines:
  CV1:
    kind: conveyor
    node: 2
    label: carries raw workpieces in
    timings: {carry_s: 1.0}
  R:
    kind: robot
    node: 3
    home: S11
    # The paper's Table 1 marks the robot's resource place when the robot is busy.
    resource: busy
    timings: {move_s: 0.4, approach_s: 0.2, retreat_s: 0.2, grip_s: 0.1, release_s: 0.1}
  MC:
    kind: machining_center
    node: 4
    timings: {clamp_s: 0.2, unclamp_s: 0.2, process_s: 2.0}
  CV2:
    kind: conveyor
    node: 5
    label: carries processed workpieces out
    timings: {carry_s: 1.0}
positions:
  S11: waiting position in front of CV1
  S31: in front of MC
  S42: in front of CV2
workplaces:
  S12: {machine: CV1, approach: S11, label: take-up position on CV1}
  S32: {machine: MC, approach: S31, label: working space of MC (the vice)}
  S41: {machine: CV2, approach: S42, label: put-down position on CV2}
task:
  entry: in
  exit: out
  operations:
    - {name: carry_in, label: carrying in, subtask: carry_in, from: in, to: S12, machines: [CV1]}
    - {name: load, label: loading, subtask: transfer, from: S12, to: S32, machines: [CV1, R, MC]}
    - {name: process, label: processing, subtask: process, at: S32, machines: [MC]}
    - {name: unload, label: unloading, subtask: transfer, from: S32, to: S41, machines: [R, MC, CV2]}
    - {name: carry_out, label: carrying out, subtask: carry_out, from: S41, to: out, machines: [CV2]}
arbitration:
  # The robot serves loading and unloading; unloading first empties the machine sooner.
  R: {rule: priority, operations: [unload, load]}
