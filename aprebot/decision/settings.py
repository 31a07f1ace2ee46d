"""Config sections of the decision layer: threat (Eq. 1), β = g(T), target switching,
reorientation, retreat, the reflex, the fixed-TTC rule of the "w/o threat" ablation and the
sanity limits on perception inputs (``config/default.yaml``)."""

from __future__ import annotations

from aprebot.config.params import Param
from aprebot.config.schema import float_param, register_constraints, register_renamed, register_section

register_section(
    "threat",
    "threat level of a track, Eq. 1 with closing speed c = max(0, -v_rel·d) (docs/design.md §2)",
    [
        float_param("alpha", 0.5, "-", "weight of the closing-speed term against the proximity prior", 0, 1),
        float_param("gamma", 2.0, "-", "exponent of the proximity prior", lo=1),
        float_param("r_safe_m", 1.0, "m", "proximity radius of the prior", lo=0, lo_open=True),
        float_param("epsilon_m", 0.05, "m", "regulariser of the distance in Eq. 1", lo=0, lo_open=True),
        float_param("ttc_epsilon_m_s", 0.001, "m/s",
           "regulariser of the closing speed in TTC = d/(c+eps)", lo=0, lo_open=True),
    ],
)
register_section(
    "beta",
    "β = g(T): blend of navigation and reflex commands, a = (1-β)·a_nav + β·a_reflex",
    [
        Param("schedule", str, "smoothstep", "-", "shape of g between the thresholds",
              choices=("smoothstep", "linear")),
        float_param("threat_low", 0.25, "-", "threat at which β starts to rise from 0 (tuned in the simulator: see docs/decision.md)", lo=0),
        float_param("threat_high", 0.6, "-", "threat at which β reaches 1", lo=0, lo_open=True),
    ],
)
register_section(
    "target",
    "target selection and switching hysteresis",
    [
        float_param("engage_threat", 0.05, "-", "lowest LiDAR threat for a track to become the target", lo=0),
        float_param("release_threat", 0.03, "-",
           "the target is released when its threat falls below this", lo=0),
        Param("switch_ticks", int, 3, "ticks",
              "ticks a challenger must hold a higher threat before the target switches", 1, 1000),
        float_param("switch_margin", 0.1, "-",
           "relative margin the challenger's threat must exceed the target's by", lo=0),
    ],
)
register_section(
    "reorient",
    "active reorientation and camera tracking, ψ̇ = sat(k_ψ·[T^L_max − T^C]₊·wrap(φ − ψ))",
    [
        float_param("k_psi", 6.0, "rad/s per rad", "yaw-rate gain per unit threat gap", lo=0, lo_open=True),
        float_param("max_yaw_rate_rad_s", 2.0, "rad/s", "yaw-rate saturation", 0, 6, lo_open=True),
        float_param("track_gain_1_s", 1.5, "1/s",
           "gain keeping the target centred while the camera has it", lo=0),
        float_param("track_deadband_rad", 0.05, "rad",
           "bearing error under which tracking does not turn", lo=0),
        float_param("heading_gain_1_s", 2.0, "1/s", "constant heading gain used when reorientation ignores "
           "threat (w/o threat ablation)", lo=0, lo_open=True),
        float_param("turn_latch_rad", 0.3, "rad", "turn-direction latch near ±π: while |wrap(φ − ψ)| > π − this, "
           "a turn keeps the direction it took (0 turns off the latch)", 0, 1.5),
    ],
)
register_section(
    "retreat",
    "navigation-based retreat at speed k_r_min + (k_r_max − k_r_min)·g(T): radially, v ∝ (p_R − p_O)/‖·‖ (the "
    "paper's), or escaping the obstacle's path clear of static obstacles; a still obstacle only to a stand-off",
    [
        float_param("threat_on", 0.15, "-", "fused threat at which retreat engages", lo=0),
        float_param("threat_off", 0.10, "-", "fused threat under which an engaged retreat stops", lo=0),
        float_param("k_r_min_m_s", 0.3, "m/s", "retreat speed at β = 0", lo=0),
        float_param("k_r_max_m_s", 1.0, "m/s", "retreat speed at β = 1", lo=0),
        float_param("max_speed_m_s", 1.0, "m/s", "retreat speed limit", 0, 3, lo_open=True),
        Param("direction", str, "escape", "-", "radial: straight away from the obstacle (the paper's); escape: out of "
              "the obstacle's path to the side needing the least motion, blended with away as it slows, clear of "
              "static obstacles (aprebot/decision/escape.py)", choices=("radial", "escape")),
        float_param("standoff_m", 1.5, "m", "a still obstacle is backed off from only to this horizontal distance "
           "(robot to obstacle reference point), then the robot holds still (with the default Eq. 1 and β band a "
           "still obstacle at 1.5 m has T ≈ 0.21 < beta.threat_low, so the reflex is idle there too)", lo=0),
        float_param("standoff_hysteresis_m", 0.15, "m", "a robot holding at the stand-off retreats again only when the "
           "still obstacle comes this much nearer than standoff_m", lo=0),
        float_param("still_speed_m_s", 0.15, "m/s", "an obstacle slower than this (planar, W) is still: stand-off, "
           "and escaped straight away from", lo=0),
        float_param("moving_speed_m_s", 0.3, "m/s", "an obstacle faster than this is escaped from sideways only; in "
           "between, the side step is blended with away (smoothstep). 0.3, not 0.6: a person walking steadily at "
           "0.2-0.3 m/s was otherwise walked away from along their own path until the trial ended", lo=0,
           lo_open=True),
        float_param("horizon_s", 1.0, "s", "an escape direction is checked for static obstacles over horizon_s × "
           "the retreat speed", lo=0, lo_open=True),
        float_param("clearance_m", 0.15, "m", "kept between the robot's footprint and a static occupied cell", lo=0),
        float_param("candidate_step_rad", 0.2618, "rad", "spacing of the escape directions tried around the preferred "
           "one (15°)", 0.01, 3.1416),
        float_param("max_deviation_rad", 1.5708, "rad", "farthest an escape direction turns from the preferred one "
           "(90°), on each side of the obstacle's path", 0, 3.1416),
    ],
)
# the escape's static check uses the one robot radius
register_renamed("retreat.robot_radius_m", "robot.radius_m")
register_section(
    "reflex",
    "reflex evasion: the policy and its trigger",
    [
        Param("policy", str, "planned", "-",
              "reflex policy name (checked against the reflex registry): planned (model-predictive choice among the "
              "measured motions), analytic_sidestep, learned (the chooser distilled from planned), fixed_SKILL"),
        float_param("trigger_beta", 0.3, "-",
           "β at which the reflex counts as triggered (behaviour 'reflex')", 0, 1),
        float_param("max_speed_m_s", 1.0, "m/s",
           "reflex speed limit (the walking policy sidesteps at about 1 m/s)", 0, 3, lo_open=True),
        float_param("away_fraction", 0.3, "-", "share of the reflex step directed away from the obstacle "
           "rather than sideways", 0, 1),
        float_param("static_speed_m_s", 0.1, "m/s", "an obstacle moving slower than this relative to the robot is "
                    "stepped straight away from (its path has no direction)", 0, 5),
        Param("learned_model", str, "builtin", "-", "ONNX policy of the 'learned' reflex ('builtin': "
              "aprebot/models/reflex.onnx, made by `aprebot train reflex`; relative paths are from the working "
              "directory); a missing or unusable file is logged once and the learned reflex walks the analytic "
              "sidestep, asking for no skill"),
        Param("motion_table", str, "builtin", "-", "measured body trajectories the 'planned' reflex predicts "
              "clearances with ('builtin': aprebot/models/motions.npz, made by `aprebot train motions`); a missing or "
              "unusable file is logged once and the planned reflex walks the analytic sidestep"),
        float_param("plan_margin_m", 0.08, "m", "clearance a planned motion must keep from the target's predicted "
                    "path (its surface to the body's box)", 0, 1),
        float_param("plan_commit_lead_s", 0.04, "s", "the planner waits while some motion still clears by the margin "
                    "when started this much later; it commits once none would", 0, 1),
        float_param("plan_tie_m", 0.05, "m", "motions whose clearances lie within this of the best tie: the least "
                    "energy among them is chosen", 0, 1),
        float_param("plan_horizon_s", 1.6, "s", "how far ahead the planner predicts (at most; it stops past the "
                    "target's time to contact)", 0.2, 5),
        float_param("plan_max_start_s", 0.3, "s", "latest start from now the planner considers", 0, 1),
        float_param("plan_max_fall_share", 0.25, "-", "a motion that fell in more than this share of its measurements "
                    "from the robot's entry state is not a candidate", 0, 1),
        float_param("plan_poke_reach_m", 0.5, "m", "a stick's predicted tip stops this far past its closest approach "
                    "to the robot (it is held by someone: a poke has a reach)", 0, 5),
        float_param("plan_bounce_restitution", 0.6, "-", "restitution of a ball's predicted floor bounce", 0, 1),
        float_param("plan_velocity_sigma_m_s", 0.5, "m/s", "a motion's robust clearance is its clearance less how far "
                    "the paths predicted from the target's velocity ± this (along its horizontal direction, across it, "
                    "and for a ball vertically) stray from the perceived path; the planner waits only while a later "
                    "start clears robustly, and of the motions that clear takes the one that clears most robustly (a "
                    "young ball track's velocity is ~0.5 m/s off; 0: the perceived velocity alone)", 0, 3),
        float_param("horizon_s", 0.8, "s", "a fast engagement: while the target's time to contact is below this "
           "(or a skill owns the legs), reorientation and tracking turns yield to the reflex (YieldToReflex; a "
           "2 rad/s turn under a committed skill turns a dodge into a fall)", lo=0, lo_open=True),
    ],
)
register_section(
    "ttc_rule",
    "the fixed time-to-contact rule of the 'w/o threat' ablation",
    [
        float_param("engage_ttc_s", 5.0, "s", "TTC under which a track becomes the target", lo=0, lo_open=True),
        float_param("retreat_ttc_s", 3.0, "s", "TTC under which the robot retreats", lo=0, lo_open=True),
        float_param("retreat_off_ttc_s", 4.0, "s", "TTC over which an engaged retreat stops",
           lo=0, lo_open=True),
        float_param("reflex_ttc_s", 1.0, "s", "TTC under which the reflex takes over (β = 1)",
           lo=0, lo_open=True),
        float_param("retreat_speed_m_s", 0.5, "m/s", "fixed retreat speed", lo=0, lo_open=True),
    ],
)
register_section(
    "inputs",
    "sanity limits on perception inputs; bad tracks are dropped and logged",
    [
        float_param("max_track_speed_m_s", 30.0, "m/s", "tracks faster than this are treated as corrupt",
           lo=0, lo_open=True),
        float_param("max_track_range_m", 50.0, "m", "tracks farther than this are ignored",
           lo=0, lo_open=True),
    ],
)

register_constraints(
    ("beta.threat_low", "<", "beta.threat_high"),
    ("retreat.k_r_min_m_s", "<=", "retreat.k_r_max_m_s"),
    ("retreat.threat_off", "<=", "retreat.threat_on"),
    ("retreat.still_speed_m_s", "<", "retreat.moving_speed_m_s"),
    ("retreat.standoff_hysteresis_m", "<=", "retreat.standoff_m"),
    ("ttc_rule.retreat_ttc_s", "<=", "ttc_rule.retreat_off_ttc_s"),
    ("target.release_threat", "<=", "target.engage_threat"),
    ("ttc_rule.reflex_ttc_s", "<", "ttc_rule.retreat_ttc_s"),
    ("ttc_rule.retreat_ttc_s", "<=", "ttc_rule.engage_ttc_s"),
)
