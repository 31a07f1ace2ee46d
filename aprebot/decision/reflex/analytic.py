"""The analytic reflex (not learned): a sidestep off the obstacle's path at ``max_speed_m_s``."""

from __future__ import annotations

import math

from aprebot.core.transforms import world_to_body
from aprebot.decision.reflex.base import ReflexAction, ReflexObservation

__all__ = ["AnalyticSidestepReflex"]


class AnalyticSidestepReflex:
    """Analytic reflex (not learned): a fast sidestep off the obstacle's path.

    The step is perpendicular to the obstacle's relative velocity, to the side the robot
    already stands on (left of the path when it is dead ahead), with a share ``away_fraction``
    directed straight away from the obstacle; its speed is ``max_speed_m_s`` (intensity 1: a
    reflex step is a full step). β = g(T) weighs it in the blend, once; it does not scale it here.
    A slow or static obstacle (relative speed under ``static_speed_m_s``, default 0.1 m/s) is
    stepped away from directly.
    """

    name = "analytic_sidestep"

    def __init__(self, max_speed_m_s: float, away_fraction: float, static_speed_m_s: float = 0.1):
        self.max_speed_m_s = float(max_speed_m_s)
        self.away_fraction = float(away_fraction)
        self.static_speed_m_s = float(static_speed_m_s)

    def reset(self) -> None:
        pass

    def act(self, obs: ReflexObservation) -> ReflexAction:
        target, robot = obs.target, obs.robot
        # planar geometry in W, on floats (this runs every tick)
        dx, dy = float(target.p[0] - robot.p[0]), float(target.p[1] - robot.p[1])  # robot -> obstacle
        dist = math.hypot(dx, dy)
        if dist > 1e-6:
            ax, ay = -dx / dist, -dy / dist
        else:
            ax, ay = -math.cos(robot.yaw), -math.sin(robot.yaw)
        vx, vy = float(target.v[0] - robot.v[0]), float(target.v[1] - robot.v[1])
        speed_rel = math.hypot(vx, vy)
        if speed_rel < self.static_speed_m_s:
            ux, uy = ax, ay
        else:
            px, py = vx / speed_rel, vy / speed_rel  # the obstacle's path direction
            along = -dx * px - dy * py
            ox, oy = -dx - along * px, -dy - along * py  # from the obstacle's path to the robot
            norm = math.hypot(ox, oy)
            sx, sy = (ox / norm, oy / norm) if norm > 1e-3 else (-py, px)
            a = self.away_fraction
            ux, uy = (1.0 - a) * sx + a * ax, (1.0 - a) * sy + a * ay
            n = max(math.hypot(ux, uy), 1e-9)
            ux, uy = ux / n, uy / n
        speed = self.max_speed_m_s
        return ReflexAction(world_to_body((ux * speed, uy * speed), robot.yaw), 1.0)
