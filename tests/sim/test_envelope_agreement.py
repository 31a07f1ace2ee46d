"""The simulator and the real Go2's bridge apply one speed envelope (config section ``envelope``):
the simulated walking stack's limits are the envelope's, and a command sequence through the
simulated robot is shaped exactly as the bridge's :class:`SpeedEnvelope` shapes it."""

from __future__ import annotations

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.frames import VelocityCommand
from aprebot.paths import config_dir
from aprebot.robot.envelope import SpeedEnvelope
from aprebot_sim.backend import SimRobot, locomotion_settings
from aprebot_sim.scenarios.catalog import load_scenario


@pytest.mark.parametrize("overlay", [None, "bringup.yaml"])
def test_the_simulators_limits_are_the_envelope(overlay):
    cfg = load_config(files=[config_dir() / overlay] if overlay else [])
    params = locomotion_settings(cfg)
    env = SpeedEnvelope(cfg.envelope, params.control_dt_s)
    assert params.command_min == env.command_min and params.command_max == env.command_max
    assert params.slew_per_tick == env.slew_per_tick


def test_a_simulated_command_is_shaped_as_the_bridge_shapes_it():
    """Under the bring-up envelope (vy 0.4 m/s, yaw 1.5 rad/s) a 1 m/s sidestep with a 2 rad/s turn
    is clipped and slewed tick for tick as the bridge's envelope does it, and the body follows."""
    cfg = load_config(files=[config_dir() / "bringup.yaml"])
    env = SpeedEnvelope(cfg.envelope, 0.02)
    commands = [VelocityCommand(1.2, 1.0, 2.0)] * 40 + [VelocityCommand(-1.0, -1.0, -2.0)] * 40
    with SimRobot(load_scenario("front_human").sample(1), cfg) as robot:
        lateral = []
        for c in commands:
            robot.send(c)
            robot.wait_tick()
            expected = env.slew(env.clip([c.vx, c.vy, c.yaw_rate]))
            np.testing.assert_allclose(robot.loco.applied_command, expected, rtol=0, atol=1e-12)
            odom = robot.odometry()
            c_yaw, s_yaw = np.cos(odom.yaw), np.sin(odom.yaw)
            lateral.append(abs(-s_yaw * odom.v[0] + c_yaw * odom.v[1]))  # body-frame vy (odometry v is world)
        assert np.max(np.abs(robot.loco.applied_command)) <= 1.5 + 1e-12
    assert env.clipped == len(commands)
    assert max(lateral) < 0.4 + 0.25  # the body, not only the command, stays near the limit
