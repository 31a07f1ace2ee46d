# The status of every node of the behaviour tree after the tick, depth first.

string status                 # the root's: SUCCESS, FAILURE, RUNNING or INVALID
TreeNode[] nodes
