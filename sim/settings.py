"""Config sections the simulator owns (``config/sim.yaml``): sensor noise and fall detection
(``sim``) and the scoring and video settings of a simulated trial (the simulator's part of
``mission``). The simulated walking stack's command limits are the runtime's speed envelope
(section ``envelope``, :mod:`aprebot.robot.envelope`), shared with the real Go2's bridge.

The section ``sim_dynamics`` declares the simulated robot's dynamics and sensor timing
(:mod:`aprebot_sim.world.dynamics`: friction, payload, motor strength, the command (action) and
joint delays, camera and odometry latency), at "no perturbation" by default; ``--dynamics SPEC``
is their shorthand.

Registered through the ``aprebot.config`` entry point; ``EXTRA`` names the extra it needs: with the
``[sim]`` extra installed they are validated and loaded like the runtime's; without it they are
dormant (accepted in an overlay, not loaded).
"""

from __future__ import annotations

from aprebot.config.params import Param
from aprebot.config.schema import float_param, register_section, vec3_param

SIM_DEFAULTS = "sim.yaml"

#: The extra that makes these sections active (aprebot.config.schema.discover).
EXTRA = "sim"

register_section(
    "sim",
    "simulated sensor noise and fall detection (the simulator only)",
    [
        float_param("lidar_range_noise_m", 0.02, "m", "Gaussian range noise σ of a LiDAR return", 0, 1),
        float_param("lidar_dropout", 0.02, "-", "probability that a LiDAR return is lost", 0, 1, hi_open=True),
        float_param("depth_noise_coeff_1_m", 0.002, "1/m", "depth noise σ = k·z² (m)", 0, 1),
        float_param("depth_hole_fraction", 0.01, "-", "share of depth pixels randomly missing", 0, 1, hi_open=True),
        float_param("odom_pos_noise_m", 0.005, "m", "odometry position noise σ", 0, 1),
        float_param("odom_vel_noise_m_s", 0.02, "m/s", "odometry velocity noise σ", 0, 5),
        float_param("odom_yaw_noise_rad", 0.002, "rad", "odometry yaw noise σ", 0, 1),
        float_param("odom_drift_m_per_m", 0.0, "m/m", "odometry xy random-walk drift per metre travelled", 0, 1),
        float_param("fall_height_m", 0.15, "m", "the robot has fallen when its base is lower than this", 0, 1),
        float_param("fall_tilt_rad", 1.0, "rad", "... or tilted more than this from upright", 0.1, 3.14),
    ],
    defaults=SIM_DEFAULTS,
)
register_section(
    "sim_dynamics",
    "perturbations of the simulated Go2's dynamics and sensor timing, the same under every scenario "
    "(`--dynamics SPEC` sets them for a run or campaign; the defaults perturb nothing)",
    [
        float_param("friction", 0.0, "-", "sliding friction coefficient of every robot-floor contact "
                    "(0: the model's own, 0.786 at the feet)", 0, 3),
        float_param("payload_kg", 0.0, "kg", "a payload box (0.20 x 0.15 x 0.06 m) strapped on top of the trunk", 0, 15),
        float_param("motor_strength", 1.0, "-", "factor on every joint motor's torque (PD gains, torque limit, "
                    "back-EMF)", 0, 2, lo_open=True),
        float_param("action_delay_s", 0.0, "s", "every command the controller sends (twist, skill request) "
                    "reaches the robot this late: applied at the first 20 ms control tick at or after send + D",
                    0, 0.2),
        float_param("joint_delay_s", 0.0, "s", "the joint commands (walking policy, skills, an outside "
                    "low-level controller) reach the servos this late (2.5 ms physics steps)", 0, 0.2),
        float_param("camera_latency_s", 0.0, "s", "every RGB-D frame reaches the controller this long after "
                    "capture, with its capture stamp", 0, 1),
        float_param("odom_latency_s", 0.0, "s", "every odometry sample reaches the controller this late, "
                    "with its stamp", 0, 1),
    ],
    defaults=SIM_DEFAULTS,
)
register_section(
    "feasibility",
    "the dodgeability oracle (`aprebot eval --feasibility`): which reference motions it tries",
    [
        Param("primitives", str, "ref-v2", "-", "reference set of motions rolled out at each fork: a set shipped in "
              "aprebot_sim/oracle/primitive_sets (NAME.json: ref-v1 the CEM skills without a dash, ref-v2 the CMA-ES "
              "skills with the dash) or a path to one; every figure names it"),
    ],
    defaults=SIM_DEFAULTS,
)
register_section(
    "mission",
    "scoring one simulated trial, and its video",
    [
        float_param("recover_speed_m_s", 0.3, "m/s", "a trial ends 'recovered' with the base slower than this", 0, 5),
        float_param("recover_hold_s", 0.5, "s", "... for this long at the end", 0, 10),
        float_param("video_fps", 25.0, "fps", "frame rate of --video", 1, 60),
    ],
    defaults=SIM_DEFAULTS,
)
