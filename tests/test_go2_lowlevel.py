"""The Go2 bridge's low level (go2.mode lowlevel: the walking policy and the skills on rt/lowcmd)
against the loopback stand-in in its low-level mode (``--lowlevel``: it applies the LowCmds'
targets and gains to the simulated servos and publishes rt/lowstate), on ``lo`` with the test
process's own domain id (the same as tests/test_go2_bridge.py: one DDS domain per process; the
two modules' stand-ins never run at once, each is module-scoped).

Without the SDK binding the module skips locally; under CI=true (which installs it) it fails."""

import time

import numpy as np
import pytest

from testkit import on_ci

if not on_ci():
    pytest.importorskip("cyclonedds")
    pytest.importorskip("unitree_sdk2py")

from aprebot.core.frames import VelocityCommand  # noqa: E402
from aprebot.core.skills import SkillCommand  # noqa: E402
from aprebot.robot.go2.channels import close_channel  # noqa: E402
from test_go2_bridge import DOMAIN, StandIn, bridge, drive, heading_displacement  # noqa: E402

#: The stand-in publishes rt/lowstate at 50 Hz and shares two cores: a wider stale limit than a
#: real robot's 500 Hz needs, and LowCmds re-sent at the policy rate only.
LOW = ("go2.mode=lowlevel", "go2.lowcmd_rate_hz=50", "go2.lowstate_stale_s=0.3", "go2.stand_ramp_s=0.6")


@pytest.fixture(scope="module")
def standin():
    s = StandIn(camera=False, lowlevel=True)
    s.status(timeout_s=15.0)
    yield s
    s.close()


def walking(robot, timeout_s: float = 5.0) -> None:
    """Wait (sending zero commands) until the stand-up ramp is over and the policy walks."""
    t_end = time.monotonic() + timeout_s
    while robot.stats()["lowlevel_phase"] != "walk":
        assert time.monotonic() < t_end, f"never walking: {robot.stats()}"
        robot.send(VelocityCommand())
        robot.wait_tick()


@pytest.mark.integration
def test_forward_command_walks_the_robot_forward_upright(standin):
    robot = bridge(*LOW)
    try:
        assert robot.supports_skills
        walking(robot)
        s0 = standin.fresh_status()
        drive(robot, VelocityCommand(0.5, 0.0, 0.0), 2.0)
        s1 = standin.fresh_status()
        fwd, left = heading_displacement(s0, s1)
        st = robot.stats()
        assert fwd > 0.3 and abs(left) < 0.5 * fwd, (fwd, left)
        assert s1["p"][2] > 0.22 and not robot.health().fallen  # upright, base at walking height
        assert st["policy_ticks"] > 50 and st["lowcmds_sent"] > 50 and st["dampings"] == 0
        assert s1["lowcmds"] > s0["lowcmds"] and s1["bad_crc"] == 0
        assert s1["kp"] == [pytest.approx(20.0)] * 12 and s1["kd"] == [pytest.approx(0.5)] * 12  # walking gains
        time.sleep(0.6)  # no commands: the watchdog zeroes the velocity, the policy keeps standing
        s2 = standin.fresh_status()
        time.sleep(0.5)
        s3 = standin.fresh_status()
        assert robot.stats()["watchdog_trips"] == 1 and robot.stats()["dampings"] == 0
        assert np.hypot(*np.subtract(s3["p"][:2], s2["p"][:2])) < 0.15 and s3["p"][2] > 0.22
    finally:
        robot.close()


@pytest.mark.integration
def test_a_crouch_skill_plays_on_the_joints_and_the_policy_takes_over(standin):
    robot = bridge(*LOW)
    try:
        walking(robot)
        drive(robot, VelocityCommand(), 0.3)
        z0 = standin.fresh_status()["p"][2]
        robot.send(VelocityCommand(0.0, 0.0, 0.0, skill=SkillCommand("crouch", intensity=1.0)))
        state = robot.skill_state()
        assert state.active and state.name == "crouch" and state.remaining_s > 0.5
        heights, seen = [], []
        t_end = time.monotonic() + state.remaining_s + 1.0
        while time.monotonic() < t_end:
            skill = robot.skill_state()
            active = skill.active
            # A second skill asked for while the crouch plays is refused. Asked for only while the
            # crouch has > 0.2 s left: one asked for as the crouch ends is rightly started.
            ask = active and skill.remaining_s > 0.2
            robot.send(VelocityCommand(0.0, 0.0, 0.0, skill=SkillCommand("hop") if ask else None))
            seen.append(active)
            heights.append(standin.status()["p"][2])
            robot.wait_tick()
        st = robot.stats()
        assert st["skills_started"] == 1 and st["skills_completed"] == 1 and st["skills_refused"] > 10
        assert any(seen) and not seen[-1] and st["lowlevel_phase"] == "walk"
        assert min(heights) < z0 - 0.06, (z0, min(heights))  # the base dipped
        drive(robot, VelocityCommand(), 0.5)
        assert standin.fresh_status()["p"][2] > z0 - 0.04 and not robot.health().fallen  # standing again
    finally:
        robot.close()


@pytest.mark.integration
def test_estop_damps_the_joints(standin):
    robot = bridge(*LOW)
    try:
        walking(robot)
        robot.estop("test")
        drive(robot, VelocityCommand(0.4, 0.0, 0.0), 0.4)
        s = standin.fresh_status()
        assert s["kp"] == [0.0] * 12 and s["kd"] == [pytest.approx(robot.config.go2.damping_kd_nms_rad)] * 12
        assert robot.stats()["dampings"] == 1 and robot.stats()["lowlevel_phase"] == "damp"
        robot.send(VelocityCommand(skill=SkillCommand("jump")))  # refused while damping
        assert not robot.skill_state().active and robot.stats()["skills_refused"] == 1
        assert robot.release_estop()
        walking(robot)  # stands up again (the ramp) and walks
        assert robot.stats()["stand_ramps"] == 2
    finally:
        robot.close()


@pytest.mark.integration
def test_dry_run_publishes_no_lowcmd(standin):
    robot = bridge(*LOW, dry_run=True)
    try:
        s0 = standin.fresh_status()
        walking(robot)
        drive(robot, VelocityCommand(0.5, 0.0, 0.0), 1.0)
        s1 = standin.fresh_status()
        st = robot.stats()
        assert st["dry_run_lowcmds"] > 40 and st["policy_ticks"] > 20  # the policy ran on the robot's state
        assert st["lowcmds_sent"] == 0 and robot._low._pub is None
        assert s1["lowcmds"] == s0["lowcmds"]
    finally:
        robot.close()
    assert standin.fresh_status()["lowcmds"] == s0["lowcmds"]  # not even the closing damping


@pytest.mark.integration
def test_the_standin_rejects_a_lowcmd_with_a_bad_crc(standin):
    from unitree_sdk2py.core.channel import ChannelPublisher
    from unitree_sdk2py.idl.unitree_go.msg.dds_ import LowCmd_
    from unitree_sdk2py.utils.crc import CRC

    from aprebot.robot.go2.lowlevel import LOWCMD_TOPIC, new_lowcmd

    pub = ChannelPublisher(LOWCMD_TOPIC, LowCmd_)
    pub.Init()
    try:
        cmd = new_lowcmd()
        for m in cmd.motor_cmd[:12]:
            m.q, m.kp, m.kd = 0.0, 77.0, 7.0
        cmd.crc = CRC().Crc(cmd) ^ 0x1
        s0 = standin.fresh_status()
        for _ in range(5):
            pub.Write(cmd)
            time.sleep(0.02)
        s1 = standin.fresh_status()
        assert s1["bad_crc"] >= s0["bad_crc"] + 3 and s1["lowcmds"] == s0["lowcmds"]
        assert s1["kp"] != [77.0] * 12  # never applied
    finally:
        close_channel(pub)
