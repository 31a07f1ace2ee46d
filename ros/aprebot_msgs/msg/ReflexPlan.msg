# The planning reflex's view of one tick: its mode, the motion it chose and the candidates'
# predicted clearances (m). Absent values: "" for a string, -1 for an index, NaN for a float.

string mode                   # clear, walk, wait, commit, none, skill running, skill asked
string choice                 # the motion chosen
int32 commit                  # the chosen motion's index
float64 clear_m               # the chosen motion's predicted clearance, m
float64 carry_on_m            # the clearance of carrying on as now, m
int32 entry_bin               # the motion table's entry bin
float64 latest_start_s        # wait: the latest start that still clears, s from now
string[] candidate_names      # the best candidates, best first
float64[] candidate_clear_m   # their clearances, m
