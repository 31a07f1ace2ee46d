"""Shared helpers: the default config, controllers on shipped trees, scripted frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.controller import Controller
from aprebot.messages import Perception, RobotState, TrackSet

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
