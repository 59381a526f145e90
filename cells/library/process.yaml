# A machine processes the clamped workpiece on its workplace: the physical state changes, the
# positional state does not. `program` comes from the operation's params (default 0).
name: process
label: process a workpiece
roles:
  processor: {infer: {owner: from}, label: "the machine that owns {from}"}
params:
  program: {type: integer, label: the NC program to run}
defaults: {program: 0}
places:
  processing:
    role: processor
    label: "{processor}: run program {program} at {from}"
    command: {code: process, params: {program: "{program}"}}
    interlock: ["not {processor}.vice_open", "{processor}.part_present"]
transitions:
  begin: {out: [processing]}
  end: {in: [processing]}
