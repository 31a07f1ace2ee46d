"""The skill command path above the simulator: the ReflexEvade leaf asks for a skill once β
crosses its trigger and while none runs, the blend of velocities does not change, the decision
and the mission loop carry it to the robot, and a velocity-only robot drops it (logged once)."""

from __future__ import annotations

import io
import itertools
import json
import math

import numpy as np
import py_trees
import pytest
from structlog.testing import capture_logs

from aprebot.cli.main import main
from aprebot.core import keys
from aprebot.core.codec import frame_to_json, parse_tick, read_ticks, TickLineError
from aprebot.core.frames import VelocityCommand
from aprebot.core.messages import Decision, Perception, RobotState, Target, TrackSet
from aprebot.core.skills import SkillCommand
from aprebot.decision.controller import Controller
from aprebot.decision.reflex import ReflexAction
from aprebot.decision.tree.behaviours import ReflexEvade
from aprebot.decision.tree.registry import BuildContext
from aprebot.perception.base import PerceptionSource, odometry_to_state
from aprebot.robot.interface import SkillState
from aprebot.robot.mission import run_mission
from testkit import DEFAULT_TREE, FakeRobot, frame

S = py_trees.common.Status
_ns = itertools.count()
HOP = SkillCommand("hop", direction=1.0, intensity=0.8)
V_REFLEX = np.array([0.1, 0.9])  # what the stub reflex wants blended, body m/s


class Stub:
    """A reflex policy that always wants ``V_REFLEX`` and, when ``skill`` is set, that skill;
    it records the observations it got."""

    name = "stub"

    def __init__(self, skill=HOP):
        self.skill = skill
        self.seen = []

    def reset(self) -> None:
        pass

    def act(self, obs):
        self.seen.append(obs)
        return ReflexAction(V_REFLEX.copy(), 1.0, self.skill)


def _target(tid=1) -> Target:
    return Target(tid, np.array([0.0, 2.0, 0.4]), np.array([0.0, -5.0, 0.0]), 0.12, "", False,
                  0.9, 0.9, 0.0, 0.4, math.pi / 2, 2.0)


# ---------------------------------------------------------------- the leaf, scripted blackboard


def test_reflex_evade_asks_for_the_skill_once_beta_crosses_the_trigger_and_not_while_one_runs(cfg):
    trigger = 0.3
    policy = Stub()
    ctx = BuildContext(config=cfg, reflex_policies={"stub": lambda c: policy},
                       namespace=f"/test_skill_command/{next(_ns)}")
    node = ReflexEvade("Reflex", {"policy": "stub", "trigger_beta": trigger}, ctx)
    store = py_trees.blackboard.Blackboard.storage

    def put(key, value):
        store[f"{ctx.namespace}/{key}"] = value

    put(keys.TARGET, _target())
    put(keys.ROBOT, RobotState.at_rest())
    put(keys.SKILLS_AVAILABLE, True)
    # (β, a skill running now) per tick: rising through the trigger, a skill started, β wobbling
    # across the trigger while it runs, then the skill over with β still high
    script = [(0.0, False), (0.2, False), (0.29, False), (0.3, False), (0.6, True), (0.25, True), (0.5, True),
              (0.2, False), (0.7, False), (0.95, True)]
    asked = []
    for k, (beta, running) in enumerate(script):
        put(keys.TIME, 0.02 * k)
        put(keys.BETA, beta)
        put(keys.SKILL_ACTIVE, running)
        put(keys.REFLEX_SKILL, None)  # the controller's default each tick
        node.tick_once()
        assert node.status == S.SUCCESS
        asked.append(store[f"{ctx.namespace}/{keys.REFLEX_SKILL}"])
        # the velocity the blend weighs is the policy's own, skill or not
        np.testing.assert_array_equal(store[f"{ctx.namespace}/{keys.REFLEX_CMD}"], V_REFLEX)
        assert node.engaged == (beta >= trigger)
    assert asked == [None, None, None, HOP, None, None, None, None, HOP, None]
    assert [o.skill_active for o in policy.seen] == [r for _, r in script]  # the policy sees it too
    assert [o.beta for o in policy.seen] == [b for b, _ in script]


def test_reflex_evade_asks_for_nothing_without_a_target(cfg):
    ctx = BuildContext(config=cfg, reflex_policies={"stub": lambda c: Stub()},
                       namespace=f"/test_skill_command/{next(_ns)}")
    node = ReflexEvade("Reflex", {"policy": "stub", "trigger_beta": 0.3}, ctx)
    store = py_trees.blackboard.Blackboard.storage
    for key, value in ((keys.TARGET, None), (keys.BETA, 1.0), (keys.SKILL_ACTIVE, False), (keys.REFLEX_SKILL, HOP)):
        store[f"{ctx.namespace}/{key}"] = value
    node.tick_once()
    assert node.status == S.FAILURE and store[f"{ctx.namespace}/{keys.REFLEX_SKILL}"] is None


# ---------------------------------------------------------------- the whole tree: the blend is unchanged


def _controller(cfg, policy) -> Controller:
    return Controller(DEFAULT_TREE, cfg, reflex_policies={cfg.reflex.policy: lambda c: policy})


BALL = [(5, [0.0, 2.5, 0.4], [0.0, -6.0, 0.0], 0.12)]  # 2.5 m to the left, at 6 m/s: β ≈ 1


def test_the_skill_leaves_the_velocity_blend_and_the_heading_unchanged(cfg):
    with_skill, without = _controller(cfg, Stub(HOP)), _controller(cfg, Stub(None))
    far = [(5, [0.0, 6.0, 0.4], [0.0, -0.5, 0.0], 0.12)]  # slow and far: β below the trigger
    frames = [frame(t=0.0, lidar=far), frame(t=0.02, lidar=BALL),
              Perception(0.04, RobotState.at_rest(), frame(lidar=BALL).lidar, skill_active=True)]
    for f in frames:
        a, b = with_skill.step(f), without.step(f)
        assert (a.behaviour, a.target_id, a.beta, a.yaw_rate) == (b.behaviour, b.target_id, b.beta, b.yaw_rate)
        np.testing.assert_array_equal(a.v_cmd, b.v_cmd)
        assert b.skill is None
        if f.t == 0.02:
            assert a.behaviour == "reflex" and a.beta > 0.95 and a.skill == HOP
            assert a.to_json()["skill"] == {"name": "hop", "direction": 1.0, "intensity": 0.8}
        else:  # below the trigger, then a skill already running
            assert a.skill is None and "skill" not in a.to_json()
    assert with_skill.read(keys.SKILL_ACTIVE) is True  # the frame's flag reached the blackboard
    assert with_skill.step(frame(t=0.06)).skill is None  # no target: nothing asked


# ---------------------------------------------------------------- robots: velocity-only and with skills


class VelocityOnly(FakeRobot):
    """Sport mode: velocity commands only (the default)."""


class WithSkills(FakeRobot):
    """Runs each skill for ``ticks`` control ticks."""

    supports_skills = True

    def __init__(self, ticks: int = 5):
        super().__init__()
        self.ticks, self.left, self.name, self.started = ticks, 0, "", []

    def send(self, command: VelocityCommand) -> None:
        super().send(command)
        if command.skill is not None and not self.left:
            self.left, self.name = self.ticks, command.skill.name
            self.started.append(self.k)

    def skill_state(self) -> SkillState:
        return SkillState(True, self.name, self.left * self.control_period_s) if self.left else SkillState()

    def wait_tick(self) -> None:
        super().wait_tick()
        self.left = max(0, self.left - 1)


def test_a_velocity_only_robot_drops_the_skill_logged_once_and_sends_the_velocity():
    robot = VelocityOnly()
    assert not robot.supports_skills
    with capture_logs() as logs:
        robot.send(VelocityCommand(0.4, -0.2, 0.5, skill=HOP))
        robot.send(VelocityCommand(0.1, 0.0, 0.0))
        robot.send(VelocityCommand(0.0, 0.3, 0.0, skill=SkillCommand("crouch")))
    assert robot.sent == [VelocityCommand(0.4, -0.2, 0.5), VelocityCommand(0.1, 0.0, 0.0),
                          VelocityCommand(0.0, 0.3, 0.0)]
    assert robot.skills_ignored == 2
    events = [e for e in logs if e["event"] == "skill_ignored"]
    assert len(events) == 1 and events[0]["skill"] == "hop" and events[0]["backend"] == "VelocityOnly"
    assert robot.skill_state() == SkillState(False, "", 0.0)
    assert VelocityOnly().skills_ignored == 0  # counted per robot


def test_a_robot_with_skills_gets_the_skill_as_sent():
    robot = WithSkills()
    with capture_logs() as logs:
        robot.send(VelocityCommand(0.4, 0.0, 0.0, skill=HOP))
    assert robot.sent == [VelocityCommand(0.4, 0.0, 0.0, skill=HOP)] and robot.started == [0]
    assert not [e for e in logs if e["event"] == "skill_ignored"]


class BallFromTheLeft(PerceptionSource):
    """A ball 2.5 m to the robot's left flying at it, every tick (β ≈ 1 throughout)."""

    name = "ball_left"

    def update(self, t_s, odometry, lidar, rgbd) -> Perception:
        ids, p, v, r = zip(*BALL)
        return Perception(t_s, odometry_to_state(odometry), TrackSet.from_arrays(ids, p, v, r))


@pytest.mark.integration
def test_the_mission_sends_the_skill_tells_the_tree_it_runs_and_logs_it(cfg, tmp_path):
    robot, policy = WithSkills(ticks=5), Stub(HOP)
    log, replay = tmp_path / "log.jsonl", tmp_path / "perception.jsonl"
    run_mission(robot, BallFromTheLeft(), _controller(cfg, policy), 0.24, log_path=log, replay_path=replay)
    assert robot.started == [0, 5, 10]  # one skill at a time, the next once the last is over
    asked = [k for k, c in enumerate(robot.sent[:12]) if c.skill is not None]
    assert asked == [0, 5, 10] and robot.sent[0].skill == HOP
    assert all(np.hypot(c.vx, c.vy) > 0.5 for c in robot.sent[:12])  # the velocity goes on meanwhile
    assert robot.sent[-1] == VelocityCommand()  # the stop on the way out carries no skill
    assert [o.skill_active for o in policy.seen] == [k % 5 != 0 for k in range(12)]
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["skill"] for r in rows] == ["hop" if k % 5 == 0 else None for k in range(12)]
    assert all(r["skill_active"] is True for r in rows)  # started this tick or still running
    assert rows[0]["decision"]["skill"]["name"] == "hop" and "skill" not in rows[1]["decision"]
    # the replay file carries the flag, so another tree replayed on it sees the same
    frames = [f for _, f in read_ticks(io.StringIO(replay.read_text()))]
    assert [f.skill_active for f in frames] == [k % 5 != 0 for k in range(12)]


@pytest.mark.integration
def test_on_a_velocity_only_robot_the_mission_logs_no_skill_started(cfg, tmp_path):
    robot = VelocityOnly()
    log = tmp_path / "log.jsonl"
    with capture_logs() as logs:
        run_mission(robot, BallFromTheLeft(), _controller(cfg, Stub(HOP)), 0.1, log_path=log)
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    assert [r["skill"] for r in rows] == [None] * 5 and not any(r["skill_active"] for r in rows)
    assert all(c.skill is None for c in robot.sent) and robot.skills_ignored == 5
    assert len([e for e in logs if e["event"] == "skill_ignored"]) == 1


# ---------------------------------------------------------------- the perception codec


def test_skill_active_round_trips_and_old_lines_read_as_false():
    f = Perception(0.5, RobotState.at_rest(), skill_active=True)
    obj = frame_to_json(f)
    assert obj["skill_active"] is True and parse_tick(obj).skill_active is True
    old = frame_to_json(Perception(0.5, RobotState.at_rest()))
    assert "skill_active" not in old and parse_tick(old).skill_active is False
    with pytest.raises(TickLineError, match="'skill_active' must be true or false"):
        parse_tick({**old, "skill_active": 1})


def test_tree_replay_reads_lines_with_the_flag(tmp_path, capsys):
    ids, p, v, r = zip(*BALL)
    lines = [frame_to_json(Perception(0.02 * k, RobotState.at_rest(), TrackSet.from_arrays(ids, p, v, r),
                                      skill_active=k == 1)) for k in range(3)]
    path = tmp_path / "ticks.jsonl"
    path.write_text("".join(json.dumps(o) + "\n" for o in lines))
    rc = main(["tree", "replay", "--tree", str(DEFAULT_TREE), "--ticks", str(path)])
    out = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert rc == 0 and len(out) == 3 and all(d["behaviour"] == "reflex" for d in out)
    assert all("skill" not in d for d in out)  # the shipped reflex asks for no skill


def test_the_hold_still_decision_asks_for_no_skill():
    assert Decision.hold_still(1.0).skill is None
    assert VelocityCommand().skill is None


def test_a_tree_file_s_reflex_settings_reach_the_policy(cfg, tmp_path):
    """ReflexEvade declares the policies' reflex settings as its own parameters: the policy is built
    with the tree's values (the config's where the tree gives none), not the config's behind them."""
    seen = []
    ctx = BuildContext(config=cfg, reflex_policies={"stub": lambda c: seen.append(c) or Stub()},
                       namespace=f"/test_skill_command/{next(_ns)}")
    ReflexEvade("Reflex", {"policy": "stub", "trigger_beta": 0.3}, ctx)
    assert seen[-1] is cfg  # nothing changed: the config itself
    ReflexEvade("Reflex", {"policy": "stub", "trigger_beta": 0.5, "plan_margin_m": 0.2}, ctx)
    assert seen[-1].reflex.plan_margin_m == 0.2 and seen[-1].reflex.trigger_beta == 0.5
    assert seen[-1].source("reflex.plan_margin_m") == "tree node 'Reflex'"
    assert seen[-1].reflex.plan_horizon_s == cfg.reflex.plan_horizon_s


def test_the_planner_built_by_the_shipped_tree_uses_a_tree_file_s_margin(cfg, tmp_path):
    from pathlib import Path

    from aprebot.decision.controller import Controller

    repo = Path(__file__).resolve().parents[1]
    text = (repo / "trees" / "aprebot.yaml").read_text().replace(
        "    policy: $reflex.policy\n", "    policy: $reflex.policy\n                    plan_margin_m: 0.15\n")
    assert "plan_margin_m: 0.15" in text
    tree = tmp_path / "aprebot.yaml"
    tree.write_text(text)
    controller = Controller(str(tree), cfg)
    reflex = next(n for n in controller.root.iterate() if isinstance(n, ReflexEvade))
    assert reflex.params["plan_margin_m"] == 0.15
    assert reflex.policy.settings.plan_margin_m == 0.15
