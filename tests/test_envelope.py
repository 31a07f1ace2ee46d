"""The speed envelope (aprebot.robot.envelope), the one declaration of the body-frame command
limits that the simulator's walking stack and the real Go2's bridge both apply."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.config.loader import ConfigError
from aprebot.robot.envelope import EnvelopeError, SpeedEnvelope
from aprebot.paths import config_dir


def limits(**changes):
    """The ``envelope`` settings with (0.8, 0.4, 0.3, 1.5) speeds and the given changes."""
    speeds = dict(max_vx_forward_m_s=0.8, max_vx_backward_m_s=0.4, max_vy_m_s=0.3, max_yaw_rate_rad_s=1.5)
    return dataclasses.replace(load_config().envelope, **{**speeds, **changes})


def envelope(dt=0.02, ax=2.0, ay=1.0, yaw_accel=6.0):
    return SpeedEnvelope(limits(max_accel_x_m_s2=ax, max_accel_y_m_s2=ay, max_yaw_accel_rad_s2=yaw_accel), dt)


def test_envelope_clips_each_axis_and_counts():
    e = envelope()
    assert np.allclose(e.clip([2.0, -1.0, 3.0]), [0.8, -0.3, 1.5])
    assert np.allclose(e.clip([-2.0, 0.5, -3.0]), [-0.4, 0.3, -1.5])  # backwards has its own limit
    assert np.allclose(e.clip([0.5, 0.1, 0.2]), [0.5, 0.1, 0.2])
    assert e.clipped == 2
    assert np.allclose(e.clip([math.nan, math.inf, 0.1]), [0.0, 0.0, 0.1])  # non-finite is no motion
    assert e.contains([0.8, -0.3, 1.5]) and not e.contains([0.81, 0, 0]) and not e.contains([math.nan, 0, 0])


def test_envelope_slew_limits_each_component_per_tick():
    e = envelope(dt=0.02, ax=2.0, ay=1.0, yaw_accel=5.0)
    first = e.slew([0.8, 0.6, 1.0])
    np.testing.assert_allclose(first, [0.04, 0.02, 0.1])  # a·dt per axis
    assert e.slew_per_tick == pytest.approx((0.04, 0.02, 0.1))
    for _ in range(100):
        out = e.slew([0.8, 0.6, 1.0])
    np.testing.assert_allclose(out, [0.8, 0.6, 1.0])  # reached, then held
    down = e.slew([-0.8, 0.6, 1.0])
    assert down[0] == pytest.approx(0.76) and down[1] == pytest.approx(0.6)
    e.reset()
    assert np.allclose(e.last, 0)
    assert np.allclose(e.slew([math.nan, 0.0, 0.0]), 0.0)


def test_envelope_rejects_bad_limits_naming_the_key():
    with pytest.raises(EnvelopeError, match="envelope.max_accel_y_m_s2"):
        SpeedEnvelope(limits(max_accel_y_m_s2=0.0), 0.02)
    with pytest.raises(EnvelopeError, match="envelope.max_vy_m_s"):
        SpeedEnvelope(limits(max_vy_m_s=-1.0), 0.02)
    with pytest.raises(EnvelopeError, match="envelope.max_yaw_rate_rad_s"):
        SpeedEnvelope(limits(max_yaw_rate_rad_s=math.nan), 0.02)
    with pytest.raises(EnvelopeError, match="envelope.dt_s"):
        SpeedEnvelope(limits(), 0.0)


def test_defaults_cover_what_the_tree_commands(cfg):
    """The tree's own limits fit inside the envelope, so a simulated result is never one the robot
    would clip: the turn (reorient), retreat and reflex speeds."""
    e = cfg.envelope
    assert cfg.reorient.max_yaw_rate_rad_s <= e.max_yaw_rate_rad_s
    assert cfg.retreat.max_speed_m_s <= min(e.max_vx_backward_m_s, e.max_vy_m_s)
    assert cfg.reflex.max_speed_m_s <= min(e.max_vx_backward_m_s, e.max_vy_m_s)


def test_bringup_overlay_is_the_tighter_envelope():
    cfg = load_config(files=[config_dir() / "bringup.yaml"])
    e = SpeedEnvelope(cfg.envelope, 0.02)
    assert e.command_max == (0.8, 0.4, 1.5) and e.command_min == (-0.4, -0.4, -1.5)


@pytest.mark.parametrize("key, new", [("go2.max_vy_m_s", "envelope.max_vy_m_s"),
                                      ("locomotion.slew_per_tick", "envelope.max_accel_x_m_s2")])
def test_the_old_keys_name_where_they_moved(key, new):
    with pytest.raises(ConfigError, match=f"moved to {new}"):
        load_config(sets=[f"{key}=0.3"])


def test_an_old_section_in_a_file_names_the_new_one(tmp_path):
    f = tmp_path / "old.yaml"
    f.write_text("locomotion:\n  max_command: [1.0, 0.5, 2.0]\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"old.yaml:1:1: unknown section 'locomotion': its keys moved to the "
                                          r"section 'envelope'"):
        load_config(files=[f])
