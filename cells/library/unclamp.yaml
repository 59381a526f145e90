# Command level: a machine opens its vice so that a robot can take the workpiece out.
name: unclamp
label: unclamp
roles:
  actor: {label: the machine with the vice}
places:
  unclamping:
    role: actor
    label: "{actor}: unclamp"
    command: {code: unclamp}
transitions:
  begin: {out: [unclamping]}
  end: {in: [unclamping]}
