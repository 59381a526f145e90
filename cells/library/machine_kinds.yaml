# The command vocabulary and status signals of each machine kind, as the emulated firmware and the
# DBC files under dbc/kinds/ define them. The design layer checks every output arc and gate of a
# library subnet against this file, and `when: {machine: ..., can: CMD}` in a subnet reads it.
#
# commands: code -> the parameters it takes and what each must be: `position` a robot position
#           of the cell, `workplace` a workplace with an approach position, `integer` a whole
#           number (its range is the DBC signal's that carries it).
# signals:  the status signals "<MACHINE>.<signal>" a controller may read as gates; `at_<position>`
#           stands for one signal per position of the cell (robots).
# rest:     the command a machine gets when it leaves a subtask, before it waits for the next
#           request (paper Fig. 10: status report, home, wait through conflicting transitions).
kinds:
  conveyor:
    commands: {carry_in: {}, carry_out: {}}
    signals: [done, part_present, running]
  robot:
    commands:
      move: {target: position}
      approach: {target: workplace}
      retreat: {}
      grip: {}
      release: {}
      home: {}
    signals: [done, holding, gripper_closed, moving, "at_<position>"]
    rest: home
  machining_center:
    commands: {clamp: {}, unclamp: {}, process: {program: integer}}
    signals: [done, vice_open, part_present, processing, processed_part]
