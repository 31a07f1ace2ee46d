"""The Go2 bridge's safety limits (aprebot.robot.go2.safety), pure numpy: the geofence (circle
and polygon) and the latched e-stop; and the go2 config section's defaults (the speed envelope
has its own tests: tests/test_envelope.py)."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from aprebot.robot.go2.safety import EStop, Geofence, SafetyError, SpeedEnvelope


def test_circle_fence_slows_outward_motion_and_keeps_tangential():
    f = Geofence(radius_m=2.0, center_xy_m=(1.0, 0.0), lookahead_s=0.5)
    assert np.allclose(f.limit([1.0, 0.0], [1.0, 0.0]), [1.0, 0.0])  # 2 m from the fence: free
    out = f.limit([2.5, 0.0], [1.0, 0.7])  # 0.5 m inside: outward at most 0.5 / 0.5 = 1 m/s
    assert np.allclose(out, [1.0, 0.7])
    out = f.limit([2.9, 0.0], [1.0, 0.7])  # 0.1 m inside: outward at most 0.2 m/s, tangential kept
    assert np.allclose(out, [0.2, 0.7])
    assert np.allclose(f.limit([2.9, 0.0], [-1.0, 0.0]), [-1.0, 0.0])  # inward untouched
    assert f.clipped == 1


def test_outside_the_fence_only_inward_motion_is_left():
    f = Geofence(radius_m=1.0, lookahead_s=0.5)
    assert np.allclose(f.limit([2.0, 0.0], [0.5, 0.5]), [0.0, 0.0])  # outward and sideways: nothing
    assert np.allclose(f.limit([2.0, 0.0], [-0.5, 0.5]), [-0.5, 0.0])  # the inward part only
    assert np.allclose(f.limit([2.0, 0.0], [-0.5, 0.0]), [-0.5, 0.0])


def test_a_robot_driven_at_the_fence_never_leaves_it():
    f = Geofence(radius_m=1.0, lookahead_s=0.3)
    p = np.zeros(2)
    for _ in range(500):  # 10 s at 50 Hz, commanded 1 m/s outwards at 30° off the radius
        v = f.limit(p, [math.cos(0.5), math.sin(0.5)])
        p = p + 0.02 * v
    assert np.hypot(*p) < 1.0
    assert np.hypot(*p) > 0.9  # it got close: the fence slowed it, did not freeze it early


def test_polygon_fence_and_body_frame():
    square = [0, 0, 4, 0, 4, 2, 0, 2]  # flat x, y pairs as in the config
    f = Geofence(polygon_xy_m=square, lookahead_s=0.5)
    d, n = f.inside_distance([3.9, 1.0])
    assert d == pytest.approx(0.1) and np.allclose(n, [1, 0])
    d, n = f.inside_distance([5.0, 1.0])
    assert d == pytest.approx(-1.0) and np.allclose(n, [1, 0])
    assert np.allclose(f.limit([3.9, 1.0], [1.0, 0.3]), [0.2, 0.3])
    # body frame: heading +90° (x_body = +y_W); the robot 0.1 m below the top edge y = 2
    vb = f.limit_body([2.0, 1.9], math.pi / 2, [1.0, 0.0])
    assert np.allclose(vb, [0.2, 0.0])
    with pytest.raises(SafetyError, match="go2.geofence_polygon_xy_m"):
        Geofence(polygon_xy_m=[0, 0, 1, 1, 2], lookahead_s=0.5)
    with pytest.raises(SafetyError, match="at least 3"):
        Geofence(polygon_xy_m=[0, 0, 1, 1], lookahead_s=0.5)
    with pytest.raises(SafetyError, match="go2.geofence_radius_m"):
        Geofence(radius_m=0.0, lookahead_s=0.5)


def test_estop_latches_until_released_explicitly():
    e = EStop()
    assert not e.engaged
    assert e.engage("test") and e.engaged
    assert not e.engage("again")  # already engaged: one engagement
    assert e.engagements == 1 and e.reason == "test"
    assert e.engaged
    assert e.release() and not e.engaged
    assert not e.release()
    threads = [threading.Thread(target=e.engage, args=("thread",)) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert e.engagements == 2  # eight concurrent engages are one transition


def test_go2_config_defaults_build_the_limits(cfg):
    g = cfg.go2
    assert g.mode == "sport" and g.dry_run is False and g.interface == "eth0"
    e = SpeedEnvelope(cfg.envelope, 1.0 / g.control_rate_hz)
    assert e.command_max[0] == cfg.envelope.max_vx_forward_m_s


def test_a_body_command_the_fence_leaves_alone_comes_back_bit_for_bit():
    """Well inside the fence, limit_body returns the command itself: no body→world→body round
    trip whose last bits the bridge would read as a fence correction."""
    f = Geofence(radius_m=3.0, center_xy_m=(0.0, 0.0), lookahead_s=0.5)
    rng = np.random.default_rng(0)
    for _ in range(200):
        v = rng.uniform(-0.5, 0.5, 2)
        out = f.limit_body((0.1, -0.2), float(rng.uniform(-math.pi, math.pi)), v)
        assert np.array_equal(out, v)
    assert f.clipped == 0
