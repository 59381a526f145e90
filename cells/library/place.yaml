# A robot places the workpiece it holds at a workplace: approach it and release. It may enter only
# when the workplace is empty and, at a machine with a vice, the vice is open.
name: place
label: place a workpiece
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
      - "not {at.owner}.part_present"
      - "{actor}.holding"
      - {signal: "{at.owner}.vice_open", when: {machine: "{at.owner}", can: clamp}}
  releasing: {role: actor, refine: release}
transitions:
  begin: {out: [approaching]}
  approached: {in: [approaching], out: [releasing], label: "{actor} in {at}"}
  end: {in: [releasing]}
