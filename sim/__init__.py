"""The MuJoCo world for APREBot, installed as ``aprebot_sim`` (the folder is ``sim/``): the Go2 and
its locomotion stack, simulated MID-360 LiDAR, RGB-D camera and odometry, obstacles, scenarios,
the detector's labelled renders, and the ground truth the metrics read.

It implements the runtime's robot interface (:class:`aprebot.robot.interface.Robot`) and imports
only the runtime; the runtime never imports it (a contract in ``pyproject.toml`` checks both). The
evaluation wing (:mod:`aprebot.eval.missions.trial`) loads it lazily, with a clear error when MuJoCo or
OpenGL is missing. Its config sections are in ``config/sim.yaml`` (:mod:`aprebot_sim.settings`).
"""
