"""Skills through the robot interface on the simulated Go2 (aprebot_sim.backend.SimRobot): a
command's skill owns the legs until it completes, new commands cannot cut it, then the walking
policy takes over again from zero memory on the latest velocity command."""

from __future__ import annotations

import numpy as np
import pytest

from aprebot.core.frames import VelocityCommand
from aprebot.robot.skill_tables import SkillCommand, plan_skill
from aprebot_sim.backend import SimRobot
from aprebot_sim.scenarios.catalog import load_scenario


def make_robot(config) -> SimRobot:
    # front_human seed 1: the person starts 5.4 m ahead at 0.8 m/s, far off for these few seconds;
    # no sensors (nothing here perceives)
    return SimRobot(load_scenario("front_human").sample(1), config)


def base_z(robot: SimRobot) -> float:
    return float(robot.go2.base_position(robot.world.data)[2])


def test_a_skill_owns_the_legs_until_it_completes_and_then_the_walking_policy_resumes(cfg):
    with make_robot(cfg) as robot:
        d, g = robot.world.data, robot.go2
        z0 = base_z(robot)
        crouch = SkillCommand("crouch")
        plan = plan_skill(crouch)
        t0 = robot.now_s()
        robot.send(VelocityCommand(0.0, 0.0, 0.0, skill=crouch))
        assert robot.skills_started == 1
        loco_ticks = robot.loco.ticks
        heights, owned, k = [], 0, 0
        wobble = [VelocityCommand(0.5, 0.0, 0.0), VelocityCommand(-0.4, 0.3, 1.0), VelocityCommand(0.0, -0.3, -1.5)]
        while robot.skill_state().active:
            state = robot.skill_state()
            assert state.name == "crouch"
            tau = robot.now_s() - t0
            assert state.remaining_s == pytest.approx(max(0.0, plan.duration_s - tau), abs=1e-9)
            # the blend wobbles: a new velocity command every tick, and a second skill meanwhile
            last = wobble[k % 3]
            robot.send(last)
            if k == 10:
                last = VelocityCommand(0.2, 0.0, 0.0, skill=SkillCommand("hop", 1.0))
                robot.send(last)
            robot.wait_tick()
            if tau < plan.duration_s:  # the skill wrote this tick's targets, not the walking policy
                np.testing.assert_array_equal(d.ctrl[g.actuator_ids], plan.at(tau).q_rad)
                assert robot.loco.ticks == loco_ticks
                owned += 1
            heights.append(base_z(robot))
            k += 1
            assert k < 100, "the skill never ended"
        # it owned the legs for its own duration; the tick after hands back to the walking policy
        assert owned == int(np.ceil(plan.duration_s / robot.control_period_s - 1e-9)) and k == owned + 1
        assert min(heights) < z0 - 0.08 and min(heights) <= 0.19  # it crouched
        assert robot.skills_started == 1 and robot.skills_refused == 1 and robot.skills.completed == 1
        # handed back: the walking policy ran again, from zero memory and slew, on the latest command
        assert robot.loco.ticks == 1
        np.testing.assert_array_equal(robot.loco.command, [last.vx, last.vy, last.yaw_rate])
        slew = np.asarray(robot.loco.params.slew_per_tick)
        assert np.all(np.abs(robot.loco.applied_command) <= slew + 1e-12)
        state = robot.skill_state()
        assert not state.active and state.name == "" and state.remaining_s == 0.0
        for _ in range(50):  # 1 s more of walking on a zero command
            robot.send(VelocityCommand())
            robot.wait_tick()
            assert not robot.health().fallen
        assert robot.loco.ticks == 51
        assert g.tilt_rad(d) < 0.2 and base_z(robot) > z0 - 0.05  # upright again
        truth = robot.truth()
        assert np.hypot(*(truth.obstacle_p[0, :2] - truth.robot_p[:2])) > 2.0  # the person never came near


def test_the_watchdog_stops_the_walking_command_but_not_a_running_skill(cfg):
    with make_robot(cfg) as robot:
        crouch = SkillCommand("crouch", intensity=0.0)
        duration = plan_skill(crouch).duration_s
        assert duration > cfg.robot.command_timeout_s + 0.1  # the watchdog trips during the skill
        robot.send(VelocityCommand(0.4, 0.0, 0.0, skill=crouch))
        n = int(np.ceil(duration / robot.control_period_s))
        for _ in range(n):  # no command at all after the first
            assert robot.skill_state().active
            robot.wait_tick()
        assert robot.watchdog.trips == 1
        robot.wait_tick()  # the tick after its end: walking, on the stop command
        assert not robot.skill_state().active and robot.skills.completed == 1
        np.testing.assert_array_equal(robot.loco.command, [0.0, 0.0, 0.0])
        assert not robot.health().fallen
