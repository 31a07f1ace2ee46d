# A ball is thrown at the robot from any direction, at 3-8 m/s, arriving at body height.
name: thrown_ball_any
description: ball thrown from any direction, 3-8 m/s horizontal, aimed at 0.2-0.45 m
duration_s: 6.0
obstacles:
  - kind: ball
    direction_deg: {uniform: [-180, 180]}
    distance_m: {uniform: [4.0, 7.0]}
    start_s: {uniform: [1.0, 2.0]}
    aim_offset_m: {uniform: [-0.2, 0.2]}
    speed_m_s: {uniform: [3.0, 8.0]}
    launch_height_m: {uniform: [0.9, 1.6]}   # the thrower's hand
    aim_height_m: {uniform: [0.2, 0.45]}
