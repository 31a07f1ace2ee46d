"""Simulated sensors: the MID-360 LiDAR, the RGB-D and chase cameras, odometry, and the faults injected into them."""
