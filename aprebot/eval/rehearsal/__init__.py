"""Without the simulator: the scripted point-robot rehearsal and the demo command."""
