# APREBot simulator configuration (sim.yaml): the parameters only the MuJoCo world reads
# (installed with the [sim] extra; a runtime-only install neither needs nor refuses them).
#
# Loaded after config/default.yaml and validated the same way; override with --config or
# --set like any other key. Each line reads `key: value  # [unit] description`.
# Generated from the schema: `python -m aprebot.config` rewrites it.

# scoring one simulated trial, and its video
mission:
  recover_speed_m_s: 0.3        # [m/s] a trial ends 'recovered' with the base slower than this
  recover_hold_s: 0.5           # [s] ... for this long at the end
  video_fps: 25.0               # [fps] frame rate of --video

# simulated sensor noise and fall detection (the simulator only)
sim:
  lidar_range_noise_m: 0.02     # [m] Gaussian range noise σ of a LiDAR return
  lidar_dropout: 0.02           # [-] probability that a LiDAR return is lost
  depth_noise_coeff_1_m: 0.002  # [1/m] depth noise σ = k·z² (m)
  depth_hole_fraction: 0.01     # [-] share of depth pixels randomly missing
  odom_pos_noise_m: 0.005       # [m] odometry position noise σ
  odom_vel_noise_m_s: 0.02      # [m/s] odometry velocity noise σ
  odom_yaw_noise_rad: 0.002     # [rad] odometry yaw noise σ
  odom_drift_m_per_m: 0.0       # [m/m] odometry xy random-walk drift per metre travelled
  fall_height_m: 0.15           # [m] the robot has fallen when its base is lower than this
  fall_tilt_rad: 1.0            # [rad] ... or tilted more than this from upright

# perturbations of the simulated Go2's dynamics and sensor timing, the same under every scenario (`--dynamics SPEC` sets them for a run or campaign; the defaults perturb nothing)
sim_dynamics:
  friction: 0.0                 # [-] sliding friction coefficient of every robot-floor contact (0: the model's own, 0.786 at the feet)
  payload_kg: 0.0               # [kg] a payload box (0.20 x 0.15 x 0.06 m) strapped on top of the trunk
  motor_strength: 1.0           # [-] factor on every joint motor's torque (PD gains, torque limit, back-EMF)
  action_delay_s: 0.0           # [s] every command the controller sends (twist, skill request) reaches the robot this late: applied at the first 20 ms control tick at or after send + D
  joint_delay_s: 0.0            # [s] the joint commands (walking policy, skills, an outside low-level controller) reach the servos this late (2.5 ms physics steps)
  camera_latency_s: 0.0         # [s] every RGB-D frame reaches the controller this long after capture, with its capture stamp
  odom_latency_s: 0.0           # [s] every odometry sample reaches the controller this late, with its stamp

# the dodgeability oracle (`aprebot eval --feasibility`): which reference motions it tries
feasibility:
  primitives: ref-v2            # [-] reference set of motions rolled out at each fork: a set shipped in aprebot_sim/oracle/primitive_sets (NAME.json: ref-v1 the CEM skills without a dash, ref-v2 the CMA-ES skills with the dash) or a path to one; every figure names it
