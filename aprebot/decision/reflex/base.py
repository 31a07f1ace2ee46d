"""The reflex interface: what a reflex policy reads (:class:`ReflexObservation`) and returns
(:class:`ReflexAction`).

Intensity. The paper scales the reflex's reward terms by g(T) and blends its action by
β = g(T): a = (1 − β)·a_nav + β·a_reflex (the ``BetaBlend`` decorator). β is applied there,
once. A policy returns the full command it wants at this tick, ``v_body``, at an intensity it
chooses itself (``intensity``, the share of its own speed limit, in [0, 1]); it must not scale
its command by β again (that would make the reflex's share β²). β is in the observation as a
policy input (a learned policy is trained with g(T)-scaled rewards and may condition on it), not
as a gain the policy is expected to apply.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from aprebot.core.messages import RobotState, Target
from aprebot.core.skills import SkillCommand

__all__ = ["ReflexObservation", "ReflexAction", "ReflexPolicy"]


@dataclass(frozen=True)
class ReflexObservation:
    """Input of a reflex policy at one tick (W frame; β in [0, 1], an input, not a gain);
    ``skill_active``: a skill (:mod:`aprebot.core.skills`) owns the robot's legs now, so a skill
    asked for this tick would not start."""

    t: float
    robot: RobotState
    target: Target
    beta: float
    skill_active: bool = False
    #: The robot plays skills at all (False: velocity commands only; a skill asked for is dropped).
    skills_available: bool = True


@dataclass(frozen=True)
class ReflexAction:
    """Reflex command: ``v_body`` (vx, vy) m/s in the body frame, the full command the policy
    wants (the blend weighs it by β; nothing else scales it); ``intensity`` in [0, 1], the share
    of the policy's own speed limit it chose (for logs and tests); ``skill``, the evasive skill
    (:class:`aprebot.core.skills.SkillCommand`, body frame) the policy wants started now, or
    None. ``v_body`` is still what the blend weighs, skill or not: the ``ReflexEvade`` leaf passes
    the skill on only once β ≥ its trigger and while no skill runs, and a started skill owns the
    legs until it ends. Refuses a non-finite command or an intensity outside [0, 1] (ValueError
    naming the value)."""

    v_body: np.ndarray
    intensity: float = 1.0
    skill: SkillCommand | None = None
    #: What a planning policy saw and chose this tick (JSON-ready: mode, choice, clearances m),
    #: for the log, the recorder and the views; None for a policy that does not plan per tick.
    plan: dict | None = None

    def __post_init__(self) -> None:
        v = self.v_body
        if len(v) != 2 or not (math.isfinite(v[0]) and math.isfinite(v[1])):
            raise ValueError(f"reflex action v_body must be two finite numbers (m/s), got {v!r}")
        if not 0.0 <= self.intensity <= 1.0:  # NaN fails too
            raise ValueError(f"reflex action intensity must be in [0, 1], got {self.intensity!r}")


class ReflexPolicy(Protocol):
    """What the ``ReflexEvade`` leaf needs of a reflex policy."""

    name: str

    def reset(self) -> None:
        """Forget any internal state (a new engagement begins)."""

    def act(self, obs: ReflexObservation) -> ReflexAction:
        """The evasive command for this tick, at the policy's own intensity (not scaled by β)."""
