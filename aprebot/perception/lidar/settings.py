"""Config section of the LiDAR perception pipeline (Alg. 1): ``lidar_tracking``.

Registered into :data:`aprebot.config.SCHEMA` through the ``aprebot.config`` entry point. Heights are above the ground estimate (the odometry base height minus
``base_height_m``); the region of interest is a cylinder around the robot; box extents are
in the body frame B (x forward, y left, z up).
"""

from __future__ import annotations

from aprebot.config.schema import float_param, int_param, register_constraints, register_section, vec3_param
from aprebot.config.params import Param


register_section(
    "lidar_tracking",
    "LiDAR omnidirectional scanning (Alg. 1): registration, filtering, DBSCAN, Hungarian "
    "association, birth/death, motion-consistency filter, constant-velocity Kalman smoothing, least-squares "
    "fits of fast movers (durations in s are turned into frames at lidar.rate_hz)",
    [
        # registration and frame checks
        Param("deskew", bool, True, "-", "move each point with the pose at its own timestamp (else the frame stamp's)"),
        float_param("pose_buffer_s", 1.0, "s", "odometry history kept for deskew", 0.1, 10),
        float_param("max_frame_age_s", 0.3, "s", "a frame whose stamp is older than this when it arrives is dropped", 0.05, 5),
        # filtering
        float_param("base_height_m", 0.30, "m", "ground lies this far below the odometry base position", 0, 2),
        float_param("ground_band_m", 0.2, "m", "the ground is measured from points within this of where odometry puts it "
           "(the prior when fewer than ground_min_points)", 0.02, 2),
        float_param("ground_min_dist_m", 1.0, "m", "... and more than this far from the robot horizontally (nearer "
           "returns are its own legs and the ground they shade)", 0, 5),
        int_param("ground_min_points", 30, "points", "fewer such points than this and the frame does not measure the "
           "ground (the last measurement, or the prior, stands)", 1, 100000),
        float_param("ground_gain", 0.5, "-", "weight of a frame's ground measurement in the smoothed ground height "
           "(exponential smoothing; 1: each frame's own)", 0, 1, lo_open=True),
        float_param("ground_cut_m", 0.10, "m", "points lower than this above the ground are ground", 0, 1),
        float_param("roi_radius_m", 8.0, "m", "horizontal radius of the region of interest around the robot", 0.5, 50),
        float_param("roi_height_m", 7.0, "m", "points higher than this above the ground are dropped (a ball lobbed from "
           "7 m at 3 m/s peaks near 6 m; at 4 m such lobs went unseen for 2 s)", 0.1, 10),
        vec3_param("self_box_min_m", (-0.38, -0.19, -0.45), "m", "body-frame corner of the box whose points are the robot's own (Go2: 0.70 × 0.31 m, legs below)"),
        vec3_param("self_box_max_m", (0.40, 0.19, 0.20), "m", "opposite corner of that box"),
        float_param("accumulate_s", 0.1, "s", "cluster the points of the last this long (a 20 Hz frame sees part of the "
           "elevation sweep, which takes ~80 ms; 0: each frame alone)", 0, 1),
        float_param("voxel_m", 0.08, "m", "voxel edge of the downsampling grid (one centroid per voxel)", 0.01, 1),
        Param("max_voxels", int, 4000, "voxels", "more voxels than this and the voxel edge grows 1.5× (up to 4×) "
              "until they fit: a bound on the clustering time in a room where every ray returns", 100, 1000000),
        # background subtraction
        Param("static_map", bool, True, "-", "drop clusters lying mostly in cells occupied for longer than static_age_s"),
        float_param("static_cell_m", 0.2, "m", "cell edge of the static map", 0.05, 2),
        float_param("static_age_s", 2.5, "s", "a cell occupied this long without a gap is background (a person walking at "
           "0.5 m/s fills a cell for ~1.4 s)", 0.2, 60),
        float_param("static_gap_s", 5.0, "s", "a cell unseen for longer than this starts its clock again (occlusion by "
           "the robot's own body sweeps across walls as it turns)", 0.1, 60),
        float_param("static_cluster_fraction", 0.5, "-", "a cluster with at least this share of its points in static "
           "cells is background", 0, 1, lo_open=True),
        float_param("static_export_radius_m", 3.0, "m", "the static cells within this (horizontal) of the robot are "
           "passed on (Perception.static_xy: the walls and furniture an escape keeps clear of; 0: none)", 0, 20),
        float_param("static_export_max_height_m", 0.5, "m", "... those reaching lower than this above the ground "
           "(higher ones, a table top, the robot walks under)", 0, 10, lo_open=True),
        # clustering and boxes
        float_param("dbscan_eps_m", 0.3, "m", "DBSCAN neighbourhood radius", 0.02, 2),
        int_param("dbscan_min_samples", 3, "points", "DBSCAN core-point neighbour count (itself included)", 1, 100),
        int_param("min_cluster_points", 2, "points", "smaller clusters are dropped", 1, 1000),
        float_param("max_cluster_size_m", 2.5, "m", "clusters wider than this (walls) are dropped", 0.2, 20),
        float_param("radius_pad_m", 0.03, "m", "added to half the cluster's width across the line of sight", 0, 0.5),
        float_param("radius_min_m", 0.05, "m", "smallest effective radius reported", 0, 1),
        float_param("radius_max_m", 1.0, "m", "largest effective radius reported", 0.01, 5),
        float_param("surface_offset", 0.75, "r", "the centre lies this many radii behind the mean of the seen surface",
           0, 1.5),
        float_param("elongation_ratio", 4.0, "-", "a cluster this many times longer than wide (horizontal std) is a "
           "pole: it is reported by its end nearest the sensor", lo=1),
        float_param("elongated_min_length_m", 0.6, "m", "... if it is at least this long", 0, 10),
        float_param("smear_max_residual_m", 0.1, "m", "... and unless its points' positions along its length, fitted "
           "against their times, leave a residual σ of at most this: the trail of a fast ball over the sliding window "
           "(0: never)", 0, 1),
        float_param("compact_height_ratio", 2.5, "r", "a cluster at most this many radii tall is compact (a ball): "
           "its centre height is the mean of its points, or its top − r when it reaches the ground; a taller one's "
           "is its box middle", lo=0),
        float_param("ground_touch_voxels", 1.5, "voxels", "a box whose bottom is within ground_cut_m + this many voxel "
           "edges of the ground stands on the ground (a person, a rolling ball: not airborne)", 0, 20),
        # cutting a person's cluster at the hand (what it holds, a ball, is a cluster of its own)
        Param("split_at_hand", bool, True, "-", "split off a person-sized track's cluster the new points that stick out "
              "beyond its radius and moved (a ball just thrown), as a cluster of their own"),
        float_param("split_margin_m", 0.06, "m", "... points farther than the person's radius + this from its centre "
           "(horizontal) stick out (a held ball's lie 0.06-0.19 m beyond it, the body's within 0.03) ...", 0, 2),
        float_param("split_move_m", 0.12, "m", "... new points (none of the person's detections had them) farther than "
           "this from every older point of the sliding window moved (a held ball, a box beside the person do not) ...",
           0, 2, lo_open=True),
        float_param("split_max_size_m", 0.6, "m", "... and a group of such points within dbscan_eps_m of each other, clear "
           "of the ground, is split off when it spans at most this along every axis (a ball's path over one frame) ...",
           0.05, 3),
        int_param("split_min_points", 2, "points", "... and holds at least this many points (it starts a track even with "
           "fewer than birth_min_points)", 1, 1000),
        # association and life cycle
        float_param("gate_m", 1.0, "m", "largest horizontal distance from a track's prediction to its detection ...", 0.05, 10),
        float_param("gate_slack_m", 0.4, "m", "... and at most this ...", 0, 10),
        float_param("gate_speed_m_s", 12.0, "m/s", "... plus this times the time since the track's last detection (a "
           "prediction drifts no faster: 1 m over a 20 Hz frame, 0.64 m over a 50 Hz one)", lo=0),
        float_param("absorb_dt_s", 0.03, "s", "a second cluster this much earlier or later in the same frame ...", 0, 1),
        float_param("absorb_gate_m", 0.4, "m", "... and this close to a matched track's prediction at its time is that "
           "track seen again (a fast ball smeared over one frame), not a new track", 0, 5),
        int_param("birth_min_points", 3, "points", "an unmatched cluster needs this many points to start a track (smaller ones "
           "only update tracks: a far ball returns 2-4 points)", 1, 1000),
        float_param("confirm_nis", 16.0, "-", "a tentative track whose detection lands over this many predicted σ² from its "
           "prediction starts counting its hits again", lo=0, lo_open=True),
        float_param("confirm_s", 0.15, "s", "a new track is confirmed after consistent detections over this long (one at "
           "its start, then one per frame: 4 at 20 Hz)", 0, 5),
        float_param("repeat_cost_m", 2.5, "m", "added to the association cost of a cluster with no point newer than "
           "its track has had (the sliding window holds a fast ball where it was and where it is: the newer "
           "cluster wins, even one a gate away; at 0.5 a young ball track kept its old points and its next "
           "detection started another track)", lo=0),
        # fast movers (a thrown ball: never static clutter) are confirmed and dynamic at once
        float_param("fast_speed_m_s", 2.0, "m/s", "a track whose ballistic fit's 3-D speed less fast_sigma_margin of its "
           "standard error is at least this is a fast mover, confirmed and dynamic at once ...", lo=0),
        float_param("fast_sigma_margin", 2.0, "σ", "... (that margin: the fit must be clearly that fast, not by its noise; "
           "for a track that split off a person) ...", lo=0),
        float_param("fast_sigma_margin_alone", 3.0, "σ", "... (and for any other track: it has no thrower to leave) ...",
           lo=0),
        int_param("fast_min_detections", 3, "detections", "... once its fit holds this many detections ...", 2, 50),
        int_param("fast_split_detections", 2, "detections", "... or this many when it was born beside a person-sized "
           "track and now moves away from it, clear of it (a ball leaving the thrower's hand) ...", 2, 50),
        int_param("fast_split_min_points", 5, "points", "... with at least this many points in its fit (two "
           "glimpses of 2 points each, which a cut at the hand may give, leave a velocity metres per second off) ...",
           1, 1000),
        float_param("fast_min_span_s", 0.03, "s", "... spanning at least this ...", 0, 1),
        float_param("fast_max_chi2", 2.0, "-", "... with a χ² per degree of freedom of at most this (a ball's fits: "
           "median 0.6, p90 1.4) ...", lo=0, lo_open=True),
        float_param("fast_max_radius_m", 0.3, "m", "... and its radius is at most this (a ball's, with its trail over the "
           "sliding window across the line of sight)", 0, 2),
        float_param("fast_parent_gate_m", 1.5, "m", "a new track is born beside a person-sized track whose centre is "
           "within this (horizontal) ...", 0, 10),
        float_param("fast_parent_min_height_m", 1.0, "m", "... that track's box being at least this tall", 0, 3),
        float_param("fast_away_cos", 0.5, "-", "moving away from that person: the cosine between its horizontal velocity "
           "and the direction from the person's centre is at least this", -1, 1),
        float_param("fast_split_clearance_m", 0.45, "m", "clear of that person: at least this far from its centre "
           "(horizontal; a person's part seen alone is not)", 0, 5),
        float_param("poke_speed_m_s", 0.8, "m/s", "a small track (never person-sized, radius at most fast_max_radius_m, "
           "born farther than fast_parent_gate_m from every person-sized track) coming at the robot this fast, less "
           "poke_sigma_margin of its velocity's standard error, is a poke: confirmed and dynamic at once ...", 0, 20),
        float_param("poke_sigma_margin", 2.0, "σ", "... (that margin: clearly that fast, not by the filter's noise) ...",
           0, 10),
        int_param("poke_min_detections", 3, "detections", "... once it has this many detections ...", 2, 50),
        float_param("poke_cos", 0.8, "-", "... its horizontal velocity within acos of this of the direction to the "
           "robot ...", -1, 1),
        float_param("poke_range_m", 3.0, "m", "... within this of the robot (horizontal; 0: no poke test)", 0, 50),
        float_param("tentative_coast_s", 0.1, "s", "how long an unconfirmed track survives without a detection (a far "
           "ball is hit every 30-100 ms)", 0, 5),
        float_param("max_coast_s", 0.3, "s", "how long a confirmed track survives without a detection", 0, 10),
        float_param("shape_gain", 0.3, "-", "weight of a new detection in a track's smoothed radius and in its "
           "smoothed offset from the points' centroid to the object's centre (1: no smoothing)", 0, 1, lo_open=True),
        # motion-consistency filter
        float_param("motion_window_s", 0.5, "s", "the filter looks at the detections of a track over this long (k frames)",
           0.05, 10),
        float_param("motion_min_s", 0.2, "s", "... once it has detections over at least this long (one per frame)", 0, 10),
        float_param("motion_eps_p_m2", 0.003, "m²", "ε_p: a track is dynamic when tr(Σ_p) of its positions exceeds this",
           lo=0),
        float_param("motion_eps_v_m_s", 0.5, "m/s", "ε_v: ... or the spread of its speed (0.7413 × interquartile range) exceeds this", lo=0),
        float_param("slow_window_s", 2.5, "s", "slow test: a track is also dynamic when its centroid moved steadily "
           "over this long (or since birth, once 3 × slow_end_s old): a walker at 0.3 m/s moves no more over "
           "motion_window_s than a box's centroid jitters", 0.1, 30),
        float_param("slow_end_s", 0.25, "s", "... judged by the medians of its centroids over the first, middle "
           "and last this long of that span (3 × this over slow_window_s: the test never fires)", 0.02, 10),
        float_param("slow_min_displacement_m", 0.2, "m", "... which lie at least this far apart from first to last "
           "(a box's or wall's medians moved ≤ 0.07 m in clutter_walk; 0.15 m/s covers it in 1.3 s) ...", lo=0, lo_open=True),
        float_param("slow_steady_share", 0.25, "-", "... and each half of the way holds at least this share of it "
           "(a walk goes on; a centroid's jump under a partial occlusion or a merge lies in one half; a stop "
           "leaves the newest half still)", 0, 0.5),
        float_param("slow_min_height_m", 1.0, "m", "... for a person-sized cluster: its median box height over the span "
           "is at least this (low clutter seen with few points has wandering medians; a person is ~1.5 m)", lo=0),
        float_param("static_release_s", 1.0, "s",
           "a dynamic track becomes static again only after failing the test this long without a break", 0.05, 100),
        float_param("keep_still_radius_m", 3.5, "m", "a confirmed dynamic track within this (horizontal) of the robot "
           "that stops is kept: the motion filter does not release it and the static map does not absorb it "
           "(a person who pauses before a lunge; 3 m plus what the robot may have retreated meanwhile; "
           "0: nobody is kept)", 0, 20),
        float_param("keep_still_min_travel_m", 0.5, "m", "... if it has moved at least this far from where it was "
           "born (a person who walked in, not clutter that flickered)", lo=0),
        float_param("keep_still_max_s", 15.0, "s", "... for up to this long standing still", 0, 600),
        float_param("keep_still_margin_m", 0.15, "m", "the static map's cells within a kept track's or a slow "
           "mover's (passing the slow test) radius + this of its centre do not age", 0, 2),
        float_param("motion_points_ratio_min", 0.55, "-", "a detection with fewer than this share of the track's "
           "previous point count (a split) stays out of the motion test", 0, 1),
        float_param("motion_points_ratio_max", 1.8, "-", "... and one with more than this multiple of it (a merge "
           "with a neighbour)", lo=1),
        float_param("motion_speed_after_s", 0.15, "s", "a track's filtered speed enters the σ_v test only after "
           "detections over this long (one per frame; before, it is the Kalman start-up transient)", 0, 10),
        float_param("relabel_jump_m", 0.2, "m", "a centroid farther than this horizontally from the median of the "
           "window's is a jump; a few such (at most a third of the window), the rest still, are a merge or split "
           "with a neighbour: left out of Σ_p, and σ_v is not judged", lo=0, lo_open=True),
        float_param("relabel_start_speed_m_s", 0.6, "m/s", "... unless the newest is far and each of the last two steps "
           "between centroids is faster than this: a start from rest, which goes on", lo=0),
        # Kalman smoothing (constant velocity, white-noise acceleration, per axis)
        float_param("accel_noise_xy_m_s2", 4.0, "m/s²", "process noise: acceleration σ horizontally", lo=0, lo_open=True),
        float_param("accel_noise_z_m_s2", 0.7, "m/s²", "process noise: acceleration σ vertically, constant-velocity height model",
           lo=0, lo_open=True),
        float_param("accel_noise_grounded_z_m_s2", 0.1, "m/s²", "... for a track standing on the ground (a person's centre "
           "keeps its height; the box top jitters with the scan)", lo=0, lo_open=True),
        float_param("accel_noise_ballistic_m_s2", 2.0, "m/s²", "... and beside gravity in the ballistic height model",
           lo=0, lo_open=True),
        float_param("meas_noise_xy_m", 0.05, "m", "measurement noise σ of a cluster centre horizontally", lo=0, lo_open=True),
        float_param("meas_noise_z_m", 0.08, "m", "measurement noise σ of a cluster centre vertically", lo=0, lo_open=True),
        float_param("init_vel_sigma_m_s", 3.0, "m/s", "velocity σ of a new track", lo=0, lo_open=True),
        float_param("maneuver_nis", 16.0, "-", "a squared innovation over this many predicted σ² reopens the velocity "
           "uncertainty on that axis (a throw, the start of a poke, a bounce)", lo=0, lo_open=True),
        float_param("bounce_restitution", 0.6, "-", "the ballistic height model bounces off the ground with its vertical "
           "velocity reversed and scaled by this (a ball's coefficient of restitution; 0: it stops)", 0, 1, hi_open=True),
        float_param("ballistic_fit_ratio", 0.7, "-", "a track off the ground reports the ballistic height only while "
           "that model's running mean NIS is under this share of the constant-velocity model's", 0, 1, lo_open=True),
        float_param("model_fit_decay", 0.6, "-", "λ: weight of the previous value in each height model's running "
           "mean NIS, per detection", 0, 1, hi_open=True),
        float_param("model_fit_nis_cap", 25.0, "-", "a squared innovation counts at most this many σ² in that "
           "running mean (one outlier does not decide the model)", lo=0, lo_open=True),
        # least-squares fits from a track's own points (a compact mover off the ground, a pole's end)
        float_param("ballistic_window_s", 0.5, "s", "a compact track off the ground is fitted a ballistic path over its "
           "points of the last this long (since its last bounce)", 0.02, 5),
        float_param("ballistic_burst_gap_s", 0.008, "s", "... taking a detection's points as bursts split at gaps of "
           "this in their stamps (the scan pattern crosses a ball for a few ms every 30-100 ms)", 0, 1),
        int_param("ballistic_max_detections", 30, "bursts", "... at most this many bursts", 3, 500),
        float_param("ballistic_max_size_m", 0.6, "m", "a detection whose new points span more than this (any axis) is no "
           "compact mover: it ends the fit", 0.05, 5),
        float_param("ballistic_point_sigma_m", 0.045, "m", "σ of a point about its detection's mean (the scatter over a "
           "ball's seen side)", lo=0, lo_open=True),
        float_param("ballistic_centroid_sigma_m", 0.02, "m", "σ of a detection's mean as a whole (which part of the "
           "surface the scan pattern hit)", lo=0, lo_open=True),
        float_param("ballistic_min_span_s", 0.02, "s", "the fit stands for the track (instead of the Kalman state) once "
           "it holds 2 detections spanning this (3 after dropping inconsistent ones) ...", 0, 1),
        float_param("ballistic_max_chi2", 2.5, "-", "... and its χ² per degree of freedom is at most this (else its "
           "oldest detections are dropped)", lo=0, lo_open=True),
        float_param("ballistic_cv_margin", 9.0, "-", "a constant-velocity fit of the same points whose χ² is lower by "
           "more than this is taken instead (no gravity: a stick's fragment, a hand)", lo=0),
        float_param("bounce_pos_sigma_m", 0.05, "m", "after a bounce the fit restarts from a prior at the contact: "
           "position σ ...", lo=0, lo_open=True),
        float_param("bounce_vel_sigma_m_s", 0.5, "m/s", "... and velocity σ (about (vx, vy, −e·vz))", lo=0, lo_open=True),
        float_param("bounce_min_speed_m_s", 0.5, "m/s", "a bounce slower than this ends the fit (the ball rolls: the "
           "Kalman state takes over)", lo=0),
        float_param("pole_window_s", 0.3, "s", "a pole's velocity is its reported end's position along its long axis "
           "fitted against time over this long", 0.02, 5),
        float_param("pole_tip_sigma_m", 0.05, "m", "σ of a pole end's position along its axis", lo=0, lo_open=True),
        float_param("pole_sigma_margin", 1.5, "σ", "a pole's speed along its axis under this many of its standard errors "
           "is reported as 0 (a held stick's end jitters along the shaft)", lo=0),
        float_param("pole_max_speed_m_s", 5.0, "m/s", "a pole's end that stepped along its axis since the last "
           "detection faster than this (+ 2 pole_tip_sigma_m) restarts its fit: the scan missed the tip, or found it "
           "again, and the jump is no poke (1-3 m/s)",
           lo=0, lo_open=True),
        float_param("pole_max_turn_deg", 20.0, "deg", "detections whose axis is turned more than this from the newest "
           "one's are left out of that fit", 0, 90),
    ],
)

register_constraints(
    ("lidar_tracking.ground_cut_m", "<", "lidar_tracking.roi_height_m"),
    ("lidar_tracking.radius_min_m", "<=", "lidar_tracking.radius_max_m"),
    ("lidar_tracking.dbscan_eps_m", "<", "lidar_tracking.max_cluster_size_m"),
)
