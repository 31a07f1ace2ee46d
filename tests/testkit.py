"""What tests import by name (conftest.py holds the fixtures and hooks, which pytest finds by itself):
the shipped trees, controllers on them, scripted frames, the rendering rule's skip-or-fail and a
fake robot."""

from __future__ import annotations

import functools
import math
import os
from pathlib import Path

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.decision.controller import Controller
from aprebot.core.frames import CameraIntrinsics, Odometry, SensorRig, VelocityCommand
from aprebot.core.messages import Perception, RobotState, TrackSet
from aprebot.core.transforms import Transform
from aprebot.robot.interface import Robot

ROOT = Path(__file__).resolve().parents[1]
TREES = ROOT / "trees"
DEFAULT_TREE = TREES / "aprebot.yaml"


def tracks(*rows) -> TrackSet:
    """TrackSet from (id, p, v, r) rows."""
    if not rows:
        return TrackSet.empty()
    ids, p, v, r = zip(*rows)
    return TrackSet.from_arrays(ids, p, v, r)


def frame(t=0.0, robot=None, lidar=(), camera=()) -> Perception:
    return Perception(t, robot or RobotState.at_rest(), tracks(*lidar), tracks(*camera))


@functools.lru_cache(maxsize=None)
def _config(sets: tuple[str, ...]):
    """The config with these ``--set``s, loaded once (a Config is immutable)."""
    return load_config(sets=list(sets))


def controller(tree=DEFAULT_TREE, sets=()):
    return Controller(tree, _config(tuple(sets)))


def on_ci() -> bool:
    """Whether this run is CI's (``CI`` set to 1, true or yes): there a test that cannot render fails."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def no_gl(message: str) -> None:
    """Skip (locally) or fail (under CI=true) a test that cannot render, with ``message``."""
    if on_ci():
        pytest.fail(f"CI=true and no OpenGL rendering, so the camera path would go untested: {message}",
                    pytrace=False)
    pytest.skip(f"no OpenGL rendering: {message}")


class FakeRobot(Robot):
    """A robot standing at the origin whose odometry goes stale (frozen clock) from
    ``stale_from_s`` and non-finite from ``nan_from_s``; it records every command."""

    def __init__(self, stale_from_s: float = math.inf, nan_from_s: float = math.inf):
        self.k = 0
        self.stale_from_s, self.nan_from_s = stale_from_s, nan_from_s
        self.sent: list[VelocityCommand] = []
        self._rig = SensorRig(Transform(), Transform.mount(0.3, 0.0, 0.05, optical=True),
                              CameraIntrinsics.from_hfov(424, 240, math.radians(69.0)))

    @property
    def rig(self):
        return self._rig

    def now_s(self) -> float:
        return round(self.k * self.control_period_s, 9)

    def odometry(self) -> Odometry:
        t = self.now_s()
        p = np.array([0.0, 0.0, 0.3])
        if t >= self.nan_from_s - 1e-9:
            p = np.array([np.nan, 0.0, 0.3])
        return Odometry(min(t, self.stale_from_s), p, np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3),
                        np.zeros(3))

    def lidar(self):
        return None

    def rgbd(self):
        return None

    def send(self, command: VelocityCommand) -> None:
        self.sent.append(command)

    def wait_tick(self) -> None:
        self.k += 1
