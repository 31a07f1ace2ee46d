"""Escape instead of radial retreat and the stand-off from a still obstacle: the geometry of
:mod:`aprebot.decision.escape` and the NavigateRetreat leaf in the shipped tree, on scripted
blackboards."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from aprebot.core import keys
from aprebot.core.messages import Perception, RobotState
from aprebot.decision.escape import EscapeSettings, escape_direction
from testkit import controller, tracks

P = EscapeSettings(horizon_s=1.0, robot_radius_m=0.35, clearance_m=0.15, still_speed_m_s=0.15, moving_speed_m_s=0.3,
                 step_rad=math.radians(15.0), max_deviation_rad=math.radians(90.0))
# β band high, so these threats stay below the reflex and the retreat's own command is what is sent
BAND = ["beta.threat_low=2.0", "beta.threat_high=3.0", "reflex.trigger_beta=0.9"]


def wall(x0, x1, y, step=0.05):
    """Occupied cells (m, 2) m along y = const from x0 to x1."""
    xs = np.arange(x0, x1 + 1e-9, step)
    return np.column_stack((xs, np.full_like(xs, y)))


def esc(obstacle_xy, v_xy, cells=np.zeros((0, 2)), speed=0.6, robot_xy=(0.0, 0.0), r=0.3):
    return escape_direction(np.array(robot_xy), 0.0, np.array(obstacle_xy), np.array(v_xy), r, cells, speed, P)


# ---------------------------------------------------------------- geometry


def test_a_person_walking_along_the_radial_line_is_escaped_sideways():
    e = esc((3.0, 0.0), (-1.2, 0.0))
    assert abs(e.u[0]) < 1e-9 and abs(abs(e.u[1]) - 1.0) < 1e-9  # perpendicular to the path, not back along it
    assert not e.blocked and e.deviation_rad == 0.0


def test_the_side_that_needs_least_motion_is_taken():
    # the person's path passes 0.2 m to the robot's right (y = -0.2): step left
    assert esc((3.0, -0.2), (-1.2, 0.0)).u[1] > 0.99
    assert esc((3.0, 0.2), (-1.2, 0.0)).u[1] < -0.99  # mirrored


def test_a_wall_on_the_near_side_sends_the_escape_to_the_other_side():
    free = esc((3.0, 0.0), (-1.2, 0.0))
    side = math.copysign(1.0, free.u[1])
    blocked = esc((3.0, 0.0), (-1.2, 0.0), wall(-2.0, 2.0, side * 0.6))  # a wall 0.6 m on that side
    assert blocked.u[1] * side < -0.99 and blocked.far_side and not blocked.blocked
    # the path 0.2 m to the right and a wall 0.6 m to the left: cross the path to the right
    e = esc((3.0, -0.2), (-1.2, 0.0), wall(-2.0, 2.0, 0.6))
    assert e.u[1] < -0.9 and e.far_side


def test_a_still_obstacle_is_escaped_straight_away():
    e = esc((1.0, 1.0), (0.0, 0.0))
    assert np.allclose(e.u, -np.array([1.0, 1.0]) / math.sqrt(2))
    slow = esc((1.0, 1.0), (0.05, -0.05))  # under retreat.still_speed_m_s
    assert np.allclose(slow.u, e.u)


def test_away_is_blended_in_as_the_obstacle_slows():
    # between retreat.still_speed_m_s (0.15) and moving_speed_m_s (0.3): partly back, partly aside
    fast, mid = esc((3.0, 0.0), (-1.2, 0.0)), esc((3.0, 0.0), (-0.22, 0.0))
    assert abs(fast.u[0]) < 1e-9 and -0.99 < mid.u[0] < -0.1
    walker = esc((3.0, 0.0), (-0.3, 0.0))  # a person walking steadily at 0.3 m/s: stepped aside from
    assert abs(walker.u[0]) < 1e-9 and abs(walker.u[1]) > 0.99


def test_a_wall_behind_a_still_obstacle_escape_turns_along_it():
    behind = np.column_stack((np.full(61, -0.5), np.linspace(-1.5, 1.5, 61)))  # a wall at x = -0.5
    e = esc((1.0, 0.0), (0.0, 0.0), behind)
    assert not e.blocked and abs(e.u[0]) < 0.3  # along the wall, not into it
    assert e.deviation_rad > math.radians(60)


def test_with_every_direction_blocked_the_least_bad_is_taken_and_flagged():
    theta = np.linspace(0, 2 * math.pi, 120, endpoint=False)
    ring = np.column_stack((0.55 * np.cos(theta), 0.55 * np.sin(theta)))  # a ring of cells 0.55 m round
    e = esc((1.0, 0.0), (0.0, 0.0), ring)
    assert e.blocked and e.intrusion_m > 0 and np.isclose(np.linalg.norm(e.u), 1.0)


def test_cells_out_of_reach_do_not_matter():
    e = esc((3.0, 0.0), (-1.2, 0.0), wall(-2.0, 2.0, 5.0), speed=0.5)  # 5 m away, reach 0.5 m + 0.5 m
    assert e.deviation_rad == 0.0 and not e.blocked


# ---------------------------------------------------------------- the leaf in the shipped tree


def tick(c, t, target, cells=(), camera=True, robot=None):
    ts = tracks(target)
    static = np.asarray(cells, dtype=float).reshape(-1, 2)
    return c.step(Perception(t, robot or RobotState.at_rest(), ts, ts if camera else tracks(), static))


def test_in_the_tree_a_walker_on_the_radial_line_is_escaped_sideways_and_radial_mode_walks_back():
    walker = (4, [2.5, 0.0, 0.8], [-1.2, 0.0, 0.0], 0.3)
    d = tick(controller(sets=BAND), 0.0, walker)
    assert d.behaviour == "retreat" and abs(d.v_cmd[0]) < 1e-9 and abs(d.v_cmd[1]) > 0.25
    d = tick(controller(sets=BAND + ["retreat.direction=radial"]), 0.0, walker)
    assert d.behaviour == "retreat" and d.v_cmd[0] < -0.25 and abs(d.v_cmd[1]) < 1e-9  # the paper's


def test_in_the_tree_a_wall_on_one_side_sends_the_escape_to_the_other():
    walker = (4, [2.5, 0.0, 0.8], [-1.2, 0.0, 0.0], 0.3)
    free = tick(controller(sets=BAND), 0.0, walker).v_cmd
    side = math.copysign(1.0, free[1])
    d = tick(controller(sets=BAND), 0.0, walker, cells=wall(-2.0, 2.0, side * 0.6))
    assert d.v_cmd[1] * side < -0.25


def test_a_blocked_escape_is_logged_once(capsys):
    from aprebot.core.log import configure_logging

    theta = np.linspace(0, 2 * math.pi, 120, endpoint=False)
    ring = np.column_stack((0.55 * np.cos(theta), 0.55 * np.sin(theta)))
    c = controller(sets=BAND)
    configure_logging("warning")
    for k in range(3):
        tick(c, 0.02 * k, (4, [1.0, 0.0, 0.8], [0.0, 0.0, 0.0], 0.3), cells=ring)
    assert capsys.readouterr().err.count("escape_blocked") == 1


# ---------------------------------------------------------------- stand-off from a still obstacle


def test_a_still_obstacle_near_is_retreated_from_and_at_the_standoff_the_robot_holds():
    stick = lambda x: (6, [x, 0.0, 0.5], [0.0, 0.0, 0.0], 0.03)  # noqa: E731
    c = controller(sets=BAND)
    d = tick(c, 0.0, stick(0.8))
    assert d.behaviour == "retreat" and d.v_cmd[0] < -0.25  # straight away, it is still
    assert c.read(keys.TARGET).threat > 0.3  # its proximity threat is there
    for k, x in enumerate((1.5, 1.6, 1.45, 1.4)):  # at and beyond the stand-off (1.5 m), and inside the hysteresis
        d = tick(c, 0.02 * (k + 1), stick(x))
        assert np.all(d.v_cmd == 0.0) and d.behaviour == "track", x  # holds, the camera keeps it in view
        assert d.target_id == 6 and d.threat > 0.1  # still the target, still a threat
    d = tick(c, 0.2, stick(1.3))  # nearer than standoff − hysteresis: back off again
    assert d.behaviour == "retreat" and d.v_cmd[0] < -0.25


def test_a_still_obstacle_that_lunges_is_escaped_again():
    c = controller(sets=BAND)
    d = tick(c, 0.0, (6, [1.6, 0.0, 0.5], [0.0, 0.0, 0.0], 0.1))
    assert np.all(d.v_cmd == 0.0)
    d = tick(c, 0.02, (6, [1.6, 0.0, 0.5], [-2.0, 0.0, 0.0], 0.1))  # it moves at 2 m/s toward the robot
    assert d.behaviour == "retreat" and np.linalg.norm(d.v_cmd) > 0.25
    assert abs(d.v_cmd[1]) > abs(d.v_cmd[0])  # out of its path: sideways
    # and in the full β band the reflex takes it: the analytic sidestep steps away at once; the
    # planned reflex (the default) plans a motion by its predicted clearance (it may hold still
    # while a skill started later still clears)
    d = tick(controller(sets=["reflex.policy=analytic_sidestep"]), 0.0, (6, [1.6, 0.0, 0.5], [-2.0, 0.0, 0.0], 0.1))
    assert d.behaviour == "reflex" and np.linalg.norm(d.v_cmd) > 0.5
    d = tick(controller(), 0.0, (6, [1.6, 0.0, 0.5], [-2.0, 0.0, 0.0], 0.1))
    assert d.behaviour == "reflex" and d.reflex_plan["mode"] in ("wait", "walk", "commit")


@pytest.mark.parametrize("standoff", [1.0, 2.0])
def test_the_standoff_is_a_config_value(standoff):
    c = controller(sets=BAND + [f"retreat.standoff_m={standoff}"])
    d = tick(c, 0.0, (6, [1.2, 0.0, 0.5], [0.0, 0.0, 0.0], 0.03))
    assert (np.linalg.norm(d.v_cmd) > 0.25) == (1.2 < standoff)


def test_at_the_standoff_with_the_default_band_the_whole_command_is_zero():
    """With the default Eq. 1 and β band, a still obstacle at the stand-off is under threat_low:
    the reflex adds nothing, the robot settles."""
    d = tick(controller(), 0.0, (6, [1.55, 0.0, 0.5], [0.0, 0.0, 0.0], 0.03))
    assert d.target_id == 6 and d.beta == 0.0 and np.all(d.v_cmd == 0.0)


# ---------------------------------------------------------------- every setting a parameter of the leaf


def _retreat_leaf(ctrl):
    return next(n for n in ctrl.root.iterate() if type(n).__name__ == "NavigateRetreat")


def test_the_retreat_leaf_takes_its_escape_settings_from_its_params(tmp_path):
    """By default the config's (the robot's radius is robot.radius_m); a tree file can set each."""
    leaf = _retreat_leaf(controller(sets=["robot.radius_m=0.5", "retreat.clearance_m=0.2",
                                          "retreat.standoff_hysteresis_m=0.1"]))
    assert leaf._escape == EscapeSettings(horizon_s=1.0, robot_radius_m=0.5, clearance_m=0.2, still_speed_m_s=0.15,
                                        moving_speed_m_s=0.3, step_rad=0.2618, max_deviation_rad=1.5708)
    assert leaf._hysteresis_m == 0.1 and leaf._still2 == pytest.approx(0.15 ** 2)
    f = tmp_path / "t.yaml"
    f.write_text("extends: " + str(Path(__file__).resolve().parents[1] / "trees" / "aprebot.yaml") + "\n"
                 "subtrees:\n"
                 "  retreat: {type: NavigateRetreat, robot_radius_m: 0.25, still_speed_m_s: 0.05, horizon_s: 2.0}\n")
    leaf = _retreat_leaf(controller(tree=f))
    assert (leaf._escape.robot_radius_m, leaf._escape.still_speed_m_s, leaf._escape.horizon_s) == (0.25, 0.05, 2.0)
    assert leaf._still2 == pytest.approx(0.05 ** 2)


def test_the_old_robot_radius_key_is_refused_naming_the_one_robot_radius(cfg):
    from aprebot.config import ConfigError, load_config

    with pytest.raises(ConfigError, match=r"retreat\.robot_radius_m was renamed: use robot\.radius_m"):
        load_config(sets=["retreat.robot_radius_m=0.3"])
    assert not cfg.has("retreat.robot_radius_m") and cfg.robot.radius_m == 0.35
