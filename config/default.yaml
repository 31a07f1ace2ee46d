# APREBot controller configuration: every parameter the controller reads, with its unit.
#
# This file is loaded and validated at start: every key must be present here, and an
# unknown key, a wrong type or an out-of-range value is refused with FILE:LINE:COL.
# Do not edit it to tune a run; override instead, later layers winning:
#   aprebot ... --config mine.yaml          # a partial file with only the keys you change
#   aprebot ... --set threat.alpha=0.4      # one key, the value read as YAML
# Each line reads `key: value  # [unit] description`; [-] means dimensionless.
# Generated from the schema: `python -m aprebot.config` rewrites it.

# threat level of a track, Eq. 1 with closing speed c = max(0, -v_rel·d) (docs/design.md §2)
threat:
  alpha: 0.5                             # [-] weight of the closing-speed term against the proximity prior
  gamma: 2.0                             # [-] exponent of the proximity prior
  r_safe_m: 1.0                          # [m] proximity radius of the prior
  epsilon_m: 0.05                        # [m] regulariser of the distance in Eq. 1
  ttc_epsilon_m_s: 0.001                 # [m/s] regulariser of the closing speed in TTC = d/(c+eps)

# β = g(T): blend of navigation and reflex commands, a = (1-β)·a_nav + β·a_reflex
beta:
  schedule: smoothstep                   # [-] shape of g between the thresholds
  threat_low: 0.25                       # [-] threat at which β starts to rise from 0 (tuned in the simulator: see docs/decision.md)
  threat_high: 0.6                       # [-] threat at which β reaches 1

# target selection and switching hysteresis
target:
  engage_threat: 0.05                    # [-] lowest LiDAR threat for a track to become the target
  release_threat: 0.03                   # [-] the target is released when its threat falls below this
  switch_ticks: 3                        # [ticks] ticks a challenger must hold a higher threat before the target switches
  switch_margin: 0.1                     # [-] relative margin the challenger's threat must exceed the target's by

# active reorientation and camera tracking, ψ̇ = sat(k_ψ·[T^L_max − T^C]₊·wrap(φ − ψ))
reorient:
  k_psi: 6.0                             # [rad/s per rad] yaw-rate gain per unit threat gap
  max_yaw_rate_rad_s: 2.0                # [rad/s] yaw-rate saturation
  track_gain_1_s: 1.5                    # [1/s] gain keeping the target centred while the camera has it
  track_deadband_rad: 0.05               # [rad] bearing error under which tracking does not turn
  heading_gain_1_s: 2.0                  # [1/s] constant heading gain used when reorientation ignores threat (w/o threat ablation)
  turn_latch_rad: 0.3                    # [rad] turn-direction latch near ±π: while |wrap(φ − ψ)| > π − this, a turn keeps the direction it took (0 turns off the latch)

# navigation-based retreat at speed k_r_min + (k_r_max − k_r_min)·g(T): radially, v ∝ (p_R − p_O)/‖·‖ (the paper's), or escaping the obstacle's path clear of static obstacles; a still obstacle only to a stand-off
retreat:
  threat_on: 0.15                        # [-] fused threat at which retreat engages
  threat_off: 0.1                        # [-] fused threat under which an engaged retreat stops
  k_r_min_m_s: 0.3                       # [m/s] retreat speed at β = 0
  k_r_max_m_s: 1.0                       # [m/s] retreat speed at β = 1
  max_speed_m_s: 1.0                     # [m/s] retreat speed limit
  direction: escape                      # [-] radial: straight away from the obstacle (the paper's); escape: out of the obstacle's path to the side needing the least motion, blended with away as it slows, clear of static obstacles (aprebot/decision/escape.py)
  standoff_m: 1.5                        # [m] a still obstacle is backed off from only to this horizontal distance (robot to obstacle reference point), then the robot holds still (with the default Eq. 1 and β band a still obstacle at 1.5 m has T ≈ 0.21 < beta.threat_low, so the reflex is idle there too)
  standoff_hysteresis_m: 0.15            # [m] a robot holding at the stand-off retreats again only when the still obstacle comes this much nearer than standoff_m
  still_speed_m_s: 0.15                  # [m/s] an obstacle slower than this (planar, W) is still: stand-off, and escaped straight away from
  moving_speed_m_s: 0.3                  # [m/s] an obstacle faster than this is escaped from sideways only; in between, the side step is blended with away (smoothstep). 0.3, not 0.6: a person walking steadily at 0.2-0.3 m/s was otherwise walked away from along their own path until the trial ended
  horizon_s: 1.0                         # [s] an escape direction is checked for static obstacles over horizon_s × the retreat speed
  clearance_m: 0.15                      # [m] kept between the robot's footprint and a static occupied cell
  candidate_step_rad: 0.2618             # [rad] spacing of the escape directions tried around the preferred one (15°)
  max_deviation_rad: 1.5708              # [rad] farthest an escape direction turns from the preferred one (90°), on each side of the obstacle's path

# reflex evasion: the policy and its trigger
reflex:
  policy: planned                        # [-] reflex policy name (checked against the reflex registry): planned (model-predictive choice among the measured motions), analytic_sidestep, learned (the chooser distilled from planned), fixed_SKILL
  trigger_beta: 0.3                      # [-] β at which the reflex counts as triggered (behaviour 'reflex')
  max_speed_m_s: 1.0                     # [m/s] reflex speed limit (the walking policy sidesteps at about 1 m/s)
  away_fraction: 0.3                     # [-] share of the reflex step directed away from the obstacle rather than sideways
  static_speed_m_s: 0.1                  # [m/s] an obstacle moving slower than this relative to the robot is stepped straight away from (its path has no direction)
  learned_model: builtin                 # [-] ONNX policy of the 'learned' reflex ('builtin': aprebot/models/reflex.onnx, made by `aprebot train reflex`; relative paths are from the working directory); a missing or unusable file is logged once and the learned reflex walks the analytic sidestep, asking for no skill
  motion_table: builtin                  # [-] measured body trajectories the 'planned' reflex predicts clearances with ('builtin': aprebot/models/motions.npz, made by `aprebot train motions`); a missing or unusable file is logged once and the planned reflex walks the analytic sidestep
  plan_margin_m: 0.08                    # [m] clearance a planned motion must keep from the target's predicted path (its surface to the body's box)
  plan_commit_lead_s: 0.04               # [s] the planner waits while some motion still clears by the margin when started this much later; it commits once none would
  plan_tie_m: 0.05                       # [m] motions whose clearances lie within this of the best tie: the least energy among them is chosen
  plan_horizon_s: 1.6                    # [s] how far ahead the planner predicts (at most; it stops past the target's time to contact)
  plan_max_start_s: 0.3                  # [s] latest start from now the planner considers
  plan_max_fall_share: 0.25              # [-] a motion that fell in more than this share of its measurements from the robot's entry state is not a candidate
  plan_poke_reach_m: 0.5                 # [m] a stick's predicted tip stops this far past its closest approach to the robot (it is held by someone: a poke has a reach)
  plan_bounce_restitution: 0.6           # [-] restitution of a ball's predicted floor bounce
  plan_velocity_sigma_m_s: 0.5           # [m/s] a motion's robust clearance is its clearance less how far the paths predicted from the target's velocity ± this (along its horizontal direction, across it, and for a ball vertically) stray from the perceived path; the planner waits only while a later start clears robustly, and of the motions that clear takes the one that clears most robustly (a young ball track's velocity is ~0.5 m/s off; 0: the perceived velocity alone)
  horizon_s: 0.8                         # [s] a fast engagement: while the target's time to contact is below this (or a skill owns the legs), reorientation and tracking turns yield to the reflex (YieldToReflex; a 2 rad/s turn under a committed skill turns a dodge into a fall)

# the fixed time-to-contact rule of the 'w/o threat' ablation
ttc_rule:
  engage_ttc_s: 5.0                      # [s] TTC under which a track becomes the target
  retreat_ttc_s: 3.0                     # [s] TTC under which the robot retreats
  retreat_off_ttc_s: 4.0                 # [s] TTC over which an engaged retreat stops
  reflex_ttc_s: 1.0                      # [s] TTC under which the reflex takes over (β = 1)
  retreat_speed_m_s: 0.5                 # [m/s] fixed retreat speed

# sanity limits on perception inputs; bad tracks are dropped and logged
inputs:
  max_track_speed_m_s: 30.0              # [m/s] tracks faster than this are treated as corrupt
  max_track_range_m: 50.0                # [m] tracks farther than this are ignored

# the Go2 bridge (aprebot[go2]): DDS network, sensor topics, control loop and safety limits
go2:
  interface: eth0                        # [-] network interface the robot's DDS traffic is on (the Go2's Ethernet; 'lo' for the loopback stand-in)
  domain_id: 0                           # [-] DDS domain id (the Go2 uses 0)
  mode: sport                            # [-] 'sport': velocity commands through Unitree's sport-mode API (SportClient.Move; no skills); 'lowlevel': this project's walking policy and the skills on rt/lowcmd (joint targets), fed by rt/lowstate
  dry_run: false                         # [-] run the whole stack on the robot's sensors and log the commands it would send, sending none (no SportClient call at all)
  lidar_topic: /livox/lidar              # [-] sensor_msgs/PointCloud2 of the Livox ROS 2 driver
  color_topic: /camera/camera/color/image_raw  # [-] sensor_msgs/Image, RealSense colour
  depth_topic: /camera/camera/aligned_depth_to_color/image_raw  # [-] sensor_msgs/Image, RealSense depth aligned to colour (16UC1 mm or 32FC1 m)
  camera_info_topic: /camera/camera/color/camera_info  # [-] sensor_msgs/CameraInfo of the colour image (intrinsics, distortion)
  odometry_topic: /Odometry              # [-] nav_msgs/Odometry of the LIO node (FAST-LIO names it /Odometry); when it is silent the sport-mode state rt/sportmodestate is used
  odometry_source: auto                  # [-] one odometry frame per run: 'auto' takes the LIO topic when it is fresh within odometry_start_window_s of the start, else the sport-mode state, and switches only when that one goes stale while the robot stands still (logged odometry_source_switched; the new source is mapped into the run's frame); 'lio' or 'sport': that one only (stale: the robot stands)
  odometry_start_window_s: 2.0           # [s] odometry_source auto: how long after the start a fresh LIO pose is waited for before the sport-mode state is chosen (a LIO node publishes at 10 Hz or faster)
  estop_topic: /aprebot/estop            # [-] std_msgs/Bool: true engages the e-stop (false does not release it: release is explicit)
  control_rate_hz: 50.0                  # [Hz] the control thread re-sends the command at this rate
  sensor_stale_s: 0.5                    # [s] a sensor stream silent for longer is stale (health; a pose older than this moves nothing: the robot stands)
  geofence_radius_m: 3.0                 # [m] geofence: a circle of this radius around the start position (odometry frame); used when geofence_polygon_xy_m is empty
  geofence_polygon_xy_m: []              # [m] geofence: polygon vertices x0, y0, x1, y1, ... in the odometry frame (at least 3 vertices, a simple polygon; the start must lie inside); empty: the circle
  geofence_lookahead_s: 0.5              # [s] geofence: the outward speed is limited to (distance to the fence) / this, so the robot slows before the fence
  walk_kp_nm_rad: 20.0                   # [N·m/rad] low level: joint stiffness under the walking policy and the stand-up ramp (the simulator's servo gain, the policy's training value)
  walk_kd_nms_rad: 0.5                   # [N·m·s/rad] low level: joint damping under the walking policy and the stand-up ramp (the simulator's value)
  damping_kd_nms_rad: 2.0                # [N·m·s/rad] low level: joint damping (kp 0) on the e-stop or a stale rt/lowstate: the robot sinks down slowly
  lowcmd_rate_hz: 200.0                  # [Hz] low level: rt/lowcmd is re-sent at this rate (the policy runs at 50 Hz on rt/lowstate; its new targets go out at once)
  lowstate_stale_s: 0.1                  # [s] low level: no rt/lowstate for longer → damping (no position target without a fresh measurement)
  stand_ramp_s: 1.5                      # [s] low level: the stand-up ramp from the measured joint angles to the stand pose before the policy starts (once odometry and the geofence exist, and after damping)
  motor_temp_limit_c: 75.0               # [°C] low level: a leg motor hotter than this (rt/lowstate motor_state temperature) refuses skills, logged: Go2 motors idle at 30-50 °C, and 75 °C keeps a margin below the 90-100 °C where brushless windings and magnets start to suffer
  release_sport_mode: false              # [-] low level, live: when Unitree's sport mode is active (it writes rt/lowcmd too) lay the robot down (StandDown) and release it (MotionSwitcher ReleaseMode) before starting; false: refuse to start while it is active
  clock: offset                          # [-] sensor stamps to the host clock: 'offset' estimates each stream's offset from the arrival times; 'host' takes the stamps as host time (the drivers' host-time option, PTP/chrony-synchronised)

# structured decision log (structlog)
logging:
  level: warning                         # [-] lowest level written to the decision log
  json: false                            # [-] JSON lines instead of key=value text

# Raycast baseline (Pantic et al., ICRA 2023): every LiDAR ray's hit a Riemannian Motion Policy repulsor and damper, combined by RMP algebra into a planar velocity (aprebot/methods/raycast.py)
raycast:
  max_speed_m_s: 1.0                     # [m/s] planar speed limit of the command (the walking policy's)
  radius_m: 2.4                          # [m] r: a ray's metric weight (1 - d/r)^2 falls to zero at this distance from the base; farther hits are ignored (their published value)
  eta_rep: 88.0                          # [m/s²] repulsor gain: alpha_rep = eta_rep·exp(-d/nu_rep) away from the hit (their published value)
  nu_rep_m: 1.2                          # [m] repulsor length scale nu_rep (their published value)
  eta_damp: 140.0                        # [1/m] damper gain: alpha_damp = eta_damp/(d/nu_damp + epsilon_damp), times the squared speed toward the hit (their published value)
  nu_damp_m: 1.2                         # [m] damper length scale nu_damp (their published value)
  epsilon_damp: 0.1                      # [-] damper offset epsilon_damp: bounds alpha_damp at d = 0 (their published value)
  c_softmax: 0.2                         # [m/s²] softnorm constant c of the metric's direction s = f/(|f| + c·log(1 + exp(-2c|f|))) (their published 'softmax' value)
  rays: 360                              # [-] azimuth bins around the robot: the nearest hit in each bin is one ray, and each ray's metric is divided by this count (as their ray-casting policy divides by its ray count)
  rest_metric: 0.001                     # [-] metric weight of the return-to-rest policy (there is no goal), on the scale of the summed ray metrics: 0.001 is the sum below which their policy returns no command
  rest_time_s: 0.5                       # [s] the return-to-rest policy's acceleration is -v_cmd / this: with no hit in range the command decays to zero with this time constant
  evade_speed_m_s: 0.05                  # [m/s] a tick whose command is at least this fast is an evading tick ('retreat'; the first is the trigger t_trig)

# FAPP baseline (Lu et al., T-RO): DBSCAN + constant-velocity Kalman tracking on LiDAR only, a fixed TTC trigger and an evasive velocity away from the predicted collision (aprebot/methods/fapp.py)
fapp:
  max_speed_m_s: 1.0                     # [m/s] planar speed limit of the evasive command
  roi_xy_m: 8.0                          # [m] edge of the square region of interest around the robot, in the body frame (FAPP: 8 × 8 m)
  roi_height_m: 2.2                      # [m] height of the region of interest above the ground (FAPP: 2.2 m)
  voxel_m: 0.05                          # [m] voxel edge of the clustering grid (FAPP: 5 cm)
  dbscan_eps_m: 0.25                     # [m] DBSCAN neighbourhood radius: twice the MID-360's mean point spacing at the ROI's 4 m half-edge (10k points a frame over 360° × 59° is ~1.5°, ~0.1 m at 4 m), so a frame's sparse patch of a person or ball is one cluster, yet under the gap to a wall a step away
  dbscan_min_samples: 3                  # [points] DBSCAN core-point neighbour count, itself included (a 0.11 m ball returns ~4 points a frame at 4 m)
  max_cluster_size_m: 2.0                # [m] clusters wider than this (walls, furniture rows) are structure, not obstacles: dropped
  gate_m: 0.8                            # [m] greedy nearest-neighbour association: largest 3-D distance from a track's prediction to a cluster centroid (FAPP: 0.8 m)
  delete_after_frames: 20                # [frames] a track is deleted this many LiDAR frames after its last update (FAPP: 20; frames that never came count at lidar.rate_hz)
  process_noise: 0.1                     # [m², m²/s²] Q = this × I (state [p, v] in W) per LiDAR frame period, scaled by the elapsed time over that period (FAPP: 0.1 I)
  meas_noise_pos_m2: 0.09                # [m²] R of the measured centroid position (FAPP: 0.09)
  meas_noise_vel_m2_s2: 0.4              # [m²/s²] R of the measured velocity, the centroid's finite difference between a track's last two detections (FAPP: 0.4)
  init_vel_sigma_m_s: 2.0                # [m/s] velocity σ of a new track (born at rest)
  min_updates: 3                         # [detections] a track takes part in the trigger once it has this many detections (its first velocity is one finite difference)
  dynamic_speed_m_s: 0.3                 # [m/s] a track is dynamic above this horizontal speed (the slowest walker here goes 0.5 m/s)
  trigger_ttc_s: 1.0                     # [s] fixed trigger: evade when the constant-velocity closest approach (centre to centre, as the paper's TTC) comes within this time; 1 s is what a 1 m/s sidestep needs to clear R_s ≈ 0.6-0.75 m after the walking policy's ~0.3 s ramp (and ttc_rule.reflex_ttc_s). Contact comes R_s/speed earlier, so the fixed rule is late for slow walkers: the weakness the paper names
  trigger_margin_m: 0.15                 # [m] ... and its miss distance is under robot.radius_m + the track's radius + this
  hold_s: 0.3                            # [s] the evasion goes on this long after the trigger condition last held (a few LiDAR frames of velocity jitter do not stop it mid-step)
  head_on_miss_m: 0.05                   # [m] a predicted miss under this is head-on: the robot steps to its own left, else it steps to the side of the obstacle's path it is already on

# Omni baseline: a re-implementation of Omni-Perception (CoRL 2025) under a CPU budget - a PPO policy on the raw point cloud through PD-RiskNet (aprebot/methods/omni.py, trained by `aprebot train omni`)
omni:
  model: builtin                         # [-] ONNX policy ('builtin': aprebot/models/omni.onnx, made by `aprebot train omni`; relative paths are from the working directory)
  max_speed_m_s: 1.0                     # [m/s] planar speed limit of the command (the action's scale in training: keep it at the trained value)
  evade_speed_m_s: 0.2                   # [m/s] a tick whose command is faster than this counts as evading (the trigger of TNL)

# 2-D object detector on the RGB image: a YOLO v8/v11-layout ONNX model run by onnxruntime
detector:
  model: builtin                         # [-] path of the ONNX model ('builtin': the project's own detector, trained on the simulator by `aprebot train detector`; relative paths are from the working directory)
  class_map: ['human:human', 'ball:ball', 'stick:stick', 'person:human', 'sports ball:ball']  # [-] 'model class:label' pairs (class names from the model's metadata, or its class index); detections of classes not listed are dropped
  score_min: 0.1                         # [-] boxes scoring lower are dropped before NMS (ByteTrack's low-score stage uses the boxes down to this)
  nms_iou: 0.6                           # [-] non-maximum suppression: a box overlapping a higher-scoring one of its class by more than this IoU is dropped
  max_detections: 50                     # [boxes] at most this many boxes per image (highest scores first)
  threads: 1                             # [threads] onnxruntime intra-op threads

# ByteTrack on the detector's boxes: two-stage association (high- then low-score boxes), a Kalman filter on (cx, cy, aspect, height), a buffer keeping lost tracks
camera_tracking:
  high_score: 0.5                        # [-] boxes at or above this score take part in the first association
  low_score: 0.1                         # [-] boxes between this and high_score are matched only in the second stage
  new_track_score: 0.6                   # [-] an unmatched box must score this to start a track
  match_iou: 0.2                         # [-] first stage: a pair needs at least this IoU (ByteTrack's match_thresh 0.8 is a cost, 1 − IoU)
  low_match_iou: 0.5                     # [-] second stage: a pair needs at least this IoU
  unconfirmed_match_iou: 0.3             # [-] a track seen once needs at least this IoU to be confirmed
  buffer_s: 1.0                          # [s] a lost track is kept this long for re-association (ByteTrack's track_buffer)
  min_box_px: 4.0                        # [px] boxes narrower or lower than this are ignored
  velocity_diffusion: 2.9                # [1/s^1.5] Kalman process noise of the box velocity: its random walk per px of box height, σ of the change over 1 s (px/s per px, per √s); per frame it is this·rate^-1.5 (0.05 at 15 Hz, 0.018 at 30 Hz; ByteTrack's 1/160 per frame at 30 Hz, 1.03, suits walkers; a ball falling near the camera accelerates across the image)
  buffer_scale: 0.5                      # [-] association uses the IoU of the predicted and detected boxes each grown by this share of their width and height on each side (buffered IoU: a small fast ball moves more than its size between frames; 0: ByteTrack's plain IoU)

# 3-D state of a camera track: depth BFS segmentation seeded at the box centre, back-projection, camera → world, centroid, effective radius; velocity by a ballistic fit (a ball in the air), a constant-velocity fit (a stick's tip) or smoothed differencing (a person)
camera_state:
  depth_tol_m: 0.06                      # [m] τ_depth: a pixel joins the mask when its depth differs from its neighbour's by less than this (cv2.floodFill, floating range)
  roi_grow: 0.1                          # [-] the mask may grow beyond the detector's box by this share of the box's size on each side (a tight box would cut the object, and with it its measured height)
  max_depth_span_m: 1.2                  # [m] mask pixels more than this behind the seed are dropped (a fill that leaked along a surface)
  seed_window: 0.3                       # [-] fallback seed: the valid pixel nearest the centre among the nearest-depth quarter of a central window this fraction of the box
  ground_clear_m: 0.04                   # [m] mask points lower than this above the LiDAR's ground estimate are the floor, not the object
  min_pixels: 6                          # [px] fewer mask pixels than this and the frame gives no 3-D measurement
  max_points: 3000                       # [points] the mask is subsampled to at most this many points
  surface_offset: ['human:0.785', 'ball:0.667', 'stick:0.0']  # [-] 'label:k': the centre lies k·r behind the mean of the seen surface along the line of sight (a cylinder π/4, a sphere 2/3; a stick is reported at its tip, nearest the robot)
  human_reference_fraction: 0.53         # [-] a person's reference point (the pelvis, as the tracks report it) lies at this fraction of their height above the ground, measured when the top of their mask is in the image
  human_reference_height_m: 0.9          # [m] ... and at this height above the ground when their head is above the image (a person closer than ~4 m in front of the 0.35 m high camera: a 1.7 m adult's pelvis)
  radius_pad_m: 0.0                      # [m] added to the radius measured across the line of sight
  radius_gain: 0.3                       # [-] weight of a new measurement in a track's running radius (exponential smoothing; 1: each frame's own)
  velocity_window_s: 0.3                 # [s] a person's velocity: least-squares slope of the positions over this long
  ballistic_window_s: 0.5                # [s] a ball in the air: least-squares ballistic fit (gravity known) over its measurements this long back, since its last ground contact
  stick_window_s: 0.2                    # [s] a stick's tip, and a ball on the ground: constant-velocity least-squares fit over this long
  ballistic_gate_m: 0.4                  # [m] a ball measured farther than this from its ballistic fit's prediction restarts the fit (caught, deflected, another object)
  hold_s: 0.15                           # [s] the camera has a target only while its newest 3-D measurement is at most this old (two frame gaps at 15 Hz, four at 30 Hz); in between the LiDAR's state stands in
  max_gap_s: 0.35                        # [s] a camera track without a 3-D measurement for this long is dropped (it keeps its binding to a LiDAR id until then)

# which LiDAR track a camera track is: projection of the LiDAR tracks into the image, 3-D gating, Hungarian assignment; a bound camera track reports under the LiDAR track's id, the two sensors' states combined per axis of the line of sight
fusion:
  gate_m: 0.8                            # [m] a camera track and a LiDAR track farther apart than this (3-D, m) are not the same object
  box_margin: 0.25                       # [-] the LiDAR track must project inside the box grown by this fraction of its size on each side
  confirm_s: 0.13                        # [s] a pairing must hold for this long of camera frames before the camera takes over (round(confirm_s · camera.rate_hz) frames, at least 1: 2 at 15 Hz, 4 at 30 Hz)
  release_gate_m: 1.2                    # [m] a bound pair drifting farther apart than this is unbound
  camera_only: true                      # [-] report a camera track with no LiDAR partner (an object the LiDAR misses) under its own id, −(camera track id), which no LiDAR id (≥ 1) can take; its threat is T^C
  camera_only_min_s: 0.2                 # [s] a camera track needs this long of 3-D measurements before it is reported without a LiDAR partner (round(camera_only_min_s · camera.rate_hz) measurements, at least 1: 3 at 15 Hz, 6 at 30 Hz)
  per_axis: true                         # [-] a bound track's state combines the camera's and the LiDAR's per axis of the camera's line of sight, each weighted by its inverse variance (false: the camera's replaces the LiDAR's)
  camera_range_m: 0.01                   # [m] camera: σ of a 3-D measurement along the line of sight at 0 m
  camera_range_per_m2: 0.004             # [1/m] camera: ... plus this times the range squared (a stereo depth's error grows with z²: the D435's per-pixel RMS error, subpixel·z²/(f·baseline), is ~0.005·z² m at 424 px wide (f ≈ 310 px, 50 mm, 0.08 px); a mask's centre averages many pixels)
  camera_across_m: 0.005                 # [m] camera: σ of a 3-D measurement across the line of sight at 0 m
  camera_across_rad: 0.003               # [rad] camera: ... plus this times the range (about a pixel)
  lidar_range_m: 0.03                    # [m] LiDAR: σ of a track's position along the camera's line of sight
  lidar_across_m: 0.04                   # [m] LiDAR: σ of a track's position across the line of sight at 0 m (its returns sample an object sparsely across its beams)
  lidar_across_rad: 0.005                # [rad] LiDAR: ... plus this times the range
  lidar_velocity_m_s: 0.3                # [m/s] LiDAR: σ of a track's velocity per axis
  unknown_velocity_m_s: 5.0              # [m/s] σ of a camera track's velocity before it has one (a single measurement since it started or restarted)

# LiDAR omnidirectional scanning (Alg. 1): registration, filtering, DBSCAN, Hungarian association, birth/death, motion-consistency filter, constant-velocity Kalman smoothing, least-squares fits of fast movers (durations in s are turned into frames at lidar.rate_hz)
lidar_tracking:
  deskew: true                           # [-] move each point with the pose at its own timestamp (else the frame stamp's)
  pose_buffer_s: 1.0                     # [s] odometry history kept for deskew
  max_frame_age_s: 0.3                   # [s] a frame whose stamp is older than this when it arrives is dropped
  base_height_m: 0.3                     # [m] ground lies this far below the odometry base position
  ground_band_m: 0.2                     # [m] the ground is measured from points within this of where odometry puts it (the prior when fewer than ground_min_points)
  ground_min_dist_m: 1.0                 # [m] ... and more than this far from the robot horizontally (nearer returns are its own legs and the ground they shade)
  ground_min_points: 30                  # [points] fewer such points than this and the frame does not measure the ground (the last measurement, or the prior, stands)
  ground_gain: 0.5                       # [-] weight of a frame's ground measurement in the smoothed ground height (exponential smoothing; 1: each frame's own)
  ground_cut_m: 0.1                      # [m] points lower than this above the ground are ground
  roi_radius_m: 8.0                      # [m] horizontal radius of the region of interest around the robot
  roi_height_m: 7.0                      # [m] points higher than this above the ground are dropped (a ball lobbed from 7 m at 3 m/s peaks near 6 m; at 4 m such lobs went unseen for 2 s)
  self_box_min_m: [-0.38, -0.19, -0.45]  # [m] body-frame corner of the box whose points are the robot's own (Go2: 0.70 × 0.31 m, legs below)
  self_box_max_m: [0.4, 0.19, 0.2]       # [m] opposite corner of that box
  accumulate_s: 0.1                      # [s] cluster the points of the last this long (a 20 Hz frame sees part of the elevation sweep, which takes ~80 ms; 0: each frame alone)
  voxel_m: 0.08                          # [m] voxel edge of the downsampling grid (one centroid per voxel)
  max_voxels: 4000                       # [voxels] more voxels than this and the voxel edge grows 1.5× (up to 4×) until they fit: a bound on the clustering time in a room where every ray returns
  static_map: true                       # [-] drop clusters lying mostly in cells occupied for longer than static_age_s
  static_cell_m: 0.2                     # [m] cell edge of the static map
  static_age_s: 2.5                      # [s] a cell occupied this long without a gap is background (a person walking at 0.5 m/s fills a cell for ~1.4 s)
  static_gap_s: 5.0                      # [s] a cell unseen for longer than this starts its clock again (occlusion by the robot's own body sweeps across walls as it turns)
  static_cluster_fraction: 0.5           # [-] a cluster with at least this share of its points in static cells is background
  static_export_radius_m: 3.0            # [m] the static cells within this (horizontal) of the robot are passed on (Perception.static_xy: the walls and furniture an escape keeps clear of; 0: none)
  static_export_max_height_m: 0.5        # [m] ... those reaching lower than this above the ground (higher ones, a table top, the robot walks under)
  dbscan_eps_m: 0.3                      # [m] DBSCAN neighbourhood radius
  dbscan_min_samples: 3                  # [points] DBSCAN core-point neighbour count (itself included)
  min_cluster_points: 2                  # [points] smaller clusters are dropped
  max_cluster_size_m: 2.5                # [m] clusters wider than this (walls) are dropped
  radius_pad_m: 0.03                     # [m] added to half the cluster's width across the line of sight
  radius_min_m: 0.05                     # [m] smallest effective radius reported
  radius_max_m: 1.0                      # [m] largest effective radius reported
  surface_offset: 0.75                   # [r] the centre lies this many radii behind the mean of the seen surface
  elongation_ratio: 4.0                  # [-] a cluster this many times longer than wide (horizontal std) is a pole: it is reported by its end nearest the sensor
  elongated_min_length_m: 0.6            # [m] ... if it is at least this long
  smear_max_residual_m: 0.1              # [m] ... and unless its points' positions along its length, fitted against their times, leave a residual σ of at most this: the trail of a fast ball over the sliding window (0: never)
  compact_height_ratio: 2.5              # [r] a cluster at most this many radii tall is compact (a ball): its centre height is the mean of its points, or its top − r when it reaches the ground; a taller one's is its box middle
  ground_touch_voxels: 1.5               # [voxels] a box whose bottom is within ground_cut_m + this many voxel edges of the ground stands on the ground (a person, a rolling ball: not airborne)
  split_at_hand: true                    # [-] split off a person-sized track's cluster the new points that stick out beyond its radius and moved (a ball just thrown), as a cluster of their own
  split_margin_m: 0.06                   # [m] ... points farther than the person's radius + this from its centre (horizontal) stick out (a held ball's lie 0.06-0.19 m beyond it, the body's within 0.03) ...
  split_move_m: 0.12                     # [m] ... new points (none of the person's detections had them) farther than this from every older point of the sliding window moved (a held ball, a box beside the person do not) ...
  split_max_size_m: 0.6                  # [m] ... and a group of such points within dbscan_eps_m of each other, clear of the ground, is split off when it spans at most this along every axis (a ball's path over one frame) ...
  split_min_points: 2                    # [points] ... and holds at least this many points (it starts a track even with fewer than birth_min_points)
  gate_m: 1.0                            # [m] largest horizontal distance from a track's prediction to its detection ...
  gate_slack_m: 0.4                      # [m] ... and at most this ...
  gate_speed_m_s: 12.0                   # [m/s] ... plus this times the time since the track's last detection (a prediction drifts no faster: 1 m over a 20 Hz frame, 0.64 m over a 50 Hz one)
  absorb_dt_s: 0.03                      # [s] a second cluster this much earlier or later in the same frame ...
  absorb_gate_m: 0.4                     # [m] ... and this close to a matched track's prediction at its time is that track seen again (a fast ball smeared over one frame), not a new track
  birth_min_points: 3                    # [points] an unmatched cluster needs this many points to start a track (smaller ones only update tracks: a far ball returns 2-4 points)
  confirm_nis: 16.0                      # [-] a tentative track whose detection lands over this many predicted σ² from its prediction starts counting its hits again
  confirm_s: 0.15                        # [s] a new track is confirmed after consistent detections over this long (one at its start, then one per frame: 4 at 20 Hz)
  repeat_cost_m: 2.5                     # [m] added to the association cost of a cluster with no point newer than its track has had (the sliding window holds a fast ball where it was and where it is: the newer cluster wins, even one a gate away; at 0.5 a young ball track kept its old points and its next detection started another track)
  fast_speed_m_s: 2.0                    # [m/s] a track whose ballistic fit's 3-D speed less fast_sigma_margin of its standard error is at least this is a fast mover, confirmed and dynamic at once ...
  fast_sigma_margin: 2.0                 # [σ] ... (that margin: the fit must be clearly that fast, not by its noise; for a track that split off a person) ...
  fast_sigma_margin_alone: 3.0           # [σ] ... (and for any other track: it has no thrower to leave) ...
  fast_min_detections: 3                 # [detections] ... once its fit holds this many detections ...
  fast_split_detections: 2               # [detections] ... or this many when it was born beside a person-sized track and now moves away from it, clear of it (a ball leaving the thrower's hand) ...
  fast_split_min_points: 5               # [points] ... with at least this many points in its fit (two glimpses of 2 points each, which a cut at the hand may give, leave a velocity metres per second off) ...
  fast_min_span_s: 0.03                  # [s] ... spanning at least this ...
  fast_max_chi2: 2.0                     # [-] ... with a χ² per degree of freedom of at most this (a ball's fits: median 0.6, p90 1.4) ...
  fast_max_radius_m: 0.3                 # [m] ... and its radius is at most this (a ball's, with its trail over the sliding window across the line of sight)
  fast_parent_gate_m: 1.5                # [m] a new track is born beside a person-sized track whose centre is within this (horizontal) ...
  fast_parent_min_height_m: 1.0          # [m] ... that track's box being at least this tall
  fast_away_cos: 0.5                     # [-] moving away from that person: the cosine between its horizontal velocity and the direction from the person's centre is at least this
  fast_split_clearance_m: 0.45           # [m] clear of that person: at least this far from its centre (horizontal; a person's part seen alone is not)
  poke_speed_m_s: 0.8                    # [m/s] a small track (never person-sized, radius at most fast_max_radius_m, born farther than fast_parent_gate_m from every person-sized track) coming at the robot this fast, less poke_sigma_margin of its velocity's standard error, is a poke: confirmed and dynamic at once ...
  poke_sigma_margin: 2.0                 # [σ] ... (that margin: clearly that fast, not by the filter's noise) ...
  poke_min_detections: 3                 # [detections] ... once it has this many detections ...
  poke_cos: 0.8                          # [-] ... its horizontal velocity within acos of this of the direction to the robot ...
  poke_range_m: 3.0                      # [m] ... within this of the robot (horizontal; 0: no poke test)
  tentative_coast_s: 0.1                 # [s] how long an unconfirmed track survives without a detection (a far ball is hit every 30-100 ms)
  max_coast_s: 0.3                       # [s] how long a confirmed track survives without a detection
  shape_gain: 0.3                        # [-] weight of a new detection in a track's smoothed radius and in its smoothed offset from the points' centroid to the object's centre (1: no smoothing)
  motion_window_s: 0.5                   # [s] the filter looks at the detections of a track over this long (k frames)
  motion_min_s: 0.2                      # [s] ... once it has detections over at least this long (one per frame)
  motion_eps_p_m2: 0.003                 # [m²] ε_p: a track is dynamic when tr(Σ_p) of its positions exceeds this
  motion_eps_v_m_s: 0.5                  # [m/s] ε_v: ... or the spread of its speed (0.7413 × interquartile range) exceeds this
  slow_window_s: 2.5                     # [s] slow test: a track is also dynamic when its centroid moved steadily over this long (or since birth, once 3 × slow_end_s old): a walker at 0.3 m/s moves no more over motion_window_s than a box's centroid jitters
  slow_end_s: 0.25                       # [s] ... judged by the medians of its centroids over the first, middle and last this long of that span (3 × this over slow_window_s: the test never fires)
  slow_min_displacement_m: 0.2           # [m] ... which lie at least this far apart from first to last (a box's or wall's medians moved ≤ 0.07 m in clutter_walk; 0.15 m/s covers it in 1.3 s) ...
  slow_steady_share: 0.25                # [-] ... and each half of the way holds at least this share of it (a walk goes on; a centroid's jump under a partial occlusion or a merge lies in one half; a stop leaves the newest half still)
  slow_min_height_m: 1.0                 # [m] ... for a person-sized cluster: its median box height over the span is at least this (low clutter seen with few points has wandering medians; a person is ~1.5 m)
  static_release_s: 1.0                  # [s] a dynamic track becomes static again only after failing the test this long without a break
  keep_still_radius_m: 3.5               # [m] a confirmed dynamic track within this (horizontal) of the robot that stops is kept: the motion filter does not release it and the static map does not absorb it (a person who pauses before a lunge; 3 m plus what the robot may have retreated meanwhile; 0: nobody is kept)
  keep_still_min_travel_m: 0.5           # [m] ... if it has moved at least this far from where it was born (a person who walked in, not clutter that flickered)
  keep_still_max_s: 15.0                 # [s] ... for up to this long standing still
  keep_still_margin_m: 0.15              # [m] the static map's cells within a kept track's or a slow mover's (passing the slow test) radius + this of its centre do not age
  motion_points_ratio_min: 0.55          # [-] a detection with fewer than this share of the track's previous point count (a split) stays out of the motion test
  motion_points_ratio_max: 1.8           # [-] ... and one with more than this multiple of it (a merge with a neighbour)
  motion_speed_after_s: 0.15             # [s] a track's filtered speed enters the σ_v test only after detections over this long (one per frame; before, it is the Kalman start-up transient)
  relabel_jump_m: 0.2                    # [m] a centroid farther than this horizontally from the median of the window's is a jump; a few such (at most a third of the window), the rest still, are a merge or split with a neighbour: left out of Σ_p, and σ_v is not judged
  relabel_start_speed_m_s: 0.6           # [m/s] ... unless the newest is far and each of the last two steps between centroids is faster than this: a start from rest, which goes on
  accel_noise_xy_m_s2: 4.0               # [m/s²] process noise: acceleration σ horizontally
  accel_noise_z_m_s2: 0.7                # [m/s²] process noise: acceleration σ vertically, constant-velocity height model
  accel_noise_grounded_z_m_s2: 0.1       # [m/s²] ... for a track standing on the ground (a person's centre keeps its height; the box top jitters with the scan)
  accel_noise_ballistic_m_s2: 2.0        # [m/s²] ... and beside gravity in the ballistic height model
  meas_noise_xy_m: 0.05                  # [m] measurement noise σ of a cluster centre horizontally
  meas_noise_z_m: 0.08                   # [m] measurement noise σ of a cluster centre vertically
  init_vel_sigma_m_s: 3.0                # [m/s] velocity σ of a new track
  maneuver_nis: 16.0                     # [-] a squared innovation over this many predicted σ² reopens the velocity uncertainty on that axis (a throw, the start of a poke, a bounce)
  bounce_restitution: 0.6                # [-] the ballistic height model bounces off the ground with its vertical velocity reversed and scaled by this (a ball's coefficient of restitution; 0: it stops)
  ballistic_fit_ratio: 0.7               # [-] a track off the ground reports the ballistic height only while that model's running mean NIS is under this share of the constant-velocity model's
  model_fit_decay: 0.6                   # [-] λ: weight of the previous value in each height model's running mean NIS, per detection
  model_fit_nis_cap: 25.0                # [-] a squared innovation counts at most this many σ² in that running mean (one outlier does not decide the model)
  ballistic_window_s: 0.5                # [s] a compact track off the ground is fitted a ballistic path over its points of the last this long (since its last bounce)
  ballistic_burst_gap_s: 0.008           # [s] ... taking a detection's points as bursts split at gaps of this in their stamps (the scan pattern crosses a ball for a few ms every 30-100 ms)
  ballistic_max_detections: 30           # [bursts] ... at most this many bursts
  ballistic_max_size_m: 0.6              # [m] a detection whose new points span more than this (any axis) is no compact mover: it ends the fit
  ballistic_point_sigma_m: 0.045         # [m] σ of a point about its detection's mean (the scatter over a ball's seen side)
  ballistic_centroid_sigma_m: 0.02       # [m] σ of a detection's mean as a whole (which part of the surface the scan pattern hit)
  ballistic_min_span_s: 0.02             # [s] the fit stands for the track (instead of the Kalman state) once it holds 2 detections spanning this (3 after dropping inconsistent ones) ...
  ballistic_max_chi2: 2.5                # [-] ... and its χ² per degree of freedom is at most this (else its oldest detections are dropped)
  ballistic_cv_margin: 9.0               # [-] a constant-velocity fit of the same points whose χ² is lower by more than this is taken instead (no gravity: a stick's fragment, a hand)
  bounce_pos_sigma_m: 0.05               # [m] after a bounce the fit restarts from a prior at the contact: position σ ...
  bounce_vel_sigma_m_s: 0.5              # [m/s] ... and velocity σ (about (vx, vy, −e·vz))
  bounce_min_speed_m_s: 0.5              # [m/s] a bounce slower than this ends the fit (the ball rolls: the Kalman state takes over)
  pole_window_s: 0.3                     # [s] a pole's velocity is its reported end's position along its long axis fitted against time over this long
  pole_tip_sigma_m: 0.05                 # [m] σ of a pole end's position along its axis
  pole_sigma_margin: 1.5                 # [σ] a pole's speed along its axis under this many of its standard errors is reported as 0 (a held stick's end jitters along the shaft)
  pole_max_speed_m_s: 5.0                # [m/s] a pole's end that stepped along its axis since the last detection faster than this (+ 2 pole_tip_sigma_m) restarts its fit: the scan missed the tip, or found it again, and the jump is no poke (1-3 m/s)
  pole_max_turn_deg: 20.0                # [deg] detections whose axis is turned more than this from the newest one's are left out of that fit

# short-horizon prediction (Sec. IV-B): each perception frame, every LiDAR and camera track is predicted forward by latency_s with the LSTM one-step model rolled out at its step (0.05 s), or at constant velocity while its history is short; the threat, TTC and reflex see the predicted states
prediction:
  enabled: true                          # [-] predict the tracks forward (false: the tree sees the perception's own states; the paper's 'w/o Prediction' ablation, config/ablations/no_prediction.yaml)
  model: builtin                         # [-] ONNX one-step model ('builtin': aprebot/models/predictor.onnx, made by `aprebot train predictor`; relative paths are from the working directory); a missing or unusable file is logged once and every track is predicted at constant velocity
  latency_s: 0.37                        # [s] how far ahead of the tick the tree's states are predicted: perception latency + actuation latency, measured by `aprebot eval-predictor --latency`. Perception: 0.06 s from the LiDAR points' stamps (accumulation window included) to the tick, which the tracker's own prediction to the tick removes (its states lag the truth by 0.00 s, best-fit shift), so 0.00 s counts; actuation: 0.37 s from a ±0.5 m/s vy command step to 63 % of the body's response (slew limits and walking policy)
  oracle_latency_s: 0.37                 # [s] ... for an oracle source (ground truth now: no sensing delay): the actuation latency alone
  history_steps: 8                       # [steps] history the model reads, at its step (8 × 0.05 s = 0.4 s)
  min_history_steps: 3                   # [steps] a track with fewer history steps than this is predicted at constant velocity (its own velocity estimate)
  max_gap_s: 0.3                         # [s] a track unseen for longer than this starts its history again
  hold_s: 0.1                            # [s] the rollout made at a frame covers the ticks up to this long after it (later ones go on at the rollout's last velocity)
  max_step_m: 1.0                        # [m] a predicted step longer than this (a model gone wrong) is clipped
  threads: 1                             # [threads] onnxruntime intra-op threads

# the platform: body size and where the sensors are mounted (body frame: x fwd, y left, z up)
robot:
  radius_m: 0.35                         # [m] robot safety radius R_robot of d_min (R_s = r_o + R_robot; the real-size body gives clearance_m)
  lidar_mount_xyz_m: [0.0, 0.0, 0.1]     # [m] MID-360 origin in the body frame
  lidar_mount_rpy_rad: [0.0, 0.0, 0.0]   # [rad] MID-360 roll, pitch (+ looks down), yaw
  camera_mount_xyz_m: [0.3, 0.0, 0.05]   # [m] RGB-D camera origin in the body frame
  camera_pitch_rad: 0.0                  # [rad] RGB-D camera pitch, positive looks down
  command_timeout_s: 0.25                # [s] command watchdog: with no new velocity command for this long the backend stops the robot (zero twist)

# the speed envelope of every body-frame command, the same for the simulated and the real Go2 (aprebot.robot.envelope): what the walking policy is shown to track, with the sport-mode driver's slew
envelope:
  max_vx_forward_m_s: 1.5                # [m/s] largest forward body speed (the walking policy tracks 1.5 m/s and falls at 2.0)
  max_vx_backward_m_s: 1.0               # [m/s] largest backward body speed (tracked to 1.3 m/s)
  max_vy_m_s: 1.0                        # [m/s] largest sideways body speed (the policy saturates near 1.05 m/s)
  max_yaw_rate_rad_s: 2.5                # [rad/s] largest yaw rate (tracked to 2.5 rad/s; falls at 4)
  max_accel_x_m_s2: 2.5                  # [m/s²] largest change of vx per second, applied per control tick
  max_accel_y_m_s2: 2.0                  # [m/s²] largest change of vy per second, applied per control tick
  max_yaw_accel_rad_s2: 5.0              # [rad/s²] largest change of the yaw rate per second, applied per control tick

# Livox MID-360: 360° × (−7°…52°), non-repetitive pattern
lidar:
  rate_hz: 20.0                          # [Hz] frame rate: the Livox driver's publish_freq (10, 20, 50 or 100 Hz); 20 Hz halves the time a frame takes to fill against the default 10 Hz, for the same 200k points/s
  points_per_frame: 10000                # [points] rays per frame (200k points/s: 20k at 10 Hz, 10k at 20 Hz)
  range_min_m: 0.1                       # [m] blind zone radius: no returns closer
  range_max_m: 40.0                      # [m] no returns farther

# RealSense D435-like RGB-D, depth aligned to colour
camera:
  width_px: 424                          # [px] image width
  height_px: 240                         # [px] image height
  hfov_deg: 69.0                         # [deg] horizontal field of view of the aligned image
  rate_hz: 15.0                          # [Hz] frame rate
  depth_min_m: 0.2                       # [m] no depth closer (hole)
  depth_max_m: 10.0                      # [m] no depth farther (hole)

# running one mission
mission:
  stale_odometry_s: 0.1                  # [s] odometry older than this holds the robot still
