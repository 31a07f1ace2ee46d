# The robot's base as perception saw it at the tick (world frame W).

float64[3] p                  # position, m
float64[3] v                  # velocity, m/s
float64 yaw                   # heading, rad
