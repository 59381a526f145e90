# A two-step machining line: conveyor CV1 carries raw parts in to S12; robot R1 loads the lathe
# MC1 (S32), which turns them; R1 takes the part out and hands it to robot R2 in mid-air (H1/H2);
# R2 puts it into the milling center MC2 (S52), which mills it with a roughing and then a finishing
# program (two operations of one machine in a row); R2 unloads it onto conveyor CV2 (S41), which
# carries it out. Both robots serve two runs of operations each: taking parts out goes first, so
# the machines are emptied sooner.
name: two_step_line
label: lathe, handover, milling center with two programs, two robots, two conveyors
system: {node: 1, scan_ms: 10, heartbeat_ms: 100}
machines:
  CV1:
    kind: conveyor
    node: 2
    label: carries raw workpieces in
    timings: {carry_s: 1.0}
  R1:
    kind: robot
    node: 3
    home: S11
    label: loads the lathe and hands the turned part to R2
    timings: {move_s: 0.5, approach_s: 0.2, retreat_s: 0.2, grip_s: 0.1, release_s: 0.1}
  MC1:
    kind: machining_center
    node: 4
    label: the lathe
    timings: {clamp_s: 0.3, unclamp_s: 0.3, process_s: 2.5}
  R2:
    kind: robot
    node: 5
    home: S51
    resource: busy
    label: takes the part from R1, loads and unloads the milling center
    timings: {move_s: 0.5, approach_s: 0.2, retreat_s: 0.2, grip_s: 0.15, release_s: 0.1}
  MC2:
    kind: machining_center
    node: 6
    label: the milling center
    timings: {clamp_s: 0.3, unclamp_s: 0.3, process_s: 1.5}
  CV2:
    kind: conveyor
    node: 7
    label: carries finished workpieces out
    timings: {carry_s: 1.0}
positions:
  S11: R1 waiting in front of CV1 (R1's home)
  S31: R1 in front of the lathe
  H1: R1 holding the part out at the handover point
  H2: {label: 'R2 facing H1, its gripper around the part R1 holds out', meets: H1}
  S51: R2 waiting between the milling center and CV2 (R2's home)
  S53: R2 in front of the milling center
  S42: R2 in front of CV2
workplaces:
  S12: {machine: CV1, approach: S11, label: take-up position on CV1}
  S32: {machine: MC1, approach: S31, label: the lathe's chuck}
  S52: {machine: MC2, approach: S53, label: the milling center's vice}
  S41: {machine: CV2, approach: S42, label: put-down position on CV2}
task:
  entry: in
  exit: out
  operations:
    - {name: carry_in, label: carrying in, subtask: carry_in, from: in, to: S12, machines: [CV1]}
    - {name: load, label: loading the lathe, subtask: transfer, from: S12, to: S32, machines: [CV1, R1, MC1]}
    - {name: turn, label: turning, subtask: process, at: S32, machines: [MC1], params: {program: 11}}
    - name: hand_over
      label: handing over to the milling center
      subtask: handover
      from: S32
      to: S52
      machines: [R1, R2, MC1, MC2]
      roles: {giver: R1, taker: R2}
      params: {giver_at: H1, taker_at: H2}
    - {name: rough, label: rough milling, subtask: process, at: S52, machines: [MC2], params: {program: 21}}
    - {name: finish, label: finish milling, subtask: process, at: S52, machines: [MC2], params: {program: 22}}
    - {name: unload, label: unloading, subtask: transfer, from: S52, to: S41, machines: [R2, MC2, CV2]}
    - {name: carry_out, label: carrying out, subtask: carry_out, from: S41, to: out, machines: [CV2]}
arbitration:
  R1: {rule: priority, operations: [hand_over, load]}
  R2: {rule: priority, operations: [unload, hand_over]}
