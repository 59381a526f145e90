# Command level: a robot opens its gripper and leaves the workpiece.
name: release
label: release
roles:
  actor: {label: the robot}
places:
  releasing:
    role: actor
    label: "{actor}: release"
    command: {code: release}
transitions:
  begin: {out: [releasing]}
  end: {in: [releasing]}
