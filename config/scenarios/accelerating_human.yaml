# A person strolls toward the robot from any direction and breaks into a run 2-3 m before it:
# the sudden acceleration the paper contrasts with slow, steady approaches.
name: accelerating_human
description: human from any direction, 0.5-1.0 m/s then suddenly +1.0-2.0 m/s, 2-3 m out
duration_s: 12.0
robot:
  yaw_deg: {uniform: [-180, 180]}   # start heading in W; placements follow it
obstacles:
  - kind: human
    direction_deg: {uniform: [-180, 180]}
    distance_m: {uniform: [4.0, 5.5]}
    start_s: {uniform: [0.5, 1.0]}
    aim_offset_m: {uniform: [-0.2, 0.2]}
    speed_m_s: {uniform: [0.5, 1.0]}
    accelerate: true
    speed_gain_m_s: {uniform: [1.0, 2.0]}
    accel_distance_m: {uniform: [2.0, 3.0]}
