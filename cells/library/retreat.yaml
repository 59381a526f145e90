# Command level: a robot draws back from the workplace to its approach position.
name: retreat
label: retreat from a workplace
roles:
  actor: {label: the robot}
places:
  retreating:
    role: actor
    label: "{actor}: retreat from {at}"
    command: {code: retreat}
transitions:
  begin: {out: [retreating]}
  end: {in: [retreating]}
