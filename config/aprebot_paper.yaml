# APREBot as the paper describes it (Sec. IV, Table I's "APREBot" row), without this project's
# additions: the retreat is radial (straight away from the obstacle), only LiDAR tracks can
# become targets (no camera-only targets), the reorientation has no turn-direction latch near
# ±π, a still obstacle is retreated from like any other (no stand-off), and the reflex is the
# learned policy (the paper's is learned, adapted from REBot). Everything else is the defaults.
#   aprebot eval --suite paper --trials 50 --config config/aprebot_paper.yaml
# `aprebot paper` runs it as the row `aprebot_paper`, beside `aprebot` (this project's defaults).
retreat:
  direction: radial
  standoff_m: 0.0
  standoff_hysteresis_m: 0.0
fusion:
  camera_only: false
reorient:
  turn_latch_rad: 0.0
reflex:
  policy: learned
