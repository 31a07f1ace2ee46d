"""The MuJoCo world for APREBot (the Go2, its locomotion stack, simulated MID-360 LiDAR, RGB-D
camera and odometry, obstacles, scenarios and ground-truth metrics).

The controller in ``aprebot/`` does not import it: only the mission app (``aprebot.app``,
``aprebot.bench_sim``, ``aprebot.cli_sim``) reaches it, lazily, so ``aprebot`` loads without MuJoCo.
"""
