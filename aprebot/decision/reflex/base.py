"""The reflex interface: what a reflex policy reads (:class:`ReflexObservation`) and returns
(:class:`ReflexAction`, a body-frame planar velocity, m/s)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from aprebot.core.messages import RobotState, Target

__all__ = ["ReflexObservation", "ReflexAction", "ReflexPolicy"]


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
