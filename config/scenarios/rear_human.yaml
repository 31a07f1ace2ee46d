# A person walks at the robot from its rear blind zone; about 30% speed up suddenly near it.
# The forward camera (69 deg HFOV) cannot see it: the robot must reorient on the LiDAR track.
name: rear_human
description: human from the rear blind zone, 0.5-1.5 m/s, 30% accelerate suddenly
duration_s: 14.0
obstacles:
  - kind: human
    direction_deg: {uniform: [150, 210]}   # bearing of the start from the heading: 0 front, 90 left, 180 rear
    distance_m: {uniform: [3.5, 5.5]}
    start_s: {uniform: [0.5, 1.5]}
    aim_offset_m: {uniform: [-0.3, 0.3]}   # lateral miss of the path, m
    speed_m_s: {uniform: [0.5, 1.5]}
    accelerate: {choice: [true, false], p: [0.3, 0.7]}
    speed_gain_m_s: {uniform: [0.8, 1.5]}  # added speed when it accelerates
    accel_distance_m: {uniform: [1.5, 2.5]}  # how far before its aim point it speeds up
