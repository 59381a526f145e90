# The conceptual net of the paper's example cell (Table 1, Fig. 5).
# Places 1-5: carrying in, loading, processing, unloading, carrying out.
# Places 6-9: resources CV1 free, R busy, MC free, CV2 free (the paper's robot place is "busy").
name: paper-table1
transitions:
  1: "1,-6"
  2: "2,-1,7,-8"
  3: "-2,3,6,-7"
  4: "-3,4,7,-9"
  5: "-4,5,-7,8"
  6: "-5,9"
marking: [6, 8, 9]
