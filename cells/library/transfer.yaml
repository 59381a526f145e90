# A robot transfers a workpiece from one workplace to another: pick, then place (paper Fig. 6).
#
# Roles: the carrier (a robot), the source (owner of the `from` workplace) and the target (owner of
# the `to` workplace). Who takes part in which transition is what the places of each role around
# it say: the source leaves at the end of picking; a target with a vice (one that accepts
# `clamp`) is ready at the start, takes part at the end of picking (the robot may now come in),
# and clamps at the end of placing; a target without one just keeps its workplace free until the
# end. A source with a vice opens it while the robot comes; one without holds the workpiece.
name: transfer
label: transfer a workpiece (pick + place)
roles:
  carrier: {infer: {kind: robot}, label: the robot that carries the workpiece}
  source: {infer: {owner: from}, label: "the machine holding the workpiece at {from}"}
  target: {infer: {owner: to}, label: "the machine receiving it at {to}"}
places:
  to_source: {role: carrier, refine: move, with: {target: "{from.approach}"}}
  picking: {role: carrier, refine: pick, with: {at: "{from}"}}
  to_target: {role: carrier, refine: move, with: {target: "{to.approach}"}}
  placing: {role: carrier, refine: place, with: {at: "{to}"}}
  leaving: {role: carrier, refine: retreat, with: {at: "{to}"}}
  holding:
    role: source
    when: {machine: "{source}", cannot: unclamp}
    label: "{source}: hold the workpiece at {from} for {carrier}"
  opening:
    role: source
    when: {machine: "{source}", can: unclamp}
    refine: unclamp
  waiting:
    role: target
    when: {machine: "{target}", cannot: clamp}
    label: "{target}: keep {to} free for {carrier}"
  ready:
    role: target
    when: {machine: "{target}", can: clamp}
    label: "{target}: ready to receive at {to}"
  receiving:
    role: target
    when: {machine: "{target}", can: clamp}
    label: "{target}: {carrier} places into {to}"
    interlock: ["{target}.vice_open"]
  securing:
    role: target
    when: {machine: "{target}", can: clamp}
    refine: clamp
transitions:
  begin: {out: [to_source, holding, opening, waiting, ready]}
  at_source: {in: [to_source], out: [picking], label: "{carrier} at {from.approach}"}
  picked:
    in: [picking, holding, opening, ready]
    out: [to_target, receiving]
    label: end of picking / start of placing
  at_target: {in: [to_target], out: [placing], label: "{carrier} at {to.approach}"}
  placed:
    in: [placing, receiving]
    out: [leaving, securing]
    label: end of placing / start of clamping
  end: {in: [leaving, securing, waiting]}
