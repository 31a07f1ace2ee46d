# A person approaches from the rear right among static clutter: a wall on the left and boxes
# around. The boxes must not become tracks, and the evasion must not run into them.
name: clutter_walk
description: human from the rear right (200-250 deg) with a wall on the left and three boxes
duration_s: 14.0
obstacles:
  - kind: human
    direction_deg: {uniform: [200, 250]}
    distance_m: {uniform: [3.5, 5.0]}
    start_s: {uniform: [0.5, 1.5]}
    aim_offset_m: {uniform: [-0.3, 0.3]}
    speed_m_s: {uniform: [0.5, 1.5]}
    accelerate: {choice: [true, false], p: [0.3, 0.7]}
    speed_gain_m_s: {uniform: [0.8, 1.5]}
    accel_distance_m: {uniform: [1.5, 2.5]}
clutter:
  - kind: box                              # a wall along the robot's left
    direction_deg: 90
    distance_m: {uniform: [2.0, 2.8]}
    length_m: 6.0
    width_m: 0.15
    height_m: 1.2
    yaw_deg: 0
  - kind: box                              # front right
    direction_deg: {uniform: [-50, -20]}
    distance_m: {uniform: [1.8, 2.8]}
    length_m: {uniform: [0.4, 0.8]}
    width_m: {uniform: [0.4, 0.8]}
    height_m: {uniform: [0.4, 0.9]}
    yaw_deg: {uniform: [-45, 45]}
  - kind: box                              # ahead, in the retreat direction
    direction_deg: {uniform: [10, 40]}
    distance_m: {uniform: [2.5, 3.5]}
    length_m: {uniform: [0.4, 0.8]}
    width_m: {uniform: [0.4, 0.8]}
    height_m: {uniform: [0.4, 0.9]}
    yaw_deg: {uniform: [-45, 45]}
  - kind: box                              # rear left
    direction_deg: {uniform: [130, 160]}
    distance_m: {uniform: [1.8, 2.6]}
    length_m: {uniform: [0.4, 0.8]}
    width_m: {uniform: [0.4, 0.8]}
    height_m: {uniform: [0.4, 0.9]}
    yaw_deg: {uniform: [-45, 45]}
