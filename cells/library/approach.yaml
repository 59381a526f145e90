# Command level: a robot enters a workplace from its approach position.
name: approach
label: approach a workplace
roles:
  actor: {label: the robot}
params:
  target: {type: workplace}
places:
  approaching:
    role: actor
    label: "{actor}: approach {target}"
    command: {code: approach, params: {target: "{target}"}}
    interlock: ["{actor}.at_{target.approach}"]
transitions:
  begin: {out: [approaching]}
  end: {in: [approaching]}
