# A robot picks a workpiece at a workplace: approach it, grip, retreat to the approach position.
# It may enter only when the workpiece is there and, at a machine with a vice, the vice is open.
name: pick
label: pick a workpiece
roles:
  actor: {label: the robot}
params:
  at: {type: workplace}
places:
  approaching:
    role: actor
    refine: approach
    with: {target: "{at}"}
    interlock:
      - "{at.owner}.part_present"
      - {signal: "{at.owner}.vice_open", when: {machine: "{at.owner}", can: unclamp}}
  gripping: {role: actor, refine: grip}
  retreating: {role: actor, refine: retreat}
transitions:
  begin: {out: [approaching]}
  approached: {in: [approaching], out: [gripping], label: "{actor} in {at}"}
  gripped: {in: [gripping], out: [retreating], label: "{actor} holds the workpiece"}
  end: {in: [retreating]}
