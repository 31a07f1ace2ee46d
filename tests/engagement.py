"""A scripted engagement for the drawing tests: a ball 1 m out (0.1 m to the robot's left of
its path) flying at the robot at 5 m/s, tracked by the LiDAR and the camera, through the real
short-horizon predictor (constant velocity, ``prediction.latency_s`` 0.37 s, stopped at the
closest approach). Measured: ~1.0 m away; the forecast the tree acts on: ~0.1 m."""

from __future__ import annotations

import numpy as np

from aprebot.config import load_config
from aprebot.core.frames import Odometry, VelocityCommand
from aprebot.core.messages import Decision, Perception, RobotState, TrackSet
from aprebot.perception.predict.source import PredictingSource
from aprebot.robot.mission import MissionTick, target_view

BALL_ID = 7
SPEED_M_S = 5.0
#: Where the ball is at the last tick (W, m): 1 m ahead, 0.1 m left, at body height.
BALL_NOW = np.array([1.0, 0.1, 0.3])
MEASURED_M = float(np.hypot(1.0, 0.1))  # horizontal, robot base to ball centre
FORECAST_M = 0.1  # its closest approach: where the forecast stops
HORIZON_S = load_config().prediction.latency_s


class ScriptedSource:
    """A perception mode reporting the ball's true state every tick (LiDAR and camera tracks)."""

    name, oracle, needs_lidar, needs_camera = "scripted", False, False, False

    def __init__(self, t_end: float):
        self.t_end = t_end

    def update(self, t_s, odometry, lidar, rgbd) -> Perception:
        p = BALL_NOW + np.array([SPEED_M_S * (self.t_end - t_s), 0.0, 0.0])
        v = np.array([-SPEED_M_S, 0.0, 0.0])
        ball = TrackSet.from_arrays([BALL_ID], [p], [v], [0.11], ["sports ball"])
        return Perception(t_s, RobotState.at_rest(), ball, ball)

    def stats(self) -> dict:
        return {}

    def inspect(self) -> dict:
        return {}


def engagement_ticks(n: int = 5, dt: float = 0.02) -> list[MissionTick]:
    """``n`` MissionTicks of the engagement through a PredictingSource; the last has the ball at
    :data:`BALL_NOW`, engaged by the camera (target ``BALL_ID``), the reflex triggered."""
    t_end = (n - 1) * dt
    src = PredictingSource(ScriptedSource(t_end), None, load_config())
    out = []
    for k in range(n):
        t = k * dt
        odom = Odometry(t, np.array([0.0, 0.0, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
        frame = src.update(t, odom, None, None)
        decision = Decision(t, "reflex", BALL_ID, 0.9, 1.2, 0.8, 0.0, np.zeros(2),
                            reflex_plan={"mode": "commit", "choice": "hop_left", "clear_m": 0.12,
                                         "carry_on_m": -0.2, "candidates": {"hop_left": 0.12, "sidestep_left": 0.04}})
        out.append(MissionTick(k, t, odom, None, None, frame, decision, VelocityCommand(0.0, 0.0, 0.0), False, False,
                               None, target_view(frame, BALL_ID), src, None))
    return out
