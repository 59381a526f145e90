# Command level: a robot turns to a position (its status reports `at_<position>` when there).
name: move
label: move to a position
roles:
  actor: {label: the robot}
params:
  target: {type: position}
places:
  moving:
    role: actor
    label: "{actor}: move to {target}"
    command: {code: move, params: {target: "{target}"}}
transitions:
  begin: {out: [moving]}
  end: {in: [moving]}
