# Command level: a robot closes its gripper on the workpiece.
name: grip
label: grip
roles:
  actor: {label: the robot}
places:
  gripping:
    role: actor
    label: "{actor}: grip"
    command: {code: grip}
transitions:
  begin: {out: [gripping]}
  end: {in: [gripping]}
