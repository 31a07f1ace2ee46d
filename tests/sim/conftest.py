"""Fixtures for the simulator's tests (tests/conftest.py's apply here too)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def make_trial():
    """``make_trial(*obstacles, seed=0, duration_s=5.0)``: a trial of these obstacles around the
    robot standing at the world origin facing +x, the first obstacle the primary (labelled front,
    bearing 0 rad), nothing sampled."""
    from aprebot_sim.scenarios.catalog import RobotStart, Trial

    def make(*obstacles, seed: int = 0, duration_s: float = 5.0) -> Trial:
        return Trial("test", seed, duration_s, RobotStart(0.0, 0.0, 0.0), list(obstacles), obstacles[0].id, "front",
                     0.0, {o.id: {} for o in obstacles})

    return make
