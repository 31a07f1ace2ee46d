"""Config section of the LiDAR perception pipeline (Alg. 1): ``lidar_tracking``.

Registered into :data:`aprebot.config.SCHEMA` when :mod:`aprebot.config` loads, like the world
sections. Heights are above the ground estimate (the odometry base height minus
``base_height_m``); the region of interest is a cylinder around the robot; box extents are
in the body frame B (x forward, y left, z up).
"""

from __future__ import annotations

from aprebot.config import _f, _i, _v3, register_section
from aprebot.params import Param


register_section(
    "lidar_tracking",
    "LiDAR omnidirectional scanning (Alg. 1): registration, filtering, DBSCAN, Hungarian "
    "association, birth/death, motion-consistency filter, constant-velocity Kalman smoothing "
    "(durations in s are turned into frames at lidar.rate_hz)",
    [
        # registration and frame checks
        Param("deskew", bool, True, "-", "move each point with the pose at its own timestamp (else the frame stamp's)"),
        _f("pose_buffer_s", 1.0, "s", "odometry history kept for deskew", 0.1, 10),
        _f("max_frame_age_s", 0.3, "s", "a frame whose stamp is older than this when it arrives is dropped", 0.05, 5),
        # filtering
        _f("base_height_m", 0.30, "m", "ground lies this far below the odometry base position", 0, 2),
        _f("ground_band_m", 0.2, "m", "the ground is measured from points within this of where odometry puts it "
           "(the prior when fewer than 30)", 0.02, 2),
        _f("ground_cut_m", 0.10, "m", "points lower than this above the ground are ground", 0, 1),
        _f("roi_radius_m", 8.0, "m", "horizontal radius of the region of interest around the robot", 0.5, 50),
        _f("roi_height_m", 4.0, "m", "points higher than this above the ground are dropped (a thrown ball peaks near 4 m)", 0.1, 10),
        _v3("self_box_min_m", (-0.38, -0.19, -0.45), "m", "body-frame corner of the box whose points are the robot's own (Go2: 0.70 × 0.31 m, legs below)"),
        _v3("self_box_max_m", (0.40, 0.19, 0.20), "m", "opposite corner of that box"),
        _f("accumulate_s", 0.1, "s", "cluster the points of the last this long (a 20 Hz frame sees part of the "
           "elevation sweep, which takes ~80 ms; 0: each frame alone)", 0, 1),
        _f("voxel_m", 0.08, "m", "voxel edge of the downsampling grid (one centroid per voxel)", 0.01, 1),
        Param("max_voxels", int, 4000, "voxels", "more voxels than this and the voxel edge grows 1.5× (up to 4×) "
              "until they fit: a bound on the clustering time in a room where every ray returns", 100, 1000000),
        # background subtraction
        Param("static_map", bool, True, "-", "drop clusters lying mostly in cells occupied for longer than static_age_s"),
        _f("static_cell_m", 0.2, "m", "cell edge of the static map", 0.05, 2),
        _f("static_age_s", 2.5, "s", "a cell occupied this long without a gap is background (a person walking at "
           "0.5 m/s fills a cell for ~1.4 s)", 0.2, 60),
        _f("static_gap_s", 5.0, "s", "a cell unseen for longer than this starts its clock again (occlusion by "
           "the robot's own body sweeps across walls as it turns)", 0.1, 60),
        _f("static_cluster_fraction", 0.5, "-", "a cluster with at least this share of its points in static "
           "cells is background", 0, 1, lo_open=True),
        # clustering and boxes
        _f("dbscan_eps_m", 0.3, "m", "DBSCAN neighbourhood radius", 0.02, 2),
        _i("dbscan_min_samples", 3, "points", "DBSCAN core-point neighbour count (itself included)", 1, 100),
        _i("min_cluster_points", 2, "points", "smaller clusters are dropped", 1, 1000),
        _f("max_cluster_size_m", 2.5, "m", "clusters wider than this (walls) are dropped", 0.2, 20),
        _f("radius_pad_m", 0.03, "m", "added to half the cluster's width across the line of sight", 0, 0.5),
        _f("radius_min_m", 0.05, "m", "smallest effective radius reported", 0, 1),
        _f("radius_max_m", 1.0, "m", "largest effective radius reported", 0.01, 5),
        _f("surface_offset", 0.75, "r", "the centre lies this many radii behind the mean of the seen surface",
           0, 1.5),
        _f("elongation_ratio", 4.0, "-", "a cluster this many times longer than wide (horizontal std) is a "
           "pole: it is reported by its end nearest the sensor", lo=1),
        _f("elongated_min_length_m", 0.6, "m", "... if it is at least this long", 0, 10),
        # association and life cycle
        _f("gate_m", 1.0, "m", "largest horizontal distance from a track's prediction to its detection", 0.05, 10),
        _f("absorb_dt_s", 0.03, "s", "a second cluster this much earlier or later in the same frame ...", 0, 1),
        _f("absorb_gate_m", 0.4, "m", "... and this close to a matched track's prediction at its time is that "
           "track seen again (a fast ball smeared over one frame), not a new track", 0, 5),
        _i("birth_min_points", 3, "points", "an unmatched cluster needs this many points to start a track (smaller ones "
           "only update tracks: a far ball returns 2-4 points)", 1, 1000),
        _f("confirm_nis", 16.0, "-", "a tentative track whose detection lands over this many predicted σ² from its "
           "prediction starts counting its hits again", lo=0, lo_open=True),
        _i("confirm_hits", 4, "frames", "consistent detections a new track needs before it is confirmed (4 at 20 Hz: 0.15 s)", 1, 50),
        _i("tentative_coast_frames", 1, "frames", "frames an unconfirmed track survives without a detection", 0, 100),
        _f("max_coast_s", 0.3, "s", "how long a confirmed track survives without a detection", 0, 10),
        # motion-consistency filter
        _f("motion_window_s", 0.5, "s", "the filter looks at the detections of a track over this long (k frames)",
           0.05, 10),
        _i("motion_min_frames", 4, "frames", "... once it has at least this many detections", 2, 100),
        _f("motion_eps_p_m2", 0.003, "m²", "ε_p: a track is dynamic when tr(Σ_p) of its positions exceeds this",
           lo=0),
        _f("motion_eps_v_m_s", 0.5, "m/s", "ε_v: ... or the spread of its speed (0.7413 × interquartile range) exceeds this", lo=0),
        _f("static_release_s", 1.0, "s",
           "a dynamic track becomes static again only after failing the test this long without a break", 0.05, 100),
        # Kalman smoothing (constant velocity, white-noise acceleration, per axis)
        _f("accel_noise_xy_m_s2", 4.0, "m/s²", "process noise: acceleration σ horizontally", lo=0, lo_open=True),
        _f("accel_noise_z_m_s2", 0.7, "m/s²", "process noise: acceleration σ vertically, constant-velocity height model",
           lo=0, lo_open=True),
        _f("accel_noise_grounded_z_m_s2", 0.1, "m/s²", "... for a track standing on the ground (a person's centre "
           "keeps its height; the box top jitters with the scan)", lo=0, lo_open=True),
        _f("accel_noise_ballistic_m_s2", 2.0, "m/s²", "... and beside gravity in the ballistic height model",
           lo=0, lo_open=True),
        _f("meas_noise_xy_m", 0.05, "m", "measurement noise σ of a cluster centre horizontally", lo=0, lo_open=True),
        _f("meas_noise_z_m", 0.08, "m", "measurement noise σ of a cluster centre vertically", lo=0, lo_open=True),
        _f("init_vel_sigma_m_s", 3.0, "m/s", "velocity σ of a new track", lo=0, lo_open=True),
        _f("maneuver_nis", 16.0, "-", "a squared innovation over this many predicted σ² reopens the velocity "
           "uncertainty on that axis (a throw, the start of a poke, a bounce)", lo=0, lo_open=True),
    ],
)
