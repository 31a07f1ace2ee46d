"""``aprebot train reflex --teacher planned`` (quick): the planner's decisions in the reflex
environment become labelled samples, the chooser learns them and is exported in the layout the
runtime's learned reflex loads; a second run resumes from the collected samples."""

from __future__ import annotations

import json

import numpy as np
import pytest

from aprebot.core.messages import RobotState, Target
from aprebot.decision.reflex.analytic import AnalyticSidestepReflex
from aprebot.decision.reflex.base import ReflexObservation
from aprebot.decision.reflex.features import CHOICES, TIMING_RANGE_S
from aprebot.decision.reflex.learned import LearnedReflex
from aprebot.train.reflex.distill import _label, distill_reflex
from aprebot.train.settings import DistillSettings
from aprebot.core.skills import SkillCommand


def test_labels_make_a_hop_relative_to_the_sidestep():
    assert _label(None, 0.3, 0.5) == (0, 0.5, 0.5)
    k, a, t = _label(SkillCommand("hop", -1.0, 0.8), -0.4, TIMING_RANGE_S[0])  # right, with a rightward sidestep
    assert CHOICES[k] == ("hop", 1.0) and a == 0.8 and t == 0.0
    k, _, _ = _label(SkillCommand("hop", 1.0, 1.0), -0.4, 0.5)  # left, against it
    assert CHOICES[k] == ("hop", -1.0)
    assert CHOICES[_label(SkillCommand("dash"), 0.0, 9.0)[0]] == ("dash", 1.0)


@pytest.mark.integration
def test_the_distilled_chooser_loads_and_plans(tmp_path):
    cfg = DistillSettings(seed=1, episodes=12, epochs=3, workers=1)
    card = distill_reflex(tmp_path / "run", cfg, model_path=tmp_path / "reflex.onnx", command="test")
    assert card["samples"] >= 4 and sum(card["teacher_choices"].values()) == card["samples"]
    assert json.loads((tmp_path / "reflex.json").read_text())["sha256"] == card["sha256"]
    reflex = LearnedReflex(tmp_path / "reflex.onnx", AnalyticSidestepReflex(1.0, 0.3))
    assert reflex.loaded
    p, v = np.array([3.0, 0.0, 0.3]), np.array([-6.0, 0.0, 0.0])
    tg = Target(1, p, v, 0.1, "ball", True, 1.0, 1.0, 1.0, 0.4, 0.0, 3.0)
    act = reflex.act(ReflexObservation(0.0, RobotState.at_rest(), tg, 1.0))
    assert reflex.plan is not None and np.all(np.isfinite(act.v_body))
    again = distill_reflex(tmp_path / "run", cfg, model_path=tmp_path / "reflex2.onnx", command="test")
    assert again["samples"] == card["samples"]  # the samples were not collected again
