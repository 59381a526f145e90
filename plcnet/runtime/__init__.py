"""Running a cell: controllers, emulated machines, recording, on one bus and one clock.

This is the top of the stack (beside the CLI): it ties design (the nets), control (the
controllers), devices (emulated firmware), fieldbus (the bus) and trace (MCAP) together.
"""
