# A stick is poked at the robot's legs from any direction at 1-3 m/s; half are pulled back.
name: stick_leg
description: stick poked at leg height (0.15-0.3 m) from any direction, 1-3 m/s
duration_s: 6.0
obstacles:
  - kind: stick
    direction_deg: {uniform: [-180, 180]}
    distance_m: {uniform: [1.2, 1.8]}      # of the tip's start
    start_s: {uniform: [1.0, 2.0]}
    aim_offset_m: {uniform: [-0.15, 0.15]}
    speed_m_s: {uniform: [1.0, 3.0]}
    height_m: {uniform: [0.15, 0.3]}
    stroke_m: {uniform: [0.2, 0.4]}        # past the robot's centre
    retract: {choice: [true, false]}
