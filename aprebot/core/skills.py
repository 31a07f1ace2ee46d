"""The evasive-skill command a reflex sends: which skill (:data:`SKILLS`), its direction and
intensity. The Go2's joint tables that play it are :mod:`aprebot.robot.skill_tables`."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["SKILLS", "SkillCommand", "SkillError"]

#: The skills a reflex can ask for.
SKILLS = ("hop", "crouch", "jump", "backoff", "dash")


class SkillError(ValueError):
    """A skill command names an unknown skill or carries a bad parameter."""


@dataclass(frozen=True)
class SkillCommand:
    """A request to run one evasive skill now: ``name`` in :data:`SKILLS`, ``direction`` (hop:
    +1 left, −1 right; ignored by the others: the dash goes forward, the back-off back) and ``intensity`` in [0, 1]. Its duration is the
    skill's own (:attr:`SkillPlan.duration_s`). Refuses an unknown name or a non-finite or
    out-of-range parameter (:class:`SkillError` naming the value)."""

    name: str
    direction: float = 1.0
    intensity: float = 1.0

    def __post_init__(self) -> None:
        if self.name not in SKILLS:
            raise SkillError(f"unknown skill {self.name!r} (known: {', '.join(SKILLS)})")
        if not (math.isfinite(self.direction) and -1.0 <= self.direction <= 1.0):
            raise SkillError(f"skill {self.name}: direction must be in [-1, 1], got {self.direction!r}")
        if not (math.isfinite(self.intensity) and 0.0 <= self.intensity <= 1.0):
            raise SkillError(f"skill {self.name}: intensity must be in [0, 1], got {self.intensity!r}")
