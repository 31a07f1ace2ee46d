"""The model-predictive reflex (``planned``): path prediction, clearances from a motion table,
and the choice — carry on, wait, commit at the latest start, least energy on a tie — on
scripted observations with a synthetic table (no simulator)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aprebot.config import load_config

from aprebot.core.messages import RobotState, Target
from aprebot.decision.reflex import REFLEX_POLICIES
from aprebot.decision.reflex.analytic import AnalyticSidestepReflex
from aprebot.decision.reflex.base import ReflexObservation
from aprebot.decision.reflex.motions import (SUPPORT_DIRECTIONS, MotionTable, MotionTableError, point_body_distance,
                                             point_box_distance)
from aprebot.decision.reflex.planner import PlannedReflex, predict_path
from aprebot.core.skills import SkillCommand

DT = 0.02
T = 40
STAND = np.array([-0.35, 0.35, -0.15, 0.15, 0.0, 0.4])  # body box (base heading frame, z above floor)


def _table(motions: dict[str, dict]) -> MotionTable:
    """A one-bin table: each motion moves the base along y (``dy_m`` reached after ``rise_s``)
    or lowers the body top to ``top_m``; ``energy_j`` its cost."""
    names, kinds, cmds, v_body, poses, boxes, energy = [], [], [], [], [], [], []
    t = DT * np.arange(1, T + 1)
    for name, m in motions.items():
        names.append(name)
        kinds.append(m.get("kind", "skill"))
        cmds.append(m.get("command"))
        v_body.append(m.get("v_body", (0.0, 0.0)))
        dy = m.get("dy_m", 0.0) * np.clip(t / m.get("rise_s", 0.3), 0.0, 1.0)
        pose = np.zeros((T, 3))
        pose[:, 1] = dy
        box = np.tile(STAND, (T, 1))
        if "top_m" in m:
            box[:, 5] = STAND[5] + (m["top_m"] - STAND[5]) * np.clip(t / 0.2, 0.0, 1.0)
        poses.append(pose)
        boxes.append(box)
        energy.append(m.get("energy_j", 100.0))
    c = len(names)
    boxes = np.array(boxes)[:, None]
    return MotionTable(tuple(names), tuple(kinds), tuple(cmds), np.array(v_body, float), np.zeros((1, 3)),
                       np.array(poses)[:, None], boxes, _support(boxes), np.zeros((c, 1)),
                       np.array(energy, float)[:, None], np.full(c, 0.6), STAND.copy(), _support(STAND), DT)


def _support(box: np.ndarray) -> np.ndarray:
    """The outline (..., 16) of boxes (..., 6): each direction's largest projection of a corner."""
    corners = np.stack([np.stack([box[..., i], box[..., j]], axis=-1) for i in (0, 1) for j in (2, 3)], axis=-2)
    return (corners @ SUPPORT_DIRECTIONS.T).max(axis=-2)


HOP = {"command": SkillCommand("hop", 1.0, 1.0), "dy_m": 0.45, "rise_s": 0.3, "energy_j": 150.0}
CROUCH = {"command": SkillCommand("crouch", 1.0, 1.0), "top_m": 0.18, "energy_j": 30.0}


def _settings(**plan):
    """The ``reflex`` settings with a trigger at β 0.3, the perceived velocity alone
    (``plan_velocity_sigma_m_s`` 0) and the given ``plan_*`` keys (named without the prefix)."""
    changes = {"trigger_beta": 0.3, "plan_velocity_sigma_m_s": 0.0, **{f"plan_{k}": v for k, v in plan.items()}}
    return dataclasses.replace(load_config().reflex, **changes)


def _reflex(motions, **plan) -> PlannedReflex:
    return PlannedReflex(AnalyticSidestepReflex(1.0, 0.3), _settings(**plan), table=_table(motions))


def _ball_obs(t_s: float, x_m: float, z_m: float = 0.3, speed_m_s: float = 6.0, y_m: float = 0.0,
              label: str = "ball", r_m: float = 0.1) -> ReflexObservation:
    """A ball at (x, y, z) flying straight at the robot (at the origin, facing +x) along −x; its
    vertical velocity is set so that it passes the robot at height ``z_m`` (ballistic)."""
    tof = x_m / speed_m_s
    vz = 0.5 * 9.81 * tof  # rises and falls back to z at the robot
    p = np.array([x_m, y_m, z_m])
    v = np.array([-speed_m_s, 0.0, vz if label == "ball" else 0.0])
    ttc = max(x_m - 0.45, 0.0) / speed_m_s
    tg = Target(5, p, v, r_m, label, False, 1.0, 1.0, 0.0, ttc, 0.0, float(x_m))
    return ReflexObservation(t_s, RobotState.at_rest(), tg, 1.0)


def test_ballistic_path_bounces_above_the_floor_and_loses_height():
    t = np.arange(0, 2.0, 0.002)
    path = predict_path([0.0, 0.0, 1.0], [2.0, 0.0, 0.0], 0.1, t, ballistic=True, restitution=0.6)
    assert path[:, 2].min() >= 0.1 - 1e-9
    assert path[:, 0] == pytest.approx(2.0 * t)  # the horizontal velocity is kept
    first = np.flatnonzero(np.diff(path[:, 2]) > 0)[0]  # the first bounce: where it starts to rise
    assert t[first] == pytest.approx(math.sqrt(2 * 0.9 / 9.81), abs=0.02)  # falls 0.9 m to its radius
    apex_after = path[first + 5:, 2].max()
    assert 0.1 < apex_after < 0.1 + 0.9 * 0.6 ** 2 + 0.01  # the bounce rises e² as high
    straight = predict_path([0.0, 0.0, 1.0], [2.0, 0.0, 0.5], 0.1, t, ballistic=False)
    assert straight[:, 2] == pytest.approx(1.0 + 0.5 * t)


def test_point_box_distance_planar_ignores_height():
    box = np.array([-1.0, 1.0, -1.0, 1.0, 0.0, 0.5])
    assert point_box_distance(np.array([0.0, 0.0, 2.0]), box) == pytest.approx(1.5)
    assert point_box_distance(np.array([0.0, 0.0, 2.0]), box, planar=True) == pytest.approx(0.0)
    assert point_box_distance(np.array([3.0, 0.0, 0.2]), box) == pytest.approx(2.0)


def test_the_outline_distance_is_exact_off_a_side_and_never_optimistic():
    box = np.array([-0.4, 0.4, -0.2, 0.2, 0.0, 0.4])
    sup = _support(box)
    assert point_body_distance(np.array([1.0, 0.0, 0.2]), sup, box) == pytest.approx(0.6)
    assert point_body_distance(np.array([0.0, 0.0, 1.0]), sup, box) == pytest.approx(0.6)
    rng = np.random.default_rng(0)
    q = rng.uniform(-2, 2, (500, 3))
    exact = point_box_distance(q, np.broadcast_to(box, (500, 6)))
    outline = point_body_distance(q, np.broadcast_to(sup, (500, 16)), np.broadcast_to(box, (500, 6)))
    assert np.all(outline <= exact + 1e-9) and np.all(outline >= 0.97 * exact - 1e-9)
    # a round outline (radius 0.3 m: the box's corners cut) is farther from a diagonal point than the box
    round_ = np.full(16, 0.3)
    far = point_body_distance(np.array([0.35, 0.35, 0.2]), round_, box)
    assert far == pytest.approx(np.hypot(0.35, 0.35) - 0.3, abs=0.01)
    assert far > point_box_distance(np.array([0.35, 0.35, 0.2]), box) + 0.03


def test_a_ball_that_misses_needs_nothing():
    reflex = _reflex({"hop_left": HOP})
    act = reflex.act(_ball_obs(0.0, 4.0, y_m=1.0))
    assert act.skill is None and reflex.report["mode"] == "clear"


def test_early_it_waits_then_commits_the_hop_at_the_latest_start_that_clears():
    reflex = _reflex({"hop_left": HOP}, margin_m=0.08, commit_lead_s=0.04)
    speed, x0 = 6.0, 4.5
    modes, asked_at = [], None
    for k in range(40):
        t = k * DT
        act = reflex.act(_ball_obs(t, x0 - speed * t, speed_m_s=speed))
        modes.append(reflex.report["mode"])
        if act.skill is not None:
            asked_at = t
            break
    assert modes[0] == "wait"  # far away: a hop later still clears
    assert asked_at is not None and act.skill.name == "hop"
    # the hop needs ~0.3 s to move the body 0.45 m; the ball reaches the body's front
    # ((4.5 − 0.35 − 0.1)/6 ≈ 0.68 s): the commit comes between, not at the first tick
    assert 0.15 <= asked_at <= 0.5
    plan = reflex.report
    assert plan["mode"] == "commit" and plan["choice"] == "hop_left" and plan["clear_m"] >= 0.0
    # asked once: the next ticks do not ask again
    assert reflex.act(_ball_obs(asked_at + DT, x0 - speed * (asked_at + DT), speed_m_s=speed)).skill is None


def test_a_high_ball_takes_the_cheaper_crouch_over_the_hop():
    # a level poke at 0.45 m (its bottom at 0.35 m): over a body crouched to 0.18 m, into a standing one
    reflex = _reflex({"hop_left": HOP, "crouch": CROUCH}, tie_m=0.5)
    for k in range(60):
        t = k * DT
        act = reflex.act(_ball_obs(t, 4.0 - 6.0 * t, z_m=0.45, label="stick"))
        if act.skill is not None:
            break
    assert act.skill is not None and act.skill.name == "crouch"


def test_a_walk_that_clears_is_taken_at_once_and_held():
    step = {"kind": "walk", "v_body": (0.0, 0.9), "dy_m": 0.9, "rise_s": 1.0, "energy_j": 20.0}
    reflex = _reflex({"hop_left": HOP, "walk_left": step})
    act = reflex.act(_ball_obs(0.0, 5.0, speed_m_s=5.0))
    assert reflex.report["mode"] == "walk" and act.skill is None
    assert act.v_body == pytest.approx([0.0, 0.9])
    act = reflex.act(_ball_obs(DT, 5.0 - 5.0 * DT, speed_m_s=5.0))
    assert act.v_body == pytest.approx([0.0, 0.9])  # held while it still clears


def test_a_person_is_cleared_in_the_plane_only():
    reflex = _reflex({"hop_left": HOP})
    obs = _ball_obs(0.0, 2.0, z_m=1.5, speed_m_s=1.5, label="human", r_m=0.3)  # a head above the body
    clear, carry, _ = reflex.clearances(obs, 0.0)
    assert carry[-1] < 0.0  # walking into the robot at any height: a hit when it carries on


def test_below_the_trigger_it_is_the_analytic_sidestep():
    reflex = _reflex({"hop_left": HOP})
    obs = _ball_obs(0.0, 3.0)
    low = ReflexObservation(obs.t, obs.robot, obs.target, 0.1)
    act = reflex.act(low)
    walk = AnalyticSidestepReflex(1.0, 0.3).act(low)
    assert act.skill is None and act.v_body == pytest.approx(walk.v_body) and reflex.report is None


def test_a_missing_table_falls_back_to_the_sidestep(tmp_path, cfg):
    reflex = PlannedReflex(AnalyticSidestepReflex(1.0, 0.3), _settings(), table=tmp_path / "none.npz")
    assert reflex.table is None
    act = reflex.act(_ball_obs(0.0, 1.0))
    assert act.skill is None
    with pytest.raises(MotionTableError, match="none.npz"):
        MotionTable.load(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(MotionTableError, match="bad.npz"):
        MotionTable.load(bad)
    assert "planned" in REFLEX_POLICIES


def test_the_shipped_table_loads_and_names_every_skill():
    table = MotionTable.load("builtin")
    from aprebot.core.skills import SKILLS

    skills = {c.name for c in table.commands if c is not None}
    assert skills == set(SKILLS)
    assert table.box.shape[:2] == (len(table.names), len(table.bins)) and table.pose.shape[-1] == 3
    assert table.support.shape == table.box.shape[:3] + (16,)
    assert np.all(table.fell >= 0) and np.all(table.fell <= 1)


def test_on_a_velocity_only_robot_it_never_waits_for_a_skill():
    # a Go2 in sport mode drops skills: the planner plans with the steps alone
    step = {"kind": "walk", "v_body": (0.0, 0.9), "dy_m": 0.9, "rise_s": 1.0, "energy_j": 20.0}
    reflex = _reflex({"hop_left": HOP, "walk_left": step})
    modes = []
    for k in range(30):
        obs = _ball_obs(k * DT, 4.5 - 6.0 * k * DT)
        act = reflex.act(ReflexObservation(obs.t, obs.robot, obs.target, obs.beta, skills_available=False))
        assert act.skill is None
        modes.append(reflex.report["mode"])
    assert "wait" not in modes and "commit" not in modes
    with_skills = _reflex({"hop_left": HOP})
    assert with_skills.act(_ball_obs(0.0, 4.5)).skill is None and with_skills.report["mode"] == "wait"


def test_velocity_cases_span_the_perceived_velocity_along_across_and_vertically():
    robust = _reflex({"hop_left": HOP}, velocity_sigma_m_s=0.5)
    cases = robust.velocity_cases([3.0, 4.0, 1.0], vertical=True)
    v = np.array([3.0, 4.0, 1.0])
    assert cases.shape == (7, 3) and cases[0] == pytest.approx(v)
    dev = cases[1:] - v
    assert np.linalg.norm(dev, axis=1) == pytest.approx(np.full(6, 0.5))
    assert dev[0] == pytest.approx([0.3, 0.4, 0.0]) and dev[2] == pytest.approx([-0.4, 0.3, 0.0])
    assert dev[4] == pytest.approx([0.0, 0.0, 0.5])
    assert robust.velocity_cases(v, vertical=False).shape == (5, 3)  # a stick, a person: no vertical case
    assert _reflex({"hop_left": HOP}).velocity_cases(v, vertical=True) == pytest.approx(v[None])  # σ = 0


def test_robust_clearances_are_never_more_optimistic_than_the_perceived_ones():
    # passes 0.55 m left of the body's centre: clear by ~0.3 m as perceived, but 0.5 m/s across
    # its line over its ~0.7 s flight puts it on the body
    motions = {"hop_left": HOP, "hop_right": {**HOP, "dy_m": -0.45}}
    obs = _ball_obs(0.0, 4.0, y_m=0.55)
    nominal, robust = _reflex(motions), _reflex(motions, velocity_sigma_m_s=0.5)
    clear_n, carry_n, _ = nominal.clearances(obs, 0.0)
    clear_r, carry_r, _ = robust.clearances(obs, 0.0)
    assert np.all(clear_r <= clear_n + 1e-12) and np.all(carry_r <= carry_n + 1e-12)
    assert carry_n[-1] >= 0.08 > carry_r[-1]
    cases, _, _ = robust.clearance_cases(obs, 0.0)
    assert cases[0] == pytest.approx(clear_n)  # the perceived velocity is the first case
    # away from the side it passes on clears whichever way it strays; toward it does not
    assert clear_r[1, 0] > 0.08 > clear_r[0, 0]
    # what to do is decided as perceived: it carries on
    robust.act(obs)
    assert robust.report["mode"] == "clear" and "robust_m" in robust.report


def test_of_the_motions_that_clear_it_picks_the_one_that_clears_when_the_target_strays(monkeypatch):
    # as perceived, both hops clear and tie (the cheaper left one would win); when the ball strays,
    # only the right one still clears: the robust planner takes that one
    motions = {"hop_left": {**HOP, "energy_j": 100.0}, "hop_right": {**HOP, "dy_m": -0.45}}
    J = 16
    cases = np.full((2, 2, J), -0.2)  # (case, motion, start): started later, neither clears any more
    cases[:, :, 0] = [[0.30, 0.28], [-0.05, 0.20]]  # started now: as perceived, and the worst stray
    carries = np.full((2, 41), -0.1)  # carrying on is hit
    picks = {}
    for sigma in (0.0, 0.5):
        reflex = _reflex(motions, velocity_sigma_m_s=sigma)
        used = cases if sigma else cases[:1]
        monkeypatch.setattr(reflex, "clearance_cases", lambda obs, yaw_rate, c=used: (c, carries[:len(c)], 0))
        plan = reflex.plan(_ball_obs(0.0, 1.5), 0.0)
        assert plan["mode"] == "commit"
        picks[sigma] = plan["choice"]
    assert picks == {0.0: "hop_left", 0.5: "hop_right"}


def test_it_waits_only_while_a_later_start_clears_robustly(monkeypatch):
    # as perceived, the hop still clears when started 0.1 s later; robustly only started now:
    # the nominal planner waits, the robust one commits now
    J = 16
    cases = np.full((2, 1, J), -0.2)
    cases[0, 0, :6] = 0.25  # perceived: clears started within 0.1 s
    cases[1, 0, 0] = 0.10   # strayed: clears only started now
    carries = np.full((2, 41), -0.1)
    modes = {}
    for sigma in (0.0, 0.5):
        reflex = _reflex({"hop_left": HOP}, velocity_sigma_m_s=sigma)
        used = cases if sigma else cases[:1]
        monkeypatch.setattr(reflex, "clearance_cases", lambda obs, yaw_rate, c=used: (c, carries[:len(c)], 0))
        modes[sigma] = reflex.plan(_ball_obs(0.0, 2.0), 0.0)["mode"]
    assert modes == {0.0: "wait", 0.5: "commit"}
