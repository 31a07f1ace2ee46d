"""One bridge at low level against the loopback stand-in, taken through its states in one run:
stand-up, a skill refused for a hot and for a faulted motor and played once the motor is well,
walking to the geofence, a hop there (refused by the gate: it would leave the fence), stale
odometry (the robot stands, no damping), stale ``rt/lowstate`` (damped, then up again), the
Unitree remote's stop (damped, latched, up again after the release).

The stand-in's hooks (``aprebot_sim.tools.go2_standin``: pause/resume a stream, a motor's temperature
and error flags, the remote's stop) are driven over its control topic; each request is repeated
until the stand-in's status acknowledges it. Same domain and timing settings as
tests/test_go2_lowlevel.py (one DDS domain per process).

Without the SDK binding the module skips locally; under CI=true (which installs it) it fails."""

import json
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
from test_go2_bridge import StandIn, bridge, drive, heading_displacement  # noqa: E402
from test_go2_lowlevel import LOW, walking  # noqa: E402

#: The fence: a 0.8 m circle around the start. A skill needs the robot's radius + drift (0.45 m)
#: to the fence all along its known path: a crouch (in place) is allowed at the centre, a hop
#: (0.35 m sideways) is refused once the robot walked 0.1 m or more from it.
FENCE = ("go2.geofence_radius_m=0.8",)


class HookedStandIn(StandIn):
    """The stand-in subprocess with its control topic."""

    def __init__(self):
        super().__init__(camera=False, lowlevel=True)
        from unitree_sdk2py.core.channel import ChannelPublisher
        from unitree_sdk2py.idl.std_msgs.msg.dds_ import String_

        from aprebot_sim.tools.go2_standin import CONTROL_TOPIC

        self._String = String_
        self._pub = ChannelPublisher(CONTROL_TOPIC, String_)
        self._pub.Init()

    def control(self, **request) -> dict:
        """Send one hook request until the status shows it applied; that status."""
        n = self.status()["controls"]
        t_end = time.monotonic() + 5.0
        while time.monotonic() < t_end:
            self._pub.Write(self._String(json.dumps(request)))
            t_ack = time.monotonic() + 0.4
            while time.monotonic() < t_ack:
                s = self.status()
                if s["controls"] > n:
                    return s
                time.sleep(0.02)
        raise AssertionError(f"the stand-in never applied {request!r}")

    def close(self) -> None:
        close_channel(self._pub)
        super().close()  # closes the status reader too


@pytest.fixture(scope="module")
def standin():
    s = HookedStandIn()
    s.status(timeout_s=15.0)
    yield s
    s.close()


def until(robot, predicate, timeout_s: float, what: str, command=VelocityCommand()) -> None:
    """Send ``command`` every tick until ``predicate()`` holds (AssertionError after ``timeout_s``)."""
    t_end = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < t_end, f"never {what}: {robot.stats()}"
        robot.send(command)
        robot.wait_tick()


def refused(robot, skill: SkillCommand, reason: str) -> None:
    """``skill`` is refused by the gate for ``reason`` (a gate_reasons key) and nothing plays."""
    before = robot.stats()
    robot.send(VelocityCommand(skill=skill))
    after = robot.stats()
    assert after["skills_refused"] == before["skills_refused"] + 1, (before, after)
    assert after["gate_reasons"].get(reason, 0) == before["gate_reasons"].get(reason, 0) + 1, after["gate_reasons"]
    assert after["skills_started"] == before["skills_started"] and not robot.skill_state().active
    assert after["lowlevel_phase"] == "walk"


@pytest.mark.integration
def test_lowlevel_states_against_the_standin(standin):
    robot = bridge(*LOW, *FENCE)
    try:
        # stand-up: once odometry and the fence exist, the ramp, then the walking policy
        walking(robot)
        st = robot.stats()
        assert st["stand_ramps"] == 1 and st["dampings"] == 0 and robot.fault is None
        assert standin.fresh_status()["kp"] == [pytest.approx(20.0)] * 12

        # a hot motor, then a faulted one, refuse skills; a well one plays it
        standin.control(motor=4, temperature_c=90)
        drive(robot, VelocityCommand(), 0.2)  # a fresh rt/lowstate with it
        refused(robot, SkillCommand("crouch", intensity=0.5), "skill:motor_hot")
        standin.control(motor=4, temperature_c=36, error=0x20)
        drive(robot, VelocityCommand(), 0.2)
        refused(robot, SkillCommand("crouch", intensity=0.5), "skill:motor_fault")
        standin.control(motor=4, error=0)
        drive(robot, VelocityCommand(), 0.2)
        robot.send(VelocityCommand(skill=SkillCommand("crouch", intensity=0.5)))
        assert robot.skill_state().active and robot.stats()["skills_started"] == 1
        until(robot, lambda: robot.stats()["lowlevel_phase"] == "walk" and not robot.skill_state().active, 3.0,
              "back from the crouch")
        drive(robot, VelocityCommand(), 0.5)

        # walking towards the fence, and a hop there: the gate refuses it
        s0 = standin.fresh_status()
        drive(robot, VelocityCommand(0.4, 0.0, 0.0), 2.0)
        s1 = standin.fresh_status()
        fwd, _ = heading_displacement(s0, s1)
        assert fwd > 0.2 and s1["p"][2] > 0.22, fwd
        refused(robot, SkillCommand("hop", direction=1.0, intensity=1.0), "skill:fence")

        # stale odometry: the robot stands on the walking policy (no damping) whatever it is told
        dampings = robot.stats()["dampings"]
        standin.control(pause="odometry")
        stale0 = robot.stats()["gate_reasons"].get("stale_odometry", 0)
        until(robot, lambda: robot.stats()["gate_reasons"].get("stale_odometry", 0) > stale0, 2.0,
              "the gate saw the pose go stale (go2.sensor_stale_s)")
        drive(robot, VelocityCommand(), 0.3)
        s2 = standin.fresh_status()
        drive(robot, VelocityCommand(0.0, 0.0, 1.0), 1.0)  # a turn on the spot would still move
        s3 = standin.fresh_status()
        # the turn would give ~0.9 rad; standing, the low-level walking policy (no integral trim, unlike
        # the simulator's stack) drifts up to ~0.2 rad/s in yaw on a zero command
        assert np.hypot(*np.subtract(s3["p"][:2], s2["p"][:2])) < 0.08 and abs(np.sin(s3["yaw"] - s2["yaw"])) < 0.4
        st = robot.stats()
        assert st["dampings"] == dampings and st["lowlevel_phase"] == "walk" and s3["kp"] == [pytest.approx(20.0)] * 12
        standin.control(resume="odometry")
        drive(robot, VelocityCommand(), 0.5)

        # stale rt/lowstate: damping; when it comes back, the ramp and the policy again
        standin.control(pause="lowstate")
        until(robot, lambda: robot.stats()["lowlevel_phase"] == "damp", 2.0, "damped")
        s4 = standin.fresh_status()
        assert s4["kp"] == [0.0] * 12 and s4["kd"] == [pytest.approx(robot.config.go2.damping_kd_nms_rad)] * 12
        assert robot.stats()["dampings"] == dampings + 1
        standin.control(resume="lowstate")
        walking(robot)
        assert robot.stats()["stand_ramps"] == 2

        # the remote's stop (L2 + B): an e-stop, latched, damped; up again after the release
        s5 = standin.control(remote_stop=0.3)
        assert s5["remote_keys"] != 0
        until(robot, lambda: robot.estop_state.engaged and robot.stats()["lowlevel_phase"] == "damp", 2.0,
              "e-stopped by the remote")
        assert robot.stats()["estops"] == 1 and standin.fresh_status()["kp"] == [0.0] * 12
        t_end = time.monotonic() + 3.0
        while standin.status()["remote_keys"] != 0:  # the keys let go: still latched
            assert time.monotonic() < t_end, "the remote's keys were never released"
            drive(robot, VelocityCommand(0.4, 0.0, 0.0), 0.1)
        drive(robot, VelocityCommand(0.4, 0.0, 0.0), 0.3)
        assert robot.estop_state.engaged and robot.stats()["lowlevel_phase"] == "damp"
        assert robot.release_estop()
        walking(robot)
        st = robot.stats()
        assert st["stand_ramps"] == 3 and st["lowlevel_phase"] == "walk" and robot.fault is None
    finally:
        robot.close()
