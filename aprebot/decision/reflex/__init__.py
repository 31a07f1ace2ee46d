"""Reflex policies behind one interface: the model-predictive planner (the default), the analytic
sidestep, the learned skill chooser and the fixed-skill references.

A reflex policy maps the robot state, the engaged target and β = g(T) to a fast evasive
command (body-frame planar velocity, m/s; heading stays with the tree's yaw branch, so the
camera keeps the target) at an intensity of its own choosing; the ``BetaBlend`` decorator
weighs it by β once (:mod:`aprebot.decision.reflex.base`). The tree's ``ReflexEvade`` leaf
takes any policy registered in :data:`REFLEX_POLICIES` by name.
"""

from __future__ import annotations

from typing import Callable

from aprebot.decision.reflex.analytic import AnalyticSidestepReflex
from aprebot.decision.reflex.base import ReflexAction, ReflexObservation, ReflexPolicy
from aprebot.decision.reflex.learned import SKILLS, FixedSkillReflex, LearnedReflex
from aprebot.decision.reflex.planner import PlannedReflex

__all__ = ["ReflexObservation", "ReflexAction", "ReflexPolicy", "AnalyticSidestepReflex", "LearnedReflex",
           "FixedSkillReflex", "PlannedReflex", "REFLEX_POLICIES", "POLICY_KEYS"]

#: The ``reflex`` keys the policies below read from the config they are built with: the tree's
#: ``ReflexEvade`` declares each as a parameter of its own (the key its default) and builds its
#: policy with the values the tree gives.
POLICY_KEYS = ("trigger_beta", "max_speed_m_s", "away_fraction", "static_speed_m_s", "learned_model",
               "motion_table", "plan_margin_m", "plan_commit_lead_s", "plan_tie_m", "plan_horizon_s",
               "plan_max_start_s", "plan_max_fall_share", "plan_poke_reach_m", "plan_bounce_restitution",
               "plan_velocity_sigma_m_s")


def _analytic(cfg) -> AnalyticSidestepReflex:
    return AnalyticSidestepReflex(cfg.get("reflex.max_speed_m_s"), cfg.get("reflex.away_fraction"),
                                  cfg.get("reflex.static_speed_m_s"))


#: Reflex policies by the name a tree or config gives: factories taking the validated Config.
REFLEX_POLICIES: dict[str, Callable[[object], ReflexPolicy]] = {
    "analytic_sidestep": _analytic,
    "planned": lambda cfg: PlannedReflex(_analytic(cfg), cfg.reflex),
    "learned": lambda cfg: LearnedReflex(cfg.get("reflex.learned_model"), _analytic(cfg),
                                         cfg.get("reflex.trigger_beta")),
}
REFLEX_POLICIES.update({
    f"fixed_{skill}": (lambda skill: lambda cfg: FixedSkillReflex(skill, _analytic(cfg), cfg.get("reflex.trigger_beta")))(skill)
    for skill in SKILLS})
