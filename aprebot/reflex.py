"""Reflex policies behind one interface, and the analytic sidestep used until a learned one exists.

A reflex policy maps the robot state, the engaged target and β = g(T) to a fast evasive
command (body-frame planar velocity, m/s; heading stays with the tree's yaw branch, so the
camera keeps the target). The tree's ``ReflexEvade``
leaf takes any policy registered in :data:`REFLEX_POLICIES` by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from aprebot.messages import RobotState, Target

__all__ = [
    "ReflexObservation",
    "ReflexAction",
    "ReflexPolicy",
    "AnalyticSidestepReflex",
    "REFLEX_POLICIES",
    "world_to_body",
]


def world_to_body(v_xy_world: np.ndarray, yaw: float) -> np.ndarray:
    """Rotate a planar world-frame vector into the body frame of a robot at ``yaw`` (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    x, y = float(v_xy_world[0]), float(v_xy_world[1])
    return np.array([c * x + s * y, -s * x + c * y])


@dataclass(frozen=True)
class ReflexObservation:
    """Input of a reflex policy at one tick (W frame; β in [0, 1])."""

    t: float
    robot: RobotState
    target: Target
    beta: float


@dataclass(frozen=True)
class ReflexAction:
    """Reflex command: ``v_body`` (vx, vy) m/s in the body frame."""

    v_body: np.ndarray


class ReflexPolicy(Protocol):
    """What the ``ReflexEvade`` leaf needs of a reflex policy."""

    name: str

    def reset(self) -> None:
        """Forget any internal state (a new engagement begins)."""

    def act(self, obs: ReflexObservation) -> ReflexAction:
        """The evasive command for this tick."""


class AnalyticSidestepReflex:
    """Analytic reflex (not learned): a fast sidestep off the obstacle's path, scaled by g(T).

    The step is perpendicular to the obstacle's relative velocity, to the side the robot
    already stands on (left of the path when it is dead ahead), with a share ``away_fraction``
    directed straight away from the obstacle; its speed is ``max_speed_m_s·β``. A slow or static
    obstacle (relative speed < 0.1 m/s) is stepped away from directly.
    """

    name = "analytic_sidestep"

    def __init__(self, max_speed_m_s: float, away_fraction: float):
        self.max_speed_m_s = float(max_speed_m_s)
        self.away_fraction = float(away_fraction)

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
        if speed_rel < 0.1:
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
        speed = self.max_speed_m_s * min(max(float(obs.beta), 0.0), 1.0)
        return ReflexAction(world_to_body((ux * speed, uy * speed), robot.yaw))


#: Reflex policies by the name a tree or config gives: factories taking the validated Config.
REFLEX_POLICIES: dict[str, Callable[[object], ReflexPolicy]] = {
    "analytic_sidestep": lambda cfg: AnalyticSidestepReflex(
        cfg.get("reflex.max_speed_m_s"), cfg.get("reflex.away_fraction")
    ),
}
