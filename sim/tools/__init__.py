"""Tools built on the simulator, apart from the world: the Go2 DDS stand-in, detector data-set generation, the locomotion bench."""
