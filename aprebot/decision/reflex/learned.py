"""The learned reflex: a PPO policy (``aprebot train reflex``) choosing when to start which
evasive skill, run with onnxruntime (no torch at run time).

When the reflex first triggers on a target (β ≥ ``reflex.trigger_beta``), the policy reads
:func:`~aprebot.decision.reflex.features.reflex_features` of it once and makes a plan: keep
walking, or a skill (hop left/right, crouch, jump, back-off) with an intensity, started once the
target's time to contact is at most the plan's ``start_ttc_s``. Until then — and always, for the
velocity — it walks the analytic sidestep, which the ``BetaBlend`` weighs by β. The skill is
asked for once per target (``ReflexEvade`` resets the policy when the target changes); a running
skill owns the legs until it ends. A missing or unusable model is logged once and the policy
walks the analytic sidestep, asking for no skill.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.model_hash import check_model_hash
from aprebot.core.skills import SKILLS, SkillCommand
from aprebot.decision.reflex.analytic import AnalyticSidestepReflex
from aprebot.decision.reflex.base import ReflexAction, ReflexObservation
from aprebot.decision.reflex.features import N_ACTIONS, N_OBS, ReflexPlan, decode_action, reflex_features, resolve_skill

__all__ = ["PlanOnceReflex", "LearnedReflex", "FixedSkillReflex", "ReflexModelError", "builtin_reflex_path",
           "FEATURES_VERSION", "SKILLS"]

#: The observation layout the shipped model was trained on (aprebot.train.reflex.ppo writes it).
FEATURES_VERSION = 4
LOG = get_logger("aprebot.reflex")


class ReflexModelError(RuntimeError):
    """The reflex model file is missing, unreadable or made for other features."""


def builtin_reflex_path() -> Path:
    """``aprebot/models/reflex.onnx`` (shipped with the package)."""
    return Path(__file__).resolve().parents[2] / "models" / "reflex.onnx"


def _load(path: Path):
    import onnxruntime as ort

    if not path.is_file():
        raise ReflexModelError(f"{path}: no such reflex model (make it with `aprebot train reflex`)")
    # the card's sha256 (reflex.json beside it): a damaged model falls back to the analytic sidestep
    check_model_hash(path, ReflexModelError, required=path == builtin_reflex_path())
    try:
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        sess = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own types for a corrupt file
        raise ReflexModelError(f"{path}: not a readable ONNX model ({exc})") from exc
    try:  # metadata strings that are not UTF-8, a card that is not JSON: a damaged file
        meta = sess.get_modelmeta().custom_metadata_map
        card = json.loads(meta.get("card", "{}") or "{}")
    except (ValueError, RecursionError) as exc:
        raise ReflexModelError(f"{path}: unreadable model metadata ({type(exc).__name__})") from None
    found = (meta.get("features_version"), meta.get("n_obs"), meta.get("n_actions"))
    want = (str(FEATURES_VERSION), str(N_OBS), str(N_ACTIONS))
    if found != want:
        raise ReflexModelError(f"{path}: made for features version/obs/actions {found}, this runtime reads {want}")
    return sess, card if isinstance(card, dict) else {}


class PlanOnceReflex:
    """A reflex that plans once per target (:class:`ReflexPlan`: a skill, or none, and the time to
    contact at which it starts) and otherwise walks the analytic sidestep; subclasses decide."""

    name = "plan_once"

    def __init__(self, analytic: AnalyticSidestepReflex, trigger_beta: float = 0.3):
        self.analytic = analytic
        self.trigger_beta = float(trigger_beta)
        #: Skills asked for since construction, by name.
        self.requested: dict[str, int] = {}
        #: The plan for the current target (None before the reflex triggered on it).
        self.plan: ReflexPlan | None = None
        self._asked = False

    @property
    def loaded(self) -> bool:
        """Whether the policy can plan (False: it only walks)."""
        return True

    def reset(self) -> None:
        """A new target: forget the plan."""
        self.analytic.reset()
        self.plan = None
        self._asked = False

    def decide(self, obs: ReflexObservation) -> ReflexPlan:
        raise NotImplementedError

    def act(self, obs: ReflexObservation) -> ReflexAction:
        walk = self.analytic.act(obs)
        if not self.loaded or obs.beta < self.trigger_beta:
            return walk
        if self.plan is None:
            self.plan = self.decide(obs)
        skill = self.plan.skill
        if skill is None or self._asked or obs.skill_active or not obs.target.ttc_s <= self.plan.start_ttc_s:
            return walk
        self._asked = True
        skill = resolve_skill(skill, float(walk.v_body[1]))
        self.requested[skill.name] = self.requested.get(skill.name, 0) + 1
        return ReflexAction(walk.v_body, skill.intensity, skill=skill)


class LearnedReflex(PlanOnceReflex):
    """The learned reflex policy (registered as ``learned``)."""

    name = "learned"

    def __init__(self, model: str | Path, analytic: AnalyticSidestepReflex, trigger_beta: float = 0.3):
        super().__init__(analytic, trigger_beta)
        path = builtin_reflex_path() if str(model) == "builtin" else Path(model)
        self.path = path
        self.card: dict = {}
        try:
            self._sess, self.card = _load(path)
        except ReflexModelError as exc:
            LOG.warning("reflex_model_fallback", path=str(path), reason=str(exc),
                        action="walking the analytic sidestep, no skills")
            self._sess = None
        self._obs = np.zeros((1, N_OBS), dtype=np.float32)

    @property
    def loaded(self) -> bool:
        return self._sess is not None

    def decide(self, obs: ReflexObservation) -> ReflexPlan:
        """The policy's plan for this observation (one ONNX call)."""
        r, t = obs.robot, obs.target
        reflex_features(r.p, r.v, r.yaw, t.p, t.v, t.r, t.threat, obs.beta, t.ttc_s, out=self._obs[0])
        return decode_action(self._sess.run(None, {"obs": self._obs})[0][0])


class FixedSkillReflex(PlanOnceReflex):
    """Not learned: the same plan every engagement — walk the analytic sidestep, then ``skill``
    once the target's time to contact is at most ``start_ttc_s`` (registered as ``fixed_hop``,
    ``fixed_crouch``, ``fixed_jump``, ``fixed_backoff``: references for the dodge bench and a way
    to film a skill in a mission). A hop goes to the side the analytic sidestep steps to."""

    def __init__(self, skill: str, analytic: AnalyticSidestepReflex, trigger_beta: float = 0.3,
                 start_ttc_s: float = 0.35):
        super().__init__(analytic, trigger_beta)
        if skill not in SKILLS:
            raise ValueError(f"unknown skill {skill!r} (known: {', '.join(SKILLS)})")
        self.name = f"fixed_{skill}"
        self.skill_name = skill
        self.start_ttc_s = float(start_ttc_s)

    def decide(self, obs: ReflexObservation) -> ReflexPlan:
        return ReflexPlan(SkillCommand(self.skill_name, 1.0, 1.0), self.start_ttc_s)
