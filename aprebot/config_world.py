"""Config sections for the robot, its sensors, the simulated world and missions.

Registered into :data:`aprebot.config.SCHEMA` when :mod:`aprebot.config` loads (it imports
this module), so ``config/default.yaml`` lists them with their units like every other key.
``robot``, ``lidar`` and ``camera`` describe the platform (a real Go2 uses them too); ``sim``
holds what only the simulator reads (noise models, fall detection); ``locomotion`` the command
limits of the simulated walking stack; ``mission`` the run and scoring settings.
"""

from __future__ import annotations

from aprebot.config import _f, _v3, register_section
from aprebot.params import Param


register_section(
    "robot",
    "the platform: body size and where the sensors are mounted (body frame: x fwd, y left, z up)",
    [
        _f("radius_m", 0.35, "m", "robot safety radius R_robot used by the clearance metric", 0.05, 2),
        _v3("lidar_mount_xyz_m", (0.0, 0.0, 0.10), "m", "MID-360 origin in the body frame"),
        _v3("lidar_mount_rpy_rad", (0.0, 0.0, 0.0), "rad", "MID-360 roll, pitch (+ looks down), yaw"),
        _v3("camera_mount_xyz_m", (0.30, 0.0, 0.05), "m", "RGB-D camera origin in the body frame"),
        _f("camera_pitch_rad", 0.0, "rad", "RGB-D camera pitch, positive looks down", -1.0, 1.0),
    ],
)
register_section(
    "lidar",
    "Livox MID-360: 360° × (−7°…52°), non-repetitive pattern",
    [
        _f("rate_hz", 20.0, "Hz", "frame rate: the Livox driver's publish_freq (10, 20, 50 or 100 Hz); 20 Hz halves "
           "the time a frame takes to fill against the default 10 Hz, for the same 200k points/s", 1, 100),
        Param("points_per_frame", int, 10000, "points", "rays per frame (200k points/s: 20k at 10 Hz, 10k at 20 Hz)",
              100, 200000),
        _f("range_min_m", 0.1, "m", "blind zone radius: no returns closer", 0, 5),
        _f("range_max_m", 40.0, "m", "no returns farther", 1, 200),
    ],
)
register_section(
    "camera",
    "RealSense D435-like RGB-D, depth aligned to colour",
    [
        Param("width_px", int, 424, "px", "image width", 32, 1920),
        Param("height_px", int, 240, "px", "image height", 24, 1080),
        _f("hfov_deg", 69.0, "deg", "horizontal field of view of the aligned image", 10, 170),
        _f("rate_hz", 15.0, "Hz", "frame rate", 1, 90),
        _f("depth_min_m", 0.2, "m", "no depth closer (hole)", 0.01, 5),
        _f("depth_max_m", 10.0, "m", "no depth farther (hole)", 0.5, 100),
    ],
)
register_section(
    "sim",
    "simulated sensor noise and fall detection (the simulator only)",
    [
        _f("lidar_range_noise_m", 0.02, "m", "Gaussian range noise σ of a LiDAR return", 0, 1),
        _f("lidar_dropout", 0.02, "-", "probability that a LiDAR return is lost", 0, 1, hi_open=True),
        _f("depth_noise_coeff_1_m", 0.002, "1/m", "depth noise σ = k·z² (m)", 0, 1),
        _f("depth_hole_fraction", 0.01, "-", "share of depth pixels randomly missing", 0, 1, hi_open=True),
        _f("odom_pos_noise_m", 0.005, "m", "odometry position noise σ", 0, 1),
        _f("odom_vel_noise_m_s", 0.02, "m/s", "odometry velocity noise σ", 0, 5),
        _f("odom_yaw_noise_rad", 0.002, "rad", "odometry yaw noise σ", 0, 1),
        _f("odom_drift_m_per_m", 0.0, "m/m", "odometry xy random-walk drift per metre travelled", 0, 1),
        _f("fall_height_m", 0.15, "m", "the robot has fallen when its base is lower than this", 0, 1),
        _f("fall_tilt_rad", 1.0, "rad", "... or tilted more than this from upright", 0.1, 3.14),
    ],
)
register_section(
    "locomotion",
    "the simulated walking stack's command handling (a real Go2's sport mode has its own)",
    [
        _v3("slew_per_tick", (0.05, 0.04, 0.10), "m/s, m/s, rad/s",
            "most (vx, vy, ω_z) may change per 20 ms tick, as the Go2 driver limits it"),
        _v3("max_command", (1.5, 1.0, 2.5), "m/s, m/s, rad/s", "|vx| (forward), |vy|, |ω_z| limits"),
        _f("min_vx_m_s", -1.0, "m/s", "most negative (backward) vx", -3, 0),
    ],
)
register_section(
    "mission",
    "running and scoring one trial",
    [
        _f("recover_speed_m_s", 0.3, "m/s", "a trial ends 'recovered' with the base slower than this", 0, 5),
        _f("recover_hold_s", 0.5, "s", "... for this long at the end", 0, 10),
        _f("stale_odometry_s", 0.1, "s", "odometry older than this holds the robot still", 0.01, 5),
        _f("video_fps", 25.0, "fps", "frame rate of --video", 1, 60),
    ],
)
