"""Blackboard key names, one writer each (relative to a controller's namespace).

Perception adapters write the ``perception/`` keys at the top of the tree; assessment nodes write
``assessment/``; decision leaves write their own ``command/`` proposals and the decorators write
the final command. Values are the dataclasses of :mod:`aprebot.core.messages` (world frame unless
named) or floats.
"""

TIME = "perception/t"  # float, s: the injected clock at this tick
ROBOT = "perception/robot"  # RobotState: p, v (world, m, m/s), yaw (rad)
LIDAR_TRACKS = "perception/lidar_tracks"  # TrackSet from the LiDAR pipeline (world)
CAMERA_TRACKS = "perception/camera_tracks"  # TrackSet from the camera, ids of the LiDAR tracks they refine
STATIC_XY = "perception/static_xy"  # ndarray (m, 2), m, world: static occupied cells near the robot
SKILL_ACTIVE = "perception/skill_active"  # bool: an evasive skill owns the robot's legs at this tick
SKILLS_AVAILABLE = "perception/skills_available"  # bool: the robot plays evasive skills at all

THREATS = "assessment/threats"  # ThreatTable: T^L, TTC per LiDAR track; T^C per camera track
TARGET_CANDIDATE = "assessment/target_candidate"  # int | None: most threatening track this tick
TARGET_ID = "assessment/target_id"  # int | None: the engaged target after switching hysteresis
TARGET = "assessment/target"  # Target | None: fused state and threat of the engaged target

YAW_REQUEST = "command/yaw_request"  # float, rad/s (+ CCW): heading leaf's request, before saturation
YAW_RATE = "command/yaw_rate"  # float, rad/s: saturated yaw-rate command
NAV_CMD = "command/nav"  # ndarray (2,), m/s, body frame: navigation (retreat) command
REFLEX_CMD = "command/reflex"  # ndarray (2,), m/s, body frame: reflex command
BETA = "command/beta"  # float in [0, 1]: blend weight of the reflex, β = g(T)
V_CMD = "command/v_cmd"  # ndarray (2,), m/s, body frame: blended planar velocity command
REFLEX_SKILL = "command/skill"  # SkillCommand | None (body frame): the evasive skill to start this tick
REFLEX_PLAN = "command/reflex_plan"  # dict | None: a planning reflex's candidates, clearances (m) and choice
