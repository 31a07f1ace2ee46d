# Two threats and a distractor: a person walks at the robot from behind while, later, a ball
# is thrown from the front half; another person walks past at 2-3.5 m and must not steal focus.
name: crowd
description: rear human + later front ball, with a passer-by at >= 2 m as distractor
duration_s: 12.0
obstacles:
  - kind: human
    direction_deg: {uniform: [120, 240]}
    distance_m: {uniform: [4.0, 5.5]}
    start_s: {uniform: [0.5, 1.0]}
    aim_offset_m: {uniform: [-0.3, 0.3]}
    speed_m_s: {uniform: [0.8, 1.5]}
    accelerate: {choice: [true, false], p: [0.3, 0.7]}
    speed_gain_m_s: {uniform: [0.8, 1.5]}
    accel_distance_m: {uniform: [1.5, 2.5]}
  - kind: ball
    direction_deg: {uniform: [-60, 60]}
    distance_m: {uniform: [4.0, 6.0]}
    start_s: {uniform: [3.0, 5.0]}
    aim_offset_m: {uniform: [-0.2, 0.2]}
    speed_m_s: {uniform: [3.0, 6.0]}
    launch_height_m: {uniform: [0.9, 1.5]}
    aim_height_m: {uniform: [0.2, 0.4]}
distractors:
  - kind: human
    direction_deg: {uniform: [-180, 180]}
    distance_m: {uniform: [5.0, 7.0]}
    start_s: {uniform: [0.0, 1.0]}
    miss_m: {uniform: [2.0, 3.5]}
    side: {choice: [left, right]}
    speed_m_s: {uniform: [0.8, 1.4]}
