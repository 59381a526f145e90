# Command level: a machine closes its vice on the workpiece (after the robot has let go).
name: clamp
label: clamp
roles:
  actor: {label: the machine with the vice}
places:
  clamping:
    role: actor
    label: "{actor}: clamp"
    command: {code: clamp}
    interlock: ["{actor}.part_present"]
transitions:
  begin: {out: [clamping]}
  end: {in: [clamping]}
