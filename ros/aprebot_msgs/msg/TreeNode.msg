# One node of the behaviour tree and its status after the tick.

uint16 depth                  # 0: the root
string name
string node_type              # its py_trees class
string status                 # SUCCESS, FAILURE, RUNNING or INVALID (not ticked)
