"""The MuJoCo world for APREBot (the Go2, its locomotion stack, simulated MID-360 LiDAR, RGB-D
camera and odometry, obstacles, scenarios and ground-truth metrics).

Empty until the simulated-world issue lands; the controller in ``aprebot/`` never imports it.
"""
