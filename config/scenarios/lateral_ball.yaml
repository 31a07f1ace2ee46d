# A ball is thrown at the robot from its left or right side, outside the camera's view.
name: lateral_ball
description: ball thrown from the left or right blind zone (60-120 deg), 3-8 m/s
duration_s: 6.0
obstacles:
  - kind: ball
    direction_deg: {choice: [{uniform: [60, 120]}, {uniform: [-120, -60]}]}
    distance_m: {uniform: [4.0, 6.0]}
    start_s: {uniform: [1.0, 2.0]}
    aim_offset_m: {uniform: [-0.2, 0.2]}
    speed_m_s: {uniform: [3.0, 8.0]}
    launch_height_m: {uniform: [0.9, 1.6]}
    aim_height_m: {uniform: [0.2, 0.45]}
