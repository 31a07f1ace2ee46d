"""The learned reflex's runtime side: its observation, its action decoding, the ONNX policy
(a hand-made model here, so the test needs no training) and its fallbacks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot.core.messages import RobotState, Target
from aprebot.core.skills import SkillCommand
from aprebot.decision.reflex import REFLEX_POLICIES, AnalyticSidestepReflex, LearnedReflex, ReflexObservation
from aprebot.decision.reflex.features import CHOICES, N_ACTIONS, N_OBS, TIMING_RANGE_S, decode_action, reflex_features
from aprebot.decision.reflex.learned import FEATURES_VERSION


def _target(p, v, threat=1.0, ttc=0.5):
    p, v = np.asarray(p, float), np.asarray(v, float)
    return Target(7, p, v, 0.1, "ball", True, threat, threat, threat, ttc, math.atan2(p[1], p[0]), float(np.hypot(*p[:2])))


def test_features_are_body_frame():
    # robot at (1, 2) facing +y (yaw 90°); an obstacle 2 m in front of it (world +y) coming at 5 m/s
    robot = RobotState(np.array([1.0, 2.0, 0.31]), np.array([0.0, 0.5, 0.0]), math.pi / 2)
    o = reflex_features(robot.p, robot.v, robot.yaw, [1.0, 4.0, 0.4], [0.0, -5.0, 0.0], 0.1, 0.8, 0.6, 0.35)
    assert o.shape == (N_OBS,) and o.dtype == np.float32
    assert o[0:3] == pytest.approx([2.0, 0.0, 0.4 - 0.31], abs=1e-6)  # ahead, body frame
    assert o[3:6] == pytest.approx([-5.5, 0.0, 0.0], abs=1e-6)  # closing at 5.5 m/s relative
    assert o[6:10] == pytest.approx([0.1, 0.8, 0.6, 0.35], abs=1e-6)
    assert o[10:12] == pytest.approx([0.5, 0.0], abs=1e-6)  # the robot walks forward
    assert o[12] == pytest.approx(0.01, abs=1e-6)
    # an infinite TTC (receding) is clipped; NaN anywhere is refused with the values
    assert reflex_features(robot.p, robot.v, 0.0, [5, 0, 0], [1, 0, 0], 0.1, 0.0, 0.0, math.inf)[9] == 3.0
    with pytest.raises(ValueError, match="not finite"):
        reflex_features(robot.p, robot.v, 0.0, [math.nan, 0, 0], [1, 0, 0], 0.1, 0.0, 0.0, 1.0)


@pytest.mark.parametrize("k", range(len(CHOICES)))
def test_decode_action_picks_the_highest_score(k):
    a = np.full(N_ACTIONS, -0.5)
    a[k] = 0.9
    a[-2] = 0.0  # intensity 0.5
    a[-1] = 1.0  # the latest start
    plan = decode_action(a)
    name, direction = CHOICES[k]
    assert plan.start_ttc_s == pytest.approx(TIMING_RANGE_S[1])
    if name is None:
        assert plan.skill is None
    else:
        assert plan.skill == SkillCommand(name, direction, 0.5)
    a[-1] = -3.0  # clipped to the earliest
    assert decode_action(a).start_ttc_s == pytest.approx(TIMING_RANGE_S[0])


def test_decode_action_refuses_bad_vectors():
    with pytest.raises(ValueError, match="finite"):
        decode_action([0.0] * (N_ACTIONS - 1))
    with pytest.raises(ValueError, match="finite"):
        decode_action([math.nan] + [0.0] * (N_ACTIONS - 1))


def _constant_policy(path, bias, meta=None):
    """An ONNX policy whose action is ``bias`` whatever it sees (obs · 0 + bias)."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    w = numpy_helper.from_array(np.zeros((N_OBS, N_ACTIONS), np.float32), "W")
    b = numpy_helper.from_array(np.asarray(bias, np.float32), "B")
    graph = helper.make_graph([helper.make_node("Gemm", ["obs", "W", "B"], ["action"])], "policy",
                              [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["n", N_OBS])],
                              [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["n", N_ACTIONS])], [w, b])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    for key, value in (meta or {"features_version": str(FEATURES_VERSION), "n_obs": str(N_OBS),
                                "n_actions": str(N_ACTIONS), "card": "{}"}).items():
        e = model.metadata_props.add()
        e.key, e.value = key, value
    onnx.save(model, str(path))
    return path


def _obs(skill_active=False, beta=1.0, ttc=0.25):
    robot = RobotState.at_rest()
    return ReflexObservation(0.0, robot, _target([1.5, 0.0, 0.3], [-6.0, 0.0, 0.0], ttc=ttc), beta,
                             skill_active=skill_active)


def test_learned_reflex_plans_once_and_starts_the_skill_on_time(tmp_path):
    bias = np.full(N_ACTIONS, -1.0)
    bias[3] = 1.0  # crouch
    bias[-2] = 0.6  # intensity 0.8
    bias[-1] = -1.0 + 2 * (0.4 - TIMING_RANGE_S[0]) / (TIMING_RANGE_S[1] - TIMING_RANGE_S[0])  # start at TTC 0.4 s
    analytic = AnalyticSidestepReflex(1.0, 0.3)
    policy = LearnedReflex(_constant_policy(tmp_path / "p.onnx", bias), analytic, trigger_beta=0.3)
    assert policy.loaded
    # below the trigger: no plan yet, walking
    assert policy.act(_obs(beta=0.2, ttc=0.3)).skill is None and policy.plan is None
    # triggered, but the contact is still 0.8 s away: planned, walking the analytic sidestep meanwhile
    early = policy.act(_obs(ttc=0.8))
    assert early.skill is None and policy.plan.skill.name == "crouch"
    assert policy.plan.start_ttc_s == pytest.approx(0.4, abs=1e-5)
    assert np.allclose(early.v_body, analytic.act(_obs()).v_body)
    # time to contact 0.35 s <= 0.4 s: the skill, once
    act = policy.act(_obs(ttc=0.35))
    assert (act.skill.name, act.skill.direction) == ("crouch", 1.0) and act.skill.intensity == pytest.approx(0.8)
    assert policy.act(_obs(ttc=0.3)).skill is None
    assert policy.requested == {"crouch": 1}
    # a new target (the leaf resets the policy): a new plan; while a skill runs it asks for none
    policy.reset()
    assert policy.act(_obs(skill_active=True, ttc=0.3)).skill is None
    assert policy.act(_obs(ttc=0.3)).skill.name == "crouch"


def test_learned_reflex_walks_when_the_policy_says_walk(tmp_path):
    bias = np.full(N_ACTIONS, -1.0)
    bias[0] = 1.0
    policy = LearnedReflex(_constant_policy(tmp_path / "p.onnx", bias), AnalyticSidestepReflex(1.0, 0.3))
    assert policy.act(_obs()).skill is None and policy.plan.skill is None


def test_learned_reflex_falls_back_to_walking_without_a_usable_model(tmp_path, capsys):
    analytic = AnalyticSidestepReflex(1.0, 0.3)
    missing = LearnedReflex(tmp_path / "nope.onnx", analytic)
    assert not missing.loaded
    act = missing.act(_obs())
    assert act.skill is None and np.allclose(act.v_body, analytic.act(_obs()).v_body)
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    assert not LearnedReflex(bad, analytic).loaded
    other = _constant_policy(tmp_path / "other.onnx", np.zeros(N_ACTIONS),
                             meta={"features_version": "999", "n_obs": str(N_OBS), "n_actions": str(N_ACTIONS)})
    assert not LearnedReflex(other, analytic).loaded
    err = capsys.readouterr()
    assert "reflex_model_fallback" in err.out + err.err and "999" in err.out + err.err


def test_learned_is_registered_and_reads_the_config(tmp_path):
    from aprebot.config import load_config

    assert {"analytic_sidestep", "learned"} <= set(REFLEX_POLICIES)
    bias = np.full(N_ACTIONS, -1.0)
    bias[4] = 1.0
    bias[-1] = 1.0  # start at TTC 0.9 s
    path = _constant_policy(tmp_path / "p.onnx", bias)
    cfg = load_config(sets=[f"reflex.learned_model={path}"])
    policy = REFLEX_POLICIES["learned"](cfg)
    assert policy.path == path and policy.act(_obs()).skill.name == "jump"


def test_fixed_skill_reflexes_plan_their_skill(cfg):
    from aprebot.decision.reflex import FixedSkillReflex

    crouch = REFLEX_POLICIES["fixed_crouch"](cfg)
    assert crouch.act(_obs(ttc=0.5)).skill is None  # planned, not yet
    assert crouch.act(_obs(ttc=0.3)).skill == SkillCommand("crouch", 1.0, 1.0)
    # a hop goes to the analytic sidestep's side: the robot stands left of a ball's path -> left
    hop = REFLEX_POLICIES["fixed_hop"](cfg)
    obs = ReflexObservation(0.0, RobotState.at_rest(), _target([1.5, -0.2, 0.3], [-6.0, 0.0, 0.0], ttc=0.2), 1.0)
    assert hop.act(obs).skill.direction == 1.0
    with pytest.raises(ValueError, match="unknown skill"):
        FixedSkillReflex("dive", AnalyticSidestepReflex(1.0, 0.3))
