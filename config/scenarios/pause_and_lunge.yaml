# A person walks at the robot from any direction, stops 1.5-2.5 m short of it for 2-4 s, then
# lunges at it at about 2 m/s: a still yet close obstacle that must not be forgotten or fled forever.
name: pause_and_lunge
description: human from any direction stops 1.5-2.5 m out for 2-4 s, then lunges at 1.8-2.2 m/s
duration_s: 16.0
robot:
  yaw_deg: {uniform: [-180, 180]}   # start heading in W; placements follow it
obstacles:
  - kind: human
    direction_deg: {uniform: [-180, 180]}
    distance_m: {uniform: [4.5, 6.0]}
    start_s: {uniform: [0.5, 1.0]}
    aim_offset_m: {uniform: [-0.2, 0.2]}
    speed_m_s: {uniform: [0.8, 1.0]}
    pause_distance_m: {uniform: [1.5, 2.5]}
    pause_s: {uniform: [2.0, 4.0]}
    accelerate: true                   # the walk-on after the pause is the lunge
    speed_gain_m_s: {uniform: [1.0, 1.2]}
