"""Shared helpers: the default config, controllers on shipped trees, scripted frames."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.decision.controller import Controller
from aprebot.core.messages import Perception, RobotState, TrackSet

pytest_plugins = ["pytester"]  # tests/test_rendering_rule.py runs pytest on a generated test

ROOT = Path(__file__).resolve().parents[1]
TREES = ROOT / "trees"
DEFAULT_TREE = TREES / "aprebot.yaml"


@pytest.fixture(scope="session")
def cfg():
    return load_config()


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
    from aprebot_sim.camera import gl_available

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
