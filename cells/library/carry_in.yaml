# A conveyor brings the next workpiece from the cell entry to its workplace (a simple subtask).
name: carry_in
label: carry a workpiece in
roles:
  conveyor: {infer: {owner: to}, label: "the conveyor that owns the workplace {to}"}
places:
  carrying:
    role: conveyor
    label: "{conveyor}: carry in to {to}"
    command: {code: carry_in}
    interlock: ["not {conveyor}.part_present"]
transitions:
  begin: {out: [carrying]}
  end: {in: [carrying]}
