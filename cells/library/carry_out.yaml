# A conveyor carries the workpiece on its workplace out of the cell (a simple subtask).
name: carry_out
label: carry a workpiece out
roles:
  conveyor: {infer: {owner: from}, label: "the conveyor that owns the workplace {from}"}
places:
  carrying:
    role: conveyor
    label: "{conveyor}: carry out from {from}"
    command: {code: carry_out}
    interlock: ["{conveyor}.part_present"]
transitions:
  begin: {out: [carrying]}
  end: {in: [carrying]}
