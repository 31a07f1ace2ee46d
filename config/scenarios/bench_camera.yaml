# A scene for `aprebot bench perception`'s camera figures: two people walk toward and across the
# robot inside the RGB-D camera's view and a ball is thrown from the front, so that the
# detector, ByteTrack and the depth segmentation all have work in every frame.
name: bench_camera
description: two humans and a ball in front of the robot - camera pipeline latency bench
duration_s: 12.0
obstacles:
  - kind: human
    direction_deg: {uniform: [-15, 15]}
    distance_m: {uniform: [3.5, 4.5]}
    start_s: {uniform: [0.2, 0.4]}
    aim_offset_m: {uniform: [-0.3, 0.3]}
    speed_m_s: {uniform: [0.5, 0.8]}
  - kind: ball
    direction_deg: {uniform: [-20, 20]}
    distance_m: {uniform: [5.0, 6.0]}
    start_s: {uniform: [0.5, 1.0]}
    aim_offset_m: {uniform: [0.5, 0.8]}
    speed_m_s: {uniform: [2.0, 3.0]}
    launch_height_m: {uniform: [1.0, 1.4]}
    aim_height_m: {uniform: [0.8, 1.0]}
distractors:
  - kind: human
    direction_deg: {uniform: [10, 25]}
    distance_m: {uniform: [5.0, 6.0]}
    start_s: {uniform: [0.0, 0.3]}
    miss_m: {uniform: [2.0, 3.0]}
    speed_m_s: {uniform: [0.6, 1.0]}
    side: {choice: [left, right]}
