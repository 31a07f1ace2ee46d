"""Threat level (Eq. 1 with the closing-speed convention), TTC and the β schedule g(T)."""

import math

import numpy as np
import pytest

from aprebot.core.messages import RobotState
from aprebot.decision.threat import assess, beta_schedule, closing_speed, threat_level, time_to_contact
from testkit import tracks

ROBOT = RobotState.at_rest(z=0.0)


def test_closing_speed_is_positive_for_an_approaching_obstacle():
    dp = np.array([[4.0, 0.0, 0.0], [4.0, 0.0, 0.0]])  # robot -> obstacle
    v_rel = np.array([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0]])  # first comes at the robot, second leaves
    np.testing.assert_allclose(closing_speed(dp, v_rel), [2.0, 0.0])


def test_threat_matches_hand_computed_eq1(cfg):
    th = cfg.threat
    table = assess(ROBOT, tracks((1, [4, 0, 0], [-2, 0, 0], 0.3)), tracks(), th)
    d = 4.0 + th.epsilon_m
    expected = th.alpha * 2.0 / d + (1 - th.alpha) * (th.r_safe_m / d) ** th.gamma
    assert table.lidar_threat[0] == pytest.approx(expected)
    assert table.lidar_ttc_s[0] == pytest.approx(4.0 / (2.0 + th.ttc_epsilon_m_s))


def test_approaching_obstacle_outranks_the_same_obstacle_receding(cfg):
    table = assess(
        ROBOT, tracks((1, [3, 1, 0], [-1.5, -0.5, 0], 0.3), (2, [3, 1, 0], [1.5, 0.5, 0], 0.3)), tracks(), cfg.threat
    )
    assert table.lidar_threat[0] > table.lidar_threat[1] > 0.0
    assert table.lidar_ttc_s[0] < 10.0 < table.lidar_ttc_s[1]


def test_static_obstacle_close_by_has_nonzero_threat_from_the_proximity_prior(cfg):
    th = cfg.threat
    table = assess(ROBOT, tracks((1, [0.8, 0, 0], [0, 0, 0], 0.3)), tracks(), th)
    prior = (1 - th.alpha) * (th.r_safe_m / (0.8 + th.epsilon_m)) ** th.gamma
    assert table.lidar_threat[0] == pytest.approx(prior)
    assert table.lidar_threat[0] > 0.3


def test_robot_walking_into_a_static_obstacle_closes_on_it(cfg):
    moving = RobotState(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0)
    still = assess(ROBOT, tracks((1, [3, 0, 0], [0, 0, 0], 0.3)), tracks(), cfg.threat).lidar_threat[0]
    closing = assess(moving, tracks((1, [3, 0, 0], [0, 0, 0], 0.3)), tracks(), cfg.threat).lidar_threat[0]
    assert closing > still


def test_threat_is_vectorised_and_split_by_source(cfg):
    lidar = tracks(*[(i, [2.0 + i, 0, 0], [-1, 0, 0], 0.3) for i in range(5)])
    camera = tracks((3, [5.0, 0, 0], [-3, 0, 0], 0.3))
    table = assess(ROBOT, lidar, camera, cfg.threat)
    assert table.lidar_threat.shape == (5,) and table.camera_threat.shape == (1,)
    assert np.all(np.diff(table.lidar_threat) < 0)  # same speed, farther: lower
    assert table.camera_threat_of(3) > table.lidar_threat_of(3)  # faster per camera
    assert table.lidar_max == pytest.approx(table.lidar_threat[0])


def test_no_tracks_gives_empty_table_and_zero_max(cfg):
    table = assess(ROBOT, tracks(), tracks(), cfg.threat)
    assert table.lidar_max == 0.0 and table.lidar_threat.size == 0 and not table.alive(1)


def test_ttc_is_large_but_finite_for_a_receding_obstacle():
    ttc = time_to_contact(np.array([2.0]), np.array([0.0]), 1e-3)
    assert math.isfinite(ttc[0]) and ttc[0] == pytest.approx(2000.0)


def test_threat_level_decreases_with_distance_at_fixed_closing_speed():
    d = np.linspace(0.5, 10, 50)
    t = threat_level(d, np.full(50, 1.0), 0.5, 2.0, 1.0, 0.05)
    assert np.all(np.diff(t) < 0)


@pytest.mark.parametrize("shape", ["smoothstep", "linear"])
def test_beta_schedule_is_monotone_into_unit_interval(shape):
    t = np.linspace(-1.0, 3.0, 401)
    b = beta_schedule(t, 0.5, 1.2, shape)
    assert np.all(np.diff(b) >= 0) and b.min() == 0.0 and b.max() == 1.0
    assert beta_schedule(0.5, 0.5, 1.2, shape) == 0.0 and beta_schedule(1.2, 0.5, 1.2, shape) == 1.0
    assert 0.0 < beta_schedule(0.85, 0.5, 1.2, shape) < 1.0
    assert beta_schedule(0.85, 0.5, 1.2, shape) == pytest.approx(0.5)


def test_beta_schedule_rejects_an_unknown_shape():
    with pytest.raises(ValueError, match="unknown beta schedule"):
        beta_schedule(1.0, 0.5, 1.2, "cubic")


def test_the_assessment_leaf_takes_eq1s_constants_from_its_params(tmp_path, cfg):
    """By default the config's ``threat`` keys; a tree file sets each (shown with its source)."""
    from aprebot.config import load_config
    from aprebot.core import keys
    from aprebot.core.messages import Perception
    from aprebot.decision.tree.loader import load_tree
    from aprebot.decision.tree.registry import BuildContext

    f = tmp_path / "t.yaml"
    f.write_text("root:\n  type: Sequence\n  children:\n    - type: ReadPerception\n"
                 "    - {type: ThreatAssessment, name: Threat, alpha: 1.0}\n")
    frame = Perception(0.0, ROBOT, tracks((1, [4, 0, 0], [-2, 0, 0], 0.3)))
    ctx = BuildContext(config=load_config(sets=["threat.r_safe_m=2.0"]), perception=lambda: frame,
                       namespace="/test_threat")
    tree = load_tree(f, ctx, outputs=())
    node = tree.root.children[1]
    params = tree.info.children[1].params
    assert params["alpha"] == (1.0, f"literal at {f}:5:53")
    assert params["r_safe_m"][0] == 2.0 and params["r_safe_m"][1].startswith("config threat.r_safe_m, from --set")
    assert params["gamma"][0] == cfg.threat.gamma
    tree.root.tick_once()
    table = node.read(keys.THREATS)
    assert table.lidar_threat[0] == pytest.approx(2.0 / (4.0 + cfg.threat.epsilon_m))  # alpha 1: closing term only
