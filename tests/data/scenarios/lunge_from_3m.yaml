# A person walks at the robot, stops 3 m short of it for 3 s, then lunges at it at 2 m/s
# (a test of a still-then-lunging obstacle).
name: lunge_from_3m
description: human stops 3 m out for 3 s, then lunges at 2 m/s
duration_s: 14.0
robot:
  yaw_deg: {uniform: [-180, 180]}
obstacles:
  - kind: human
    direction_deg: {uniform: [-180, 180]}
    distance_m: 6.0
    start_s: 0.5
    aim_offset_m: 0.0
    speed_m_s: 1.0
    pause_distance_m: 3.0
    pause_s: 3.0
    accelerate: true
    speed_gain_m_s: 1.0
