"""Config sections of the baselines (``--method raycast | fapp | omni``): each one's own
parameters, published defaults where its paper or code gives them. Registered through the
``aprebot.config`` entry point."""

from __future__ import annotations

from aprebot.config.params import Param
from aprebot.config.schema import float_param, register_section

register_section(
    "raycast",
    "Raycast baseline (Pantic et al., ICRA 2023): every LiDAR ray's hit a Riemannian Motion Policy repulsor and "
    "damper, combined by RMP algebra into a planar velocity (aprebot/methods/raycast.py)",
    [
        float_param("max_speed_m_s", 1.0, "m/s", "planar speed limit of the command (the walking policy's)", 0.05, 3),
        float_param("radius_m", 2.4, "m", "r: a ray's metric weight (1 - d/r)^2 falls to zero at this distance from "
                    "the base; farther hits are ignored (their published value)", 0.3, 10),
        float_param("eta_rep", 88.0, "m/s²", "repulsor gain: alpha_rep = eta_rep·exp(-d/nu_rep) away from the hit "
                    "(their published value)", 0, 1000),
        float_param("nu_rep_m", 1.2, "m", "repulsor length scale nu_rep (their published value)", 0.01, 10,
                    lo_open=True),
        float_param("eta_damp", 140.0, "1/m", "damper gain: alpha_damp = eta_damp/(d/nu_damp + epsilon_damp), times "
                    "the squared speed toward the hit (their published value)", 0, 1000),
        float_param("nu_damp_m", 1.2, "m", "damper length scale nu_damp (their published value)", 0.01, 10,
                    lo_open=True),
        float_param("epsilon_damp", 0.1, "-", "damper offset epsilon_damp: bounds alpha_damp at d = 0 (their "
                    "published value)", 0, 10, lo_open=True),
        float_param("c_softmax", 0.2, "m/s²", "softnorm constant c of the metric's direction s = f/(|f| + "
                    "c·log(1 + exp(-2c|f|))) (their published 'softmax' value)", 0, 10, lo_open=True),
        Param("rays", int, 360, "-", "azimuth bins around the robot: the nearest hit in each bin is one ray, and "
              "each ray's metric is divided by this count (as their ray-casting policy divides by its ray count)",
              8, 3600),
        float_param("rest_metric", 0.001, "-", "metric weight of the return-to-rest policy (there is no goal), on the "
                    "scale of the summed ray metrics: 0.001 is the sum below which their policy returns no "
                    "command", 0, 1, lo_open=True),
        float_param("rest_time_s", 0.5, "s", "the return-to-rest policy's acceleration is -v_cmd / this: with no "
                    "hit in range the command decays to zero with this time constant", 0.02, 10),
        float_param("evade_speed_m_s", 0.05, "m/s", "a tick whose command is at least this fast is an evading tick "
                    "('retreat'; the first is the trigger t_trig)", 0.001, 1),
    ],
)
register_section(
    "fapp",
    "FAPP baseline (Lu et al., T-RO): DBSCAN + constant-velocity Kalman tracking on LiDAR only, a fixed TTC "
    "trigger and an evasive velocity away from the predicted collision (aprebot/methods/fapp.py)",
    [
        float_param("max_speed_m_s", 1.0, "m/s", "planar speed limit of the evasive command", 0.05, 3),
        # perception: FAPP's published front end
        float_param("roi_xy_m", 8.0, "m", "edge of the square region of interest around the robot, in the body frame "
           "(FAPP: 8 × 8 m)", 0.5, 30),
        float_param("roi_height_m", 2.2, "m", "height of the region of interest above the ground (FAPP: 2.2 m)", 0.2, 10),
        float_param("voxel_m", 0.05, "m", "voxel edge of the clustering grid (FAPP: 5 cm)", 0.01, 1),
        float_param("dbscan_eps_m", 0.25, "m", "DBSCAN neighbourhood radius: twice the MID-360's mean point spacing at the "
           "ROI's 4 m half-edge (10k points a frame over 360° × 59° is ~1.5°, ~0.1 m at 4 m), so a frame's sparse "
           "patch of a person or ball is one cluster, yet under the gap to a wall a step away", 0.02, 2),
        Param("dbscan_min_samples", int, 3, "points", "DBSCAN core-point neighbour count, itself included (a 0.11 m ball "
           "returns ~4 points a frame at 4 m)", 1, 100),
        float_param("max_cluster_size_m", 2.0, "m", "clusters wider than this (walls, furniture rows) are structure, not "
           "obstacles: dropped", 0.2, 20),
        # tracking: FAPP's constant-velocity Kalman filter and track management
        float_param("gate_m", 0.8, "m", "greedy nearest-neighbour association: largest 3-D distance from a track's "
           "prediction to a cluster centroid (FAPP: 0.8 m)", 0.05, 10),
        Param("delete_after_frames", int, 20, "frames", "a track is deleted this many LiDAR frames after its last update "
           "(FAPP: 20; frames that never came count at lidar.rate_hz)", 1, 1000),
        float_param("process_noise", 0.1, "m², m²/s²", "Q = this × I (state [p, v] in W) per LiDAR frame period, scaled "
           "by the elapsed time over that period (FAPP: 0.1 I)", lo=0, lo_open=True),
        float_param("meas_noise_pos_m2", 0.09, "m²", "R of the measured centroid position (FAPP: 0.09)", lo=0, lo_open=True),
        float_param("meas_noise_vel_m2_s2", 0.4, "m²/s²", "R of the measured velocity, the centroid's finite difference "
           "between a track's last two detections (FAPP: 0.4)", lo=0, lo_open=True),
        float_param("init_vel_sigma_m_s", 2.0, "m/s", "velocity σ of a new track (born at rest)", lo=0, lo_open=True),
        # reaction: a fixed TTC trigger and an evasive sidestep
        Param("min_updates", int, 3, "detections", "a track takes part in the trigger once it has this many detections "
           "(its first velocity is one finite difference)", 1, 100),
        float_param("dynamic_speed_m_s", 0.3, "m/s", "a track is dynamic above this horizontal speed (the slowest walker "
           "here goes 0.5 m/s)", lo=0),
        float_param("trigger_ttc_s", 1.0, "s", "fixed trigger: evade when the constant-velocity closest approach (centre "
           "to centre, as the paper's TTC) comes within this time; 1 s is what a 1 m/s sidestep needs to clear "
           "R_s ≈ 0.6-0.75 m after the walking policy's ~0.3 s ramp (and ttc_rule.reflex_ttc_s). Contact comes "
           "R_s/speed earlier, so the fixed rule is late for slow walkers: the weakness the paper names", lo=0,
           lo_open=True),
        float_param("trigger_margin_m", 0.15, "m", "... and its miss distance is under robot.radius_m + the track's "
           "radius + this", lo=0),
        float_param("hold_s", 0.3, "s", "the evasion goes on this long after the trigger condition last held (a few "
           "LiDAR frames of velocity jitter do not stop it mid-step)", lo=0),
        float_param("head_on_miss_m", 0.05, "m", "a predicted miss under this is head-on: the robot steps to its own "
           "left, else it steps to the side of the obstacle's path it is already on", lo=0),
    ],
)
register_section(
    "omni",
    "Omni baseline: a re-implementation of Omni-Perception (CoRL 2025) under a CPU budget - a PPO policy on the "
    "raw point cloud through PD-RiskNet (aprebot/methods/omni.py, trained by `aprebot train omni`)",
    [
        Param("model", str, "builtin", "-", "ONNX policy ('builtin': aprebot/models/omni.onnx, made by `aprebot "
              "train omni`; relative paths are from the working directory)"),
        float_param("max_speed_m_s", 1.0, "m/s", "planar speed limit of the command (the action's scale in "
                    "training: keep it at the trained value)", 0.05, 3),
        float_param("evade_speed_m_s", 0.2, "m/s", "a tick whose command is faster than this counts as evading "
                    "(the trigger of TNL)", 0, 3),
    ],
)
