"""Scripted closed-loop rehearsal of the decision layer, with no simulator.

A point robot integrates the controller's commands (body-frame velocity, yaw rate) exactly;
scripted obstacles move at constant velocity (optionally accelerating at a set time); an ideal
forward camera reports the obstacles inside its field of view under their LiDAR ids. This
exercises decision branches end to end (tests, ``aprebot demo``) — it is not a physics model:
the MuJoCo world lives in ``sim/``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from aprebot.core.codec import frame_to_json
from aprebot.core.messages import Decision, Perception, RobotState, TrackSet
from aprebot.core.physics import CONTROL_PERIOD_S

__all__ = ["ScriptedObstacle", "IdealCamera", "Rehearsal", "Step", "SCENARIOS", "write_jsonl"]


@dataclass
class ScriptedObstacle:
    """An obstacle with id, start position ``p`` (m), velocity ``v`` (m/s, W) and radius ``r`` (m).

    From ``t_accel`` s on its velocity is scaled by ``accel_factor`` (a sudden acceleration).
    """

    id: int
    p: tuple[float, float, float]
    v: tuple[float, float, float]
    r: float = 0.3
    label: str = ""
    t_accel: float | None = None
    accel_factor: float = 1.0

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        p0, v0 = np.asarray(self.p, float), np.asarray(self.v, float)
        if self.t_accel is None or t <= self.t_accel:
            return p0 + v0 * t, v0
        v1 = v0 * self.accel_factor
        return p0 + v0 * self.t_accel + v1 * (t - self.t_accel), v1


@dataclass(frozen=True)
class IdealCamera:
    """A forward camera that sees an obstacle within ±``hfov_rad``/2 of the heading and ``range_m``."""

    hfov_rad: float = math.radians(69.0)
    range_m: float = 8.0

    def sees(self, robot: RobotState, p: np.ndarray) -> bool:
        dx, dy = p[0] - robot.p[0], p[1] - robot.p[1]
        bearing = math.atan2(dy, dx) - robot.yaw
        bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
        return abs(bearing) <= self.hfov_rad / 2 and math.hypot(dx, dy) <= self.range_m


@dataclass
class Step:
    """One rehearsal tick: the frame the controller saw, its decision, and the true clearance (m)."""

    frame: Perception
    decision: Decision
    clearance_m: dict[int, float]


@dataclass
class Rehearsal:
    """Closed loop: controller ↔ point robot ↔ scripted obstacles, at ``dt`` s per tick."""

    obstacles: list[ScriptedObstacle]
    robot: RobotState = field(default_factory=RobotState.at_rest)
    camera: IdealCamera | None = field(default_factory=IdealCamera)
    dt: float = CONTROL_PERIOD_S

    def frame(self, t: float) -> Perception:
        states = [o.state(t) for o in self.obstacles]
        lidar = TrackSet.from_arrays(
            [o.id for o in self.obstacles], [s[0] for s in states], [s[1] for s in states],
            [o.r for o in self.obstacles], [o.label for o in self.obstacles],
        ) if self.obstacles else TrackSet.empty()
        camera = TrackSet.empty()
        if self.camera is not None and self.obstacles:
            seen = np.array([self.camera.sees(self.robot, s[0]) for s in states])
            camera = lidar.select(seen)
        return Perception(t, self.robot, lidar, camera)

    def advance(self, d: Decision) -> None:
        """Integrate the command exactly for one tick (body velocity rotated into W)."""
        c, s = math.cos(self.robot.yaw), math.sin(self.robot.yaw)
        vx, vy = float(d.v_cmd[0]), float(d.v_cmd[1])
        v = np.array([c * vx - s * vy, s * vx + c * vy, 0.0])
        self.robot = RobotState(self.robot.p + v * self.dt, v, self.robot.yaw + d.yaw_rate * self.dt)

    def run(self, controller, duration_s: float) -> list[Step]:
        steps = []
        for k in range(int(round(duration_s / self.dt))):
            t = k * self.dt
            frame = self.frame(t)
            d = controller.step(frame)
            clearance = {
                o.id: float(np.linalg.norm((o.state(t)[0] - self.robot.p)[:2])) for o in self.obstacles
            }
            steps.append(Step(frame, d, clearance))
            self.advance(d)
        return steps


def _toward_origin(bearing_deg: float, dist_m: float, speed_m_s: float, z: float, miss_m: float = 0.0):
    """Start position and velocity of an obstacle approaching the origin from ``bearing_deg``."""
    b = math.radians(bearing_deg)
    u = np.array([math.cos(b), math.sin(b)])
    lateral = np.array([-u[1], u[0]]) * miss_m
    p = u * dist_m + lateral
    v = -u * speed_m_s
    return (float(p[0]), float(p[1]), z), (float(v[0]), float(v[1]), 0.0)


def _scenario(*specs) -> list[ScriptedObstacle]:
    out = []
    for i, (label, bearing, dist, speed, z, r, extra) in enumerate(specs, start=1):
        p, v = _toward_origin(bearing, dist, speed, z)
        out.append(ScriptedObstacle(i, p, v, r, label, **extra))
    return out


#: Named scripted scenarios: (description, obstacle factory, duration s).
SCENARIOS = {
    "empty": ("nothing around", lambda: [], 2.0),
    "rear_walker": (
        "a person walks up from behind at 0.6 m/s",
        lambda: _scenario(("human", 180.0, 5.0, 0.6, 0.9, 0.3, {})),
        6.0,
    ),
    "side_ball": (
        "a ball thrown from the left at 6 m/s",
        lambda: _scenario(("ball", 90.0, 6.0, 6.0, 0.3, 0.12, {})),
        1.5,
    ),
    "front_sprinter": (
        "a person ahead walks toward the robot and suddenly sprints",
        lambda: _scenario(("human", 0.0, 6.0, 0.8, 0.9, 0.3, {"t_accel": 1.5, "accel_factor": 3.5})),
        4.0,
    ),
    "static_close": (
        "a person standing still 0.9 m to the right",
        lambda: _scenario(("human", -90.0, 0.9, 0.0, 0.9, 0.3, {})),
        2.0,
    ),
    "two_threats": (
        "a slow walker ahead while a ball comes from behind",
        lambda: _scenario(
            ("human", 20.0, 4.0, 0.5, 0.9, 0.3, {}),
            ("ball", 200.0, 7.0, 5.0, 0.4, 0.12, {}),
        ),
        2.0,
    ),
}


def write_jsonl(steps: list[Step], path) -> None:
    """Write the frames of a rehearsal as a replay input file."""
    with open(path, "w", encoding="utf-8") as f:
        for s in steps:
            f.write(json.dumps(frame_to_json(s.frame)) + "\n")
