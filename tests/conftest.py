"""Shared helpers: the default config, controllers on shipped trees, scripted frames."""

from __future__ import annotations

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

pytest_plugins = ["pytester"]  # tests/test_rendering_rule.py runs pytest on a generated test

ROOT = Path(__file__).resolve().parents[1]
TREES = ROOT / "trees"
DEFAULT_TREE = TREES / "aprebot.yaml"


@pytest.fixture(scope="session")
def cfg():
    return load_config()


@pytest.fixture(autouse=True)
def _default_logging():
    """Every test starts with the default logging (warning level, text on stderr): a command run
    with ``--log-level error`` in one test must not silence the log another test reads."""
    from aprebot.core.log import configure_logging

    configure_logging()
    yield


def tracks(*rows) -> TrackSet:
    """TrackSet from (id, p, v, r) rows."""
    if not rows:
        return TrackSet.empty()
    ids, p, v, r = zip(*rows)
    return TrackSet.from_arrays(ids, p, v, r)


def frame(t=0.0, robot=None, lidar=(), camera=()) -> Perception:
    return Perception(t, robot or RobotState.at_rest(), tracks(*lidar), tracks(*camera))


def controller(tree=DEFAULT_TREE, sets=()):
    return Controller(tree, load_config(sets=list(sets)))


@pytest.fixture
def make_controller():
    return controller


# ---------------------------------------------------------------- rendering: one rule
#
# A test that needs an OpenGL context (the RGB-D camera, the detector renders, videos) takes the
# ``gl`` fixture. Where no context can be made, it skips with the reason and the packages to
# install; under CI=true it FAILS instead, so a CI without rendering never goes green with the
# camera path untested. A test that meets the simulator's "no OpenGL context" error without the
# fixture gets the same treatment (pytest_runtest_makereport below).

def on_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def no_gl(message: str) -> None:
    """Skip (locally) or fail (under CI=true) a test that cannot render, with ``message``."""
    if on_ci():
        pytest.fail(f"CI=true and no OpenGL rendering, so the camera path would go untested: {message}",
                    pytrace=False)
    pytest.skip(f"no OpenGL rendering: {message}")


@pytest.fixture(scope="session")
def gl():
    from aprebot_sim.sensors.camera import gl_available

    ok, message = gl_available()
    if not ok:
        no_gl(message)
    return message


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    if call.excinfo is None or rep.outcome != "failed" or on_ci():
        return
    from aprebot.robot.interface import RobotError

    exc = call.excinfo.value
    if isinstance(exc, RobotError) and "could not open an OpenGL context" in str(exc):  # opengl_error's text
        rep.outcome = "skipped"
        rep.longrepr = (str(item.path), item.location[1] or 0, f"Skipped: no OpenGL rendering: {exc}")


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
