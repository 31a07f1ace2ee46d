# An indoor scene for `aprebot bench perception`: four walls 4-6 m around the robot, a few
# boxes and one person walking past from the rear, so that most MID-360 rays return (the open
# field returns ~3k of 20k: the rest go to the sky). The walls are 8 m high, a hall, so that
# the steep rays return too.
name: bench_room
description: indoor room (walls at 4-6 m, boxes), one human passing from the rear - LiDAR latency bench
duration_s: 10.0
obstacles:
  - kind: human
    direction_deg: {uniform: [160, 200]}
    distance_m: {uniform: [3.0, 3.5]}
    start_s: {uniform: [0.5, 1.0]}
    aim_offset_m: {uniform: [0.8, 1.2]}    # passes ~1 m to its left of the robot
    speed_m_s: {uniform: [0.8, 1.2]}
clutter:
  - kind: box                              # front wall
    direction_deg: 0
    distance_m: 5.0
    length_m: 12.4
    width_m: 0.2
    height_m: 8.0
    yaw_deg: 90
  - kind: box                              # left wall
    direction_deg: 90
    distance_m: 4.5
    length_m: 12.4
    width_m: 0.2
    height_m: 8.0
    yaw_deg: 0
  - kind: box                              # rear wall
    direction_deg: 180
    distance_m: 6.0
    length_m: 12.4
    width_m: 0.2
    height_m: 8.0
    yaw_deg: 90
  - kind: box                              # right wall
    direction_deg: -90
    distance_m: 4.0
    length_m: 12.4
    width_m: 0.2
    height_m: 8.0
    yaw_deg: 0
  - kind: box                              # front right
    direction_deg: {uniform: [-50, -30]}
    distance_m: {uniform: [2.0, 2.5]}
    length_m: 0.6
    width_m: 0.6
    height_m: 0.8
    yaw_deg: {uniform: [-30, 30]}
  - kind: box                              # front left
    direction_deg: {uniform: [25, 45]}
    distance_m: {uniform: [2.8, 3.2]}
    length_m: 0.5
    width_m: 0.8
    height_m: 0.6
    yaw_deg: {uniform: [-30, 30]}
  - kind: box                              # left, behind
    direction_deg: {uniform: [100, 120]}
    distance_m: {uniform: [2.4, 2.8]}
    length_m: 0.6
    width_m: 0.4
    height_m: 1.0
    yaw_deg: {uniform: [-30, 30]}
  - kind: box                              # a cabinet at the rear right
    direction_deg: {uniform: [-130, -110]}
    distance_m: {uniform: [2.8, 3.2]}
    length_m: 1.2
    width_m: 0.5
    height_m: 1.8
    yaw_deg: {uniform: [-20, 20]}
