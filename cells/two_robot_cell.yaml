# A cell with two robots. Conveyor CV1 carries raw parts in to S12; robot R1 loads them into the
# machining center MC (S32); MC processes them; then R1 takes the part out of MC and hands it over
# to robot R2 in mid-air (both robots hold it at once: the paper's Fig. 9, synchronous parallel
# operation); R2 puts it on the outgoing conveyor CV2 (S41), which carries it out.
# R1 is shared by loading and the handover: the handover goes first, so MC is emptied sooner.
name: two_robot_cell
label: two robots with a handover, one machining center, two conveyors
system: {node: 1, scan_ms: 10, heartbeat_ms: 100}
machines:
  CV1:
    kind: conveyor
    node: 2
    label: carries raw workpieces in
    timings: {carry_s: 1.2}
  R1:
    kind: robot
    node: 3
    home: S11
    label: loads MC and gives the machined part to R2
    timings: {move_s: 0.5, approach_s: 0.2, retreat_s: 0.2, grip_s: 0.1, release_s: 0.1}
  R2:
    kind: robot
    node: 4
    home: S51
    label: takes the part from R1 and puts it on CV2
    # R2's resource place is marked while it works, like the paper's robot.
    resource: busy
    timings: {move_s: 0.6, approach_s: 0.2, retreat_s: 0.2, grip_s: 0.15, release_s: 0.1}
  MC:
    kind: machining_center
    node: 5
    timings: {clamp_s: 0.3, unclamp_s: 0.3, process_s: 3.0}
  CV2:
    kind: conveyor
    node: 6
    label: carries machined workpieces out
    timings: {carry_s: 1.2}
positions:
  S11: R1 waiting in front of CV1 (R1's home)
  S31: R1 in front of MC
  H1: R1 holding the part out at the handover point
  # The two grippers meet at H1/H2: R2 can grip there a part R1 holds out (and R1 let it go).
  H2: {label: 'R2 facing H1, its gripper around the part R1 holds out', meets: H1}
  S42: R2 in front of CV2
  S51: R2 waiting beside CV2 (R2's home)
workplaces:
  S12: {machine: CV1, approach: S11, label: take-up position on CV1}
  S32: {machine: MC, approach: S31, label: the vice of MC}
  S41: {machine: CV2, approach: S42, label: put-down position on CV2}
task:
  entry: in
  exit: out
  operations:
    - {name: carry_in, label: carrying in, subtask: carry_in, from: in, to: S12, machines: [CV1]}
    - {name: load, label: loading, subtask: transfer, from: S12, to: S32, machines: [CV1, R1, MC]}
    - name: process
      label: processing
      subtask: process
      at: S32
      machines: [MC]
      params: {program: 7}
    - name: hand_over
      label: handing over
      subtask: handover
      from: S32
      to: S41
      machines: [R1, R2, MC, CV2]
      roles: {giver: R1, taker: R2}
      params: {giver_at: H1, taker_at: H2}
    - {name: carry_out, label: carrying out, subtask: carry_out, from: S41, to: out, machines: [CV2]}
arbitration:
  R1: {rule: priority, operations: [hand_over, load]}
