# Two robots move a workpiece together (paper Fig. 9, synchronous parallel operation): the giver
# picks it and holds it out at its handover pose, the taker grips it there while the giver still
# holds it, the giver lets go once the taker holds, and the taker places it.
#
# Roles: giver and taker (robots; without `roles:` in the operation the first robot listed gives),
# source and target as in transfer. Params: giver_at and taker_at, the two handover poses.
name: handover
label: hand a workpiece from one robot to another
roles:
  giver: {infer: {kind: robot}, label: the robot that picks and hands over}
  taker: {infer: {kind: robot}, label: the robot that takes over and places}
  source: {infer: {owner: from}, label: "the machine holding the workpiece at {from}"}
  target: {infer: {owner: to}, label: "the machine receiving it at {to}"}
params:
  giver_at: {type: position, label: where the giver holds the workpiece out}
  taker_at: {type: position, meets: giver_at, label: where the taker's gripper meets the giver's}
places:
  g_to_source: {role: giver, refine: move, with: {target: "{from.approach}"}}
  g_picking: {role: giver, refine: pick, with: {at: "{from}"}}
  g_to_meet: {role: giver, refine: move, with: {target: "{giver_at}"}}
  g_offering: {role: giver, label: "{giver}: hold the workpiece out at {giver_at}"}
  g_steady: {role: giver, label: "{giver}: hold still while {taker} grips"}
  g_letting_go:
    role: giver
    refine: release
    interlock: ["{taker}.holding"]
  t_to_meet: {role: taker, refine: move, with: {target: "{taker_at}"}}
  t_ready: {role: taker, label: "{taker}: wait at {taker_at}"}
  t_gripping:
    role: taker
    refine: grip
    interlock: ["{giver}.holding", "{taker}.at_{taker_at}"]
  t_holding: {role: taker, label: "{taker}: hold until {giver} lets go"}
  t_to_target: {role: taker, refine: move, with: {target: "{to.approach}"}}
  t_placing: {role: taker, refine: place, with: {at: "{to}"}}
  t_leaving: {role: taker, refine: retreat, with: {at: "{to}"}}
  holding:
    role: source
    when: {machine: "{source}", cannot: unclamp}
    label: "{source}: hold the workpiece at {from} for {giver}"
  opening:
    role: source
    when: {machine: "{source}", can: unclamp}
    refine: unclamp
  waiting:
    role: target
    when: {machine: "{target}", cannot: clamp}
    label: "{target}: keep {to} free for {taker}"
  ready:
    role: target
    when: {machine: "{target}", can: clamp}
    label: "{target}: ready to receive at {to}"
  receiving:
    role: target
    when: {machine: "{target}", can: clamp}
    label: "{target}: {taker} places into {to}"
    interlock: ["{target}.vice_open"]
  securing:
    role: target
    when: {machine: "{target}", can: clamp}
    refine: clamp
transitions:
  begin: {out: [g_to_source, t_to_meet, holding, opening, waiting, ready]}
  g_at_source: {in: [g_to_source], out: [g_picking], label: "{giver} at {from.approach}"}
  picked: {in: [g_picking, holding, opening], out: [g_to_meet], label: end of picking}
  g_at_meet: {in: [g_to_meet], out: [g_offering], label: "{giver} at {giver_at}"}
  t_at_meet: {in: [t_to_meet], out: [t_ready], label: "{taker} at {taker_at}"}
  meet: {in: [g_offering, t_ready], out: [g_steady, t_gripping], label: both robots at the handover}
  taken: {in: [g_steady, t_gripping], out: [g_letting_go, t_holding], label: both robots hold the workpiece}
  released:
    in: [g_letting_go, t_holding, ready]
    out: [t_to_target, receiving]
    label: end of handover / start of placing
  t_at_target: {in: [t_to_target], out: [t_placing], label: "{taker} at {to.approach}"}
  placed: {in: [t_placing, receiving], out: [t_leaving, securing], label: end of placing}
  end: {in: [t_leaving, securing, waiting]}
