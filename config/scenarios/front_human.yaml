# A person walks steadily at the robot from in front, inside the camera's field of view.
name: front_human
description: human from the front (camera view), steady 0.5-1.5 m/s
duration_s: 14.0
obstacles:
  - kind: human
    direction_deg: {uniform: [-30, 30]}
    distance_m: {uniform: [3.5, 5.5]}
    start_s: {uniform: [0.5, 1.5]}
    aim_offset_m: {uniform: [-0.3, 0.3]}
    speed_m_s: {uniform: [0.5, 1.5]}
