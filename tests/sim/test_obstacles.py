"""Scripted obstacle motion (aprebot_sim.actors.obstacles): ballistic balls, walking humans, poked sticks,
static boxes, and the closest points metrics use for clearance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot_sim.actors.obstacles import G_M_S2, Ball, Geom, Human, SpeedProfile, Static, Stick

H = 1e-3  # finite-difference step, s


def fd_velocity(obs, t):
    return (obs.state(t + H)[0] - obs.state(t - H)[0]) / (2 * H)


# ------------------------------------------------------------------------------------ ball


@pytest.fixture
def ball():
    return Ball(id=1, start_m=(-5.0, 1.0, 1.3), aim_m=(0.0, 0.1, 0.3), speed_m_s=6.0, start_s=1.0)


def test_ball_held_still_until_launch(ball):
    for t in (0.0, 0.5, 1.0):
        p, v = ball.state(t)
        assert np.allclose(p, ball.start_m) and np.allclose(v, 0.0)


def test_ball_flight_is_ballistic(ball):
    first_bounce = ball.bounce_times_s[0]
    for t in np.linspace(1.01, first_bounce - 0.01, 25):
        z = [ball.state(t + k * H)[0][2] for k in (-1, 0, 1)]
        assert (z[0] - 2 * z[1] + z[2]) / H**2 == pytest.approx(-G_M_S2, abs=1e-3)
        p, v = ball.state(t)
        assert np.allclose(v, fd_velocity(ball, t), atol=1e-5)
        assert math.hypot(v[0], v[1]) == pytest.approx(6.0)


def test_ball_passes_aim_point_at_aim_height_at_predicted_time(ball):
    d = math.hypot(5.0, 0.9)
    assert ball.aim_time_s == pytest.approx(1.0 + d / 6.0)
    p, _ = ball.state(ball.aim_time_s)
    assert np.allclose(p, ball.aim_m, atol=1e-9)
    vx, vy, vz = ball.launch_velocity_m_s
    assert math.hypot(vx, vy) == pytest.approx(6.0)


def test_ball_bounces_with_restitution_then_rolls(ball):
    r = ball.radius_m
    t_hit = ball.bounce_times_s[0]
    v_in = ball.state(t_hit - 1e-6)[1][2]
    v_out = ball.state(t_hit + 1e-6)[1][2]
    assert v_in < 0 < v_out
    assert v_out == pytest.approx(-0.6 * v_in, rel=1e-4)
    ts = np.linspace(1.0, ball.roll_s + 2.0, 4000)
    assert min(ball.state(t)[0][2] for t in ts) >= r - 1e-12
    p, v = ball.state(ball.roll_s + 1.0)
    assert p[2] == pytest.approx(r) and v[2] == 0.0 and math.hypot(v[0], v[1]) == pytest.approx(6.0)


def test_ball_refuses_launch_under_the_floor():
    with pytest.raises(ValueError, match="heights must be >= its radius"):
        Ball(id=1, start_m=(-4, 0, 0.05), aim_m=(0, 0, 0.3), speed_m_s=5.0)


# ------------------------------------------------------------------------------------ human


def test_human_stands_then_walks_at_speed_past_the_aim():
    h = Human(id=2, start_xy_m=(-4.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=1.2, start_s=1.0)
    p0, v0 = h.state(0.5)
    assert np.allclose(p0, (-4.0, 0.0, h.pelvis_height_m)) and np.allclose(v0, 0.0)
    for t in (1.5, 3.0, 4.0):
        p, v = h.state(t)
        assert np.allclose(v, (1.2, 0.0, 0.0))
        assert np.allclose(v, fd_velocity(h, t), atol=1e-6)
        assert p[2] == pytest.approx(0.9)
    assert h.state(h.aim_time_s)[0][:2] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert h.state(h.aim_time_s + 2.0)[0][0] == pytest.approx(2.4)  # keeps walking past
    assert np.allclose(h.quat(2.0), (1.0, 0.0, 0.0, 0.0))  # body x faces the walk (+x)


def test_human_speed_ramps_smoothly_at_start_and_on_acceleration():
    h = Human(id=1, start_xy_m=(0.0, -5.0), aim_xy_m=(0.0, 0.0), speed_m_s=0.8, start_s=0.5,
              accel_s=3.0, speed2_m_s=2.0)
    ts = np.arange(0.0, 6.0, 1e-3)
    speed = np.array([np.linalg.norm(h.state(t)[1]) for t in ts])
    assert np.all(np.diff(speed) >= -1e-12)  # never slows down
    assert np.max(np.abs(np.diff(speed))) < 0.02  # continuous (no jump over 1 ms)
    assert speed[ts < 0.5].max() == 0.0
    assert np.linalg.norm(h.state(2.9)[1]) == pytest.approx(0.8)
    assert np.linalg.norm(h.state(3.0 + h.accel_ramp_s)[1]) == pytest.approx(2.0)
    mid = np.linalg.norm(h.state(3.0 + h.accel_ramp_s / 2)[1])
    assert mid == pytest.approx(1.4)  # the raised cosine is half way at half the ramp
    peak_accel = np.max(np.diff(speed)) / 1e-3
    assert peak_accel == pytest.approx(1.2 * math.pi / (2 * 0.3), rel=0.01)
    assert np.allclose(h.quat(1.0), (math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)))


def test_human_closest_point_is_its_axis_clamped_to_its_height():
    h = Human(id=1, start_xy_m=(2.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=1.0, start_s=10.0)
    assert np.allclose(h.closest_point(0.0, (0.0, 0.0, 0.3)), (2.0, 0.0, 0.3))
    assert np.allclose(h.closest_point(0.0, (0.0, 0.0, 5.0)), (2.0, 0.0, 1.7 - 0.25))
    assert np.allclose(h.closest_point(0.0, (0.0, 0.0, 0.0)), (2.0, 0.0, 0.25))
    assert h.surface_distance_m(0.0, (1.0, 0.0, 0.8)) == pytest.approx(0.75)
    (geom,) = h.shape  # capsule from the floor to height_m in the body frame at pelvis height
    assert geom.type == "capsule" and geom.size == (0.25, 0.6)
    assert h.pelvis_height_m + geom.pos[2] - geom.size[1] - geom.size[0] == pytest.approx(0.0)
    assert h.pelvis_height_m + geom.pos[2] + geom.size[1] + geom.size[0] == pytest.approx(1.7)


def test_human_refuses_bad_parameters():
    with pytest.raises(ValueError, match="coincide"):
        Human(id=1, start_xy_m=(1, 1), aim_xy_m=(1, 1), speed_m_s=1.0)
    with pytest.raises(ValueError, match="speed_m_s"):
        Human(id=1, start_xy_m=(1, 1), aim_xy_m=(0, 0), speed_m_s=-1.0)
    with pytest.raises(ValueError, match="both or neither"):
        Human(id=1, start_xy_m=(1, 1), aim_xy_m=(0, 0), speed_m_s=1.0, accel_s=2.0)
    with pytest.raises(ValueError, match="id"):
        Human(id=0, start_xy_m=(1, 1), aim_xy_m=(0, 0), speed_m_s=1.0)


def test_human_pauses_where_and_as_long_as_told_then_lunges():
    # From x = −5 m at 1 m/s (from t = 0.5 s), standing 3 m along the path (x = −2 m) for 2.5 s,
    # then on at 2 m/s (ramp 0.3 s).
    h = Human(id=1, start_xy_m=(-5.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=1.0, start_s=0.5,
              pause_at_m=3.0, pause_s=2.5, resume_speed_m_s=2.0, resume_ramp_s=0.3)
    t_stop, t_go = h.pause_window_s
    assert t_go - t_stop == pytest.approx(2.5)
    # it walks at full speed until it slows down, 0.4 s (ramp_s) before it stands
    assert np.linalg.norm(h.state(t_stop - h.ramp_s - 0.01)[1]) == pytest.approx(1.0)
    assert np.linalg.norm(h.state(t_stop - h.ramp_s / 2)[1]) == pytest.approx(0.5)
    for t in np.linspace(t_stop, t_go, 11):
        p, v = h.state(t)
        assert p[:2] == pytest.approx([-2.0, 0.0], abs=1e-9)
        assert np.linalg.norm(v) == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.norm(h.state(t_stop - 0.05)[1]) > 0.0 and np.linalg.norm(h.state(t_go + 0.05)[1]) > 0.0
    ts = np.arange(0.0, t_go + 2.0, 1e-3)
    speed = np.array([np.linalg.norm(h.state(t)[1]) for t in ts])
    assert np.max(np.abs(np.diff(speed))) < 0.03  # continuous through the stop and the lunge
    assert np.linalg.norm(h.state(t_go + 0.3)[1]) == pytest.approx(2.0)
    for t in (t_stop - 0.2, t_go + 0.1, t_go + 1.0):
        assert np.allclose(h.state(t)[1], fd_velocity(h, t), atol=1e-5)
    # 2 m from the stop to the aim point, 0.3 m of it in the 0.3 s ramp: 0.3 + 1.7/2 s; and the
    # stop itself: at 3.5 s it starts slowing (0.5 s start, 0.2 s lost in the ramp, 2.8 m at 1 m/s)
    assert (t_stop, t_go) == pytest.approx((3.9, 6.4))
    assert h.aim_time_s == pytest.approx(t_go + 0.3 + 1.7 / 2.0)
    assert h.state(h.aim_time_s)[0][:2] == pytest.approx([0.0, 0.0], abs=1e-9)
    plain = Human(id=1, start_xy_m=(-5.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=1.0)
    assert plain.pause_window_s is None
    # walking on at its own speed by default
    calm = Human(id=1, start_xy_m=(-5.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=1.0, pause_at_m=2.0, pause_s=1.0)
    assert np.linalg.norm(calm.state(calm.pause_window_s[1] + 1.0)[1]) == pytest.approx(1.0)


def test_human_refuses_a_bad_pause():
    kw = dict(id=1, start_xy_m=(-5.0, 0.0), aim_xy_m=(0.0, 0.0), speed_m_s=1.0)
    with pytest.raises(ValueError, match="needs pause_at_m"):
        Human(**kw, pause_s=1.0)
    with pytest.raises(ValueError, match="exclude each other"):
        Human(**kw, pause_s=1.0, pause_at_m=2.0, accel_s=1.0, speed2_m_s=2.0)
    with pytest.raises(ValueError, match="pause_at_m 0.2: must be >= speed_m_s"):
        Human(**kw, pause_s=1.0, pause_at_m=0.2)
    with pytest.raises(ValueError, match="pause_s"):
        Human(**kw, pause_s=-1.0, pause_at_m=2.0)


# ------------------------------------------------------------------------------------ stick


def test_stick_tip_keeps_its_height_and_stops_after_its_stroke():
    s = Stick(id=1, start_xy_m=(0.0, 1.5), aim_xy_m=(0.0, 0.0), height_m=0.25, speed_m_s=2.0,
              stroke_m=0.3, start_s=1.0)
    ts = np.arange(0.0, 5.0, 1e-3)
    tips = np.array([s.state(t)[0] for t in ts])
    speeds = np.array([np.linalg.norm(s.state(t)[1]) for t in ts])
    assert np.allclose(tips[:, 2], 0.25)
    assert np.allclose(tips[:, 0], 0.0)
    assert np.allclose(tips[ts <= 1.0], (0.0, 1.5, 0.25))
    assert speeds.max() == pytest.approx(2.0)
    assert np.max(np.abs(np.diff(speeds))) < 0.05  # smooth start and stop
    assert s.stop_s == pytest.approx(1.0 + 1.8 / 2.0 + s.ramp_s)
    after = ts >= s.stop_s
    assert np.allclose(tips[after], (0.0, -0.3, 0.25)) and np.allclose(speeds[after], 0.0)
    assert s.state(s.aim_time_s)[0][1] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(s.state(1.5)[1], fd_velocity(s, 1.5), atol=1e-6)
    assert np.allclose(s.state(2.0)[1], fd_velocity(s, 2.0), atol=1e-4)  # stopping


def test_stick_retracts_back_to_its_start():
    s = Stick(id=1, start_xy_m=(1.5, 0.0), aim_xy_m=(0.0, 0.0), height_m=0.4, speed_m_s=1.5,
              retract=True, hold_s=0.5)
    back = s.stop_s + s.hold_s + s.travel_m / 1.5 + s.ramp_s
    assert np.allclose(s.state(s.stop_s + 0.25)[0], (-0.3, 0.0, 0.4))
    assert np.allclose(s.state(back + 0.01)[0], (1.5, 0.0, 0.4))
    assert np.allclose(s.state(back + 1.0)[1], 0.0)


def test_stick_shaft_trails_the_tip_and_closest_point_is_on_it():
    s = Stick(id=1, start_xy_m=(2.0, 0.0), aim_xy_m=(0.0, 0.0), height_m=0.3, speed_m_s=1.0,
              start_s=5.0, length_m=1.2)
    # tip at (2, 0, 0.3), shaft toward +x up to x = 3.2 (the poke moves toward -x)
    assert np.allclose(s.closest_point(0.0, (2.6, 1.0, 0.3)), (2.6, 0.0, 0.3))
    assert np.allclose(s.closest_point(0.0, (0.0, 0.0, 0.3)), (2.0, 0.0, 0.3))
    assert np.allclose(s.closest_point(0.0, (9.0, 0.0, 1.0)), (3.2, 0.0, 0.3))
    assert s.surface_distance_m(0.0, (2.5, 0.5, 0.3)) == pytest.approx(0.48)
    (geom,) = s.shape  # capsule axis along body x (the poke direction), centred behind the tip
    assert geom.type == "capsule" and geom.size == (0.02, 0.6) and geom.pos == (-0.6, 0.0, 0.0)
    w, x, y, z = s.quat(0.0)
    assert (w, z) == pytest.approx((0.0, 1.0), abs=1e-12)  # yaw pi: body x points to -x of W


# ------------------------------------------------------------------------------------ static


def test_static_box_never_moves_and_closest_point_is_on_the_box():
    b = Static(id=4, center_m=(2.0, 0.0, 0.5), size_m=(1.0, 0.4, 1.0), yaw_rad=math.pi / 2)
    assert not b.dynamic and b.kind == "static" and b.role == "clutter" and b.radius_m == 0.0
    assert np.allclose(b.state(0.0)[0], b.state(10.0)[0]) and np.allclose(b.state(3.0)[1], 0)
    # turned 90 deg: 0.4 m along x of W, 1.0 m along y
    assert np.allclose(b.closest_point(0.0, (0.0, 0.0, 0.3)), (1.8, 0.0, 0.3))
    assert np.allclose(b.closest_point(0.0, (2.0, 3.0, 2.0)), (2.0, 0.5, 1.0))
    assert b.surface_distance_m(0.0, (2.0, 0.0, 0.5)) == pytest.approx(0.0)
    assert b.shape[0].size == (0.5, 0.2, 0.5)


def test_geom_and_profile_checks():
    with pytest.raises(ValueError, match="geom type"):
        Geom("cylinder", (0.1, 0.2))
    with pytest.raises(ValueError, match="2 finite numbers"):
        Geom("capsule", (0.1,))
    prof = SpeedProfile(((1.0, 2.0, 0.4), (3.0, -2.0, 0.4)))
    ts = np.linspace(0.0, 4.0, 40001)
    integral = np.concatenate([[0.0], np.cumsum(np.diff(ts) * 0.5 * (
        np.array([prof.speed(t) for t in ts[1:]]) + np.array([prof.speed(t) for t in ts[:-1]])))])
    assert np.allclose(integral, [prof.distance(t) for t in ts], atol=1e-6)
    assert prof.distance(10.0) == pytest.approx(4.0)
    assert prof.distance(prof.time_at(1.7)) == pytest.approx(1.7)
    with pytest.raises(ValueError, match="stops"):
        prof.time_at(5.0)
