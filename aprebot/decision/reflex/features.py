"""What the learned reflex reads and how its output is decoded: one definition for the runtime
policy (:mod:`aprebot.decision.reflex.learned`) and its PPO training environment.

Observation (float32, :data:`N_OBS`), body frame B of the robot (x forward, y left, z up):

====  =========================================================================
0:3   obstacle position relative to the base, m, B (the engaged target's, predicted)
3:6   obstacle velocity relative to the base's, m/s, B
6     obstacle radius, m
7     threat T (Eq. 1, the fused one the tree sees)
8     β = g(T)
9     time to contact, s, clipped to 3 s
10:12 base velocity (vx, vy), m/s, B
12    base height above the floor − 0.3, m (odometry z; the floor is z = 0)
====  =========================================================================

Action (float32, :data:`N_ACTIONS`), one per engagement (a plan, made when the reflex first
triggers): seven scores — keep walking (the analytic sidestep through the walking policy), hop to
the analytic sidestep's side, hop to the other side, crouch, jump, back-off, dash — the highest wins; an intensity in [−1, 1] → [0, 1];
and the timing in [−1, 1] → the time to contact (the target's, as the tree sees it) at or below
which the skill starts, :data:`TIMING_RANGE_S`. Until then the robot keeps walking the analytic
sidestep.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from aprebot.core.skills import SkillCommand

__all__ = ["N_OBS", "N_ACTIONS", "CHOICES", "TIMING_RANGE_S", "ReflexPlan", "reflex_features", "decode_action",
           "resolve_skill"]

N_OBS = 13
#: What each of the first seven action scores stands for: (skill name or None, hop direction). A hop's
#: direction is relative: +1 to the side the analytic sidestep steps to (the side of the obstacle's
#: path the robot stands on), −1 across to the other; :func:`resolve_skill` makes it body left/right.
CHOICES: tuple[tuple[str | None, float], ...] = (
    (None, 0.0), ("hop", 1.0), ("hop", -1.0), ("crouch", 1.0), ("jump", 1.0), ("backoff", 1.0), ("dash", 1.0))
N_ACTIONS = len(CHOICES) + 2
TTC_CLIP_S = 3.0
#: The skill starts once the target's time to contact is at most this (s), low to high.
TIMING_RANGE_S = (0.05, 0.9)


@dataclass(frozen=True)
class ReflexPlan:
    """What the policy decided for one engagement: ``skill`` (None: keep walking) and the time
    to contact ``start_ttc_s`` (s) at or below which it starts."""

    skill: SkillCommand | None
    start_ttc_s: float


def reflex_features(robot_p, robot_v, robot_yaw: float, target_p, target_v, radius_m: float, threat: float,
                    beta: float, ttc_s: float, out: np.ndarray | None = None) -> np.ndarray:
    """The observation vector (see the module's table) from W-frame states (m, m/s, rad)."""
    o = np.zeros(N_OBS, dtype=np.float32) if out is None else out
    c, s = math.cos(robot_yaw), math.sin(robot_yaw)
    dx, dy, dz = (float(target_p[i]) - float(robot_p[i]) for i in range(3))
    vx, vy, vz = (float(target_v[i]) - float(robot_v[i]) for i in range(3))
    o[0], o[1], o[2] = c * dx + s * dy, -s * dx + c * dy, dz
    o[3], o[4], o[5] = c * vx + s * vy, -s * vx + c * vy, vz
    o[6] = radius_m
    o[7] = min(max(threat, 0.0), 10.0)
    o[8] = beta
    o[9] = min(max(ttc_s, 0.0), TTC_CLIP_S) if math.isfinite(ttc_s) else TTC_CLIP_S
    rvx, rvy = float(robot_v[0]), float(robot_v[1])
    o[10], o[11] = c * rvx + s * rvy, -s * rvx + c * rvy
    o[12] = float(robot_p[2]) - 0.3
    if not np.all(np.isfinite(o)):
        raise ValueError(f"reflex observation is not finite: {o.tolist()}")
    return o


def resolve_skill(skill: SkillCommand, sidestep_vy_body: float) -> SkillCommand:
    """A planned skill as the robot runs it: a hop's relative direction (+1 with the analytic
    sidestep, −1 against) made body left (+1) or right (−1) from the sidestep's lateral velocity
    ``sidestep_vy_body`` (m/s, body) at the tick it starts."""
    if skill.name != "hop":
        return skill
    side = 1.0 if sidestep_vy_body >= 0.0 else -1.0
    return SkillCommand("hop", skill.direction * side, skill.intensity)


def decode_action(action) -> ReflexPlan:
    """The plan the action asks for (see the module's table)."""
    a = np.asarray(action, dtype=float).reshape(-1)
    if a.shape[0] != N_ACTIONS or not np.all(np.isfinite(a)):
        raise ValueError(f"reflex action must be {N_ACTIONS} finite numbers, got {a.tolist()}")
    n = len(CHOICES)
    k = int(np.argmax(a[:n]))
    unit = [min(max(0.5 * (float(x) + 1.0), 0.0), 1.0) for x in a[n:n + 2]]
    lo, hi = TIMING_RANGE_S
    start_ttc = lo + (hi - lo) * unit[1]
    name, direction = CHOICES[k]
    if name is None:
        return ReflexPlan(None, start_ttc)
    return ReflexPlan(SkillCommand(name, direction, unit[0]), start_ttc)
