# Suites: named lists of scenarios run together. Trial i of a suite runs its scenario i mod n
# with seed base_seed + i, so every scenario gets the same number of trials.
paper:
  description: the paper's tasks (Sec. V-A) - humans, balls and sticks from every direction, incl. rear and lateral blind zones, slow steady and sudden
  scenarios: [front_human, rear_human, lateral_human, accelerating_human, thrown_ball_any,
              rear_ball, lateral_ball, stick_leg, stick_body]
quick:
  description: a small smoke suite - one of each obstacle kind, front and rear
  scenarios: [front_human, rear_human, thrown_ball_any, stick_body]
blind_zone:
  description: obstacles only from outside the forward camera's view (rear and sides)
  scenarios: [rear_human, lateral_human, rear_ball, lateral_ball]
multi:
  description: multi-obstacle scenes - two threats with a distractor, and static clutter
  scenarios: [crowd, clutter_walk]
full:
  description: everything - the paper suite plus the multi-obstacle scenes, a person who pauses, then lunges, and slow walkers
  scenarios: [front_human, rear_human, lateral_human, accelerating_human, thrown_ball_any,
              rear_ball, lateral_ball, stick_leg, stick_body, crowd, clutter_walk, pause_and_lunge,
              slow_human]
slow:
  description: slow, steady approaches - people at 0.15-0.5 m/s from any direction, some stopping short of the robot
  scenarios: [slow_human]
sticks:
  description: the paper's sticks alone - poked at leg and at body height from any direction
  scenarios: [stick_leg, stick_body]
balls:
  description: the paper's balls alone - thrown from any direction, from behind and from the side
  scenarios: [thrown_ball_any, rear_ball, lateral_ball]
