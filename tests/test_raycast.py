"""The Raycast baseline (``--method raycast``, aprebot/methods/raycast.py) on scripted frames: a
robot standing at the origin (base 0.3 m up, the ground at z = 0), synthetic MID-360 frames fed
through ``update`` the way the mission loop does, then ``step``; plus the RMP formulas against a
hand computation for one ray."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.frames import LidarFrame, Odometry, rig_from_config
from aprebot.core.transforms import yaw_to_quat
from aprebot.methods import RAW_LIDAR, available_methods, build_method, check_method
from aprebot.methods.base import Cloud
from aprebot.methods.raycast import RaycastBaseline, nearest_rays, ray_rmp, resolve

TICK_S = 0.02   # the mission loop's control period
BASE_Z_M = 0.30  # base height: the ground is z = 0 with the default lidar_tracking.base_height_m
LIDAR_Z_M = 0.10  # robot.lidar_mount_xyz_m z: L = B shifted up by this


@pytest.fixture(scope="module")
def rig(cfg):
    return rig_from_config(cfg)


def make(config, rig) -> RaycastBaseline:
    return check_method("raycast").factory(config, rig)


def odom(t: float, xy=(0.0, 0.0), yaw: float = 0.0, v=(0.0, 0.0)) -> Odometry:
    return Odometry(float(t), np.array([xy[0], xy[1], BASE_Z_M]), yaw_to_quat(yaw),
                    np.array([v[0], v[1], 0.0]), np.zeros(3))


def frame(t: float, points_b) -> LidarFrame:
    """A LiDAR frame at ``t`` of points given in the body frame B (m)."""
    p = np.asarray(points_b, dtype=np.float32).reshape(-1, 3) - np.float32([0.0, 0.0, LIDAR_Z_M])
    z = np.zeros(p.shape[0], dtype=np.float32)
    return LidarFrame(float(t), p, z, z)


def wall(x_m: float, half_width_m: float = 1.0, axis: int = 0, n: int = 41):
    """A vertical wall of points in B at ``x_m`` along ``axis`` (0: ahead/behind, 1: left/right),
    from 0.2 m to 1.0 m above the ground."""
    s, h = np.meshgrid(np.linspace(-half_width_m, half_width_m, n), np.linspace(0.2, 1.0, 9))
    z = h.ravel() - BASE_Z_M
    pts = np.column_stack([np.full(s.size, x_m), s.ravel(), z]) if axis == 0 else \
        np.column_stack([s.ravel(), np.full(s.size, x_m), z])
    return pts


def run(b: RaycastBaseline, ticks: int, points_b=None, t0: float = 0.0, **odom_kw):
    """``ticks`` control ticks, a frame of ``points_b`` on the first; the decisions."""
    out = []
    for k in range(ticks):
        t = t0 + k * TICK_S
        lidar = frame(t, points_b) if (k == 0 and points_b is not None) else None
        out.append(b.step(b.update(t, odom(t, **odom_kw), lidar, None)))
    return out


# ------------------------------------------------------------------ registry and config


def test_raycast_is_registered_with_raw_lidar_input(cfg, rig):
    info = check_method("raycast")
    assert info.perception == RAW_LIDAR and info.factory is not None
    assert "raycast" in available_methods()
    source, controller = build_method("raycast", cfg, rig)
    assert source is controller and isinstance(source, RaycastBaseline)
    assert source.needs_lidar and not source.needs_camera


def test_config_has_the_published_defaults(cfg, rig):
    rc = cfg.raycast
    assert (rc.eta_rep, rc.eta_damp, rc.nu_rep_m, rc.nu_damp_m) == (88.0, 140.0, 1.2, 1.2)
    assert (rc.epsilon_damp, rc.c_softmax, rc.radius_m) == (0.1, 0.2, 2.4)
    for key in ("rays", "rest_metric", "rest_time_s", "evade_speed_m_s", "max_speed_m_s"):
        assert key in rc
    assert make(cfg, rig).params is rc  # the baseline reads its section itself


# ------------------------------------------------------------------ direction of the command


def test_wall_ahead_backs_away(cfg, rig):
    d = run(make(cfg, rig), 5, wall(1.2))
    v = d[-1].v_cmd
    assert v[0] < -0.3 and abs(v[1]) < 0.05 * abs(v[0])
    assert d[-1].behaviour == "retreat" and d[-1].yaw_rate == 0.0 and d[-1].skill is None


def test_points_on_the_left_push_right(cfg, rig):
    v = run(make(cfg, rig), 5, wall(1.0, 0.5, axis=1))[-1].v_cmd
    assert v[1] < -0.3 and abs(v[0]) < 0.05 * abs(v[1])


def test_points_behind_push_forward(cfg, rig):
    v = run(make(cfg, rig), 5, wall(-1.0, 0.5))[-1].v_cmd
    assert v[0] > 0.3


def test_the_command_is_in_the_body_frame(cfg, rig):
    # yawed +90°: a wall on the robot's right (body -y) lies at W +x; the push is to body +y
    v = run(make(cfg, rig), 5, wall(-1.0, 0.5, axis=1), yaw=math.pi / 2)[-1].v_cmd
    assert v[1] > 0.3 and abs(v[0]) < 0.05 * v[1]


def test_symmetric_walls_cancel_sideways(cfg, rig):
    both = np.vstack([wall(1.0, 0.5, axis=1), wall(-1.0, 0.5, axis=1)])
    v = run(make(cfg, rig), 5, both)[-1].v_cmd
    assert np.all(np.abs(v) < 1e-6)


# ------------------------------------------------------------------ nothing near: zero, never raise


def test_nothing_within_the_radius_is_zero_and_scan(cfg, rig):
    ring = np.array([[3.0 * math.cos(a), 3.0 * math.sin(a), 0.3] for a in np.linspace(0, 2 * math.pi, 72)])
    for d in run(make(cfg, rig), 10, np.vstack([ring, wall(2.6)])):
        assert np.all(d.v_cmd == 0.0) and d.behaviour == "scan" and d.yaw_rate == 0.0


def test_no_cloud_empty_and_bad_frames_give_zero(cfg, rig):
    b = make(cfg, rig)
    d = b.step(b.update(0.0, odom(0.0), None, None))  # no frame yet
    assert b.cloud is None and np.all(d.v_cmd == 0.0) and d.behaviour == "scan"
    d = b.step(b.update(0.02, odom(0.02), LidarFrame.empty(0.02), None))  # an empty frame
    assert np.all(d.v_cmd == 0.0)
    nan = np.array([[np.nan, 0.0, 0.3], [1.0, np.inf, 0.3], [np.nan] * 3])
    d = b.step(b.update(0.04, odom(0.04), frame(0.04, nan), None))  # only non-finite points
    assert np.all(d.v_cmd == 0.0) and d.behaviour == "scan"
    assert b.stats()["lidar_frames_skipped"] == 1  # the empty one; the NaN frame cleans to nothing


def test_a_cloud_set_directly_with_nans_is_safe(cfg, rig):
    b = make(cfg, rig)
    pw = np.array([[np.nan, 0.0, 0.5], [1.0, np.nan, 0.5], [1.0, 0.0, 0.5]])
    b.cloud = Cloud(0.0, pw, pw, odom(0.0))
    d = b.step(b.update(0.0, odom(0.0), None, None))
    assert np.all(np.isfinite(d.v_cmd)) and d.v_cmd[0] < 0  # the one finite hit, ahead
    b.cloud = Cloud.empty(0.02, odom(0.02))
    d = b.step(b.update(0.02, odom(0.02), None, None))
    assert np.all(np.isfinite(d.v_cmd))


# ------------------------------------------------------------------ magnitude: distance and speed


def first_tick_speed(config, rig, x_m: float, **odom_kw) -> float:
    return float(np.hypot(*run(make(config, rig), 1, wall(x_m, 0.3), **odom_kw)[0].v_cmd))


def test_the_command_grows_as_the_hit_comes_closer(cfg, rig):
    speeds = [first_tick_speed(cfg, rig, x) for x in (2.3, 2.0, 1.6, 1.2, 0.8)]
    assert speeds[0] > 0 and all(a < b for a, b in zip(speeds, speeds[1:]))


def test_an_approaching_point_grows_the_command(cfg, rig):
    # a small cluster walks in from 2.3 m at 1 m/s, one frame every 50 ms
    b = make(cfg, rig)
    blob = np.array([[0.0, dy, dz] for dy in (-0.1, 0.0, 0.1) for dz in (0.0, 0.3)])
    speeds, behaviours = [], []
    for k in range(60):
        t = k * TICK_S
        lidar = frame(t, blob + [2.3 - 1.0 * t, 0.0, 0.0]) if k % 5 == 0 and 2.3 - t > 0.6 else None
        d = b.step(b.update(t, odom(t), lidar, None))
        speeds.append(float(np.hypot(*d.v_cmd)))
        behaviours.append(d.behaviour)
    assert speeds[0] < 0.05 and behaviours[0] == "scan"
    assert speeds[20] > speeds[5] and max(speeds) > 0.5
    assert all(a <= b + 1e-12 for a, b in zip(speeds, speeds[1:]))  # always pushed, never slowed
    assert "retreat" in behaviours and behaviours.index("retreat") > 0


def test_the_damper_brakes_motion_toward_the_hit_only(cfg, rig):
    still = first_tick_speed(cfg, rig, 1.2)
    toward = first_tick_speed(cfg, rig, 1.2, v=(0.6, 0.0))
    away = first_tick_speed(cfg, rig, 1.2, v=(-0.6, 0.0))
    assert toward > still * 1.2
    assert away == pytest.approx(still)


def test_rays_follow_the_robot_between_frames(cfg, rig):
    # the odometry moves the robot 0.8 m toward a wall seen once at 2.2 m: the rays come closer
    b = make(load_config(sets=["raycast.max_speed_m_s=3"]), rig)  # no clipping in the comparison
    b.step(b.update(0.0, odom(0.0), frame(0.0, wall(2.2, 0.3)), None))
    n_far = b.n_rays
    a_far = b.v_cmd.copy()
    b.step(b.update(0.02, odom(0.02, xy=(0.8, 0.0)), None, None))
    a_near = b.v_cmd - a_far
    assert b.n_rays >= n_far and a_near[0] < a_far[0] < 0  # more braking per tick once closer


def test_speed_is_limited(cfg, rig):
    for d in run(make(cfg, rig), 20, wall(0.5, 0.5)):
        assert np.hypot(*d.v_cmd) <= cfg.raycast.max_speed_m_s + 1e-9


def test_the_command_decays_to_zero_once_the_hit_is_gone(cfg, rig):
    b = make(cfg, rig)
    run(b, 10, wall(1.2))
    assert np.hypot(*b.v_cmd) > 0.5
    d = run(b, 200, wall(3.0), t0=10 * TICK_S)  # a new frame: nothing within 2.4 m
    speeds = [float(np.hypot(*x.v_cmd)) for x in d]
    assert all(a >= b for a, b in zip(speeds, speeds[1:]))
    assert speeds[-1] == 0.0 and d[-1].behaviour == "scan"
    assert d[0].behaviour == "retreat"  # the decaying command still counts until under evade_speed_m_s
    k = next(i for i, s in enumerate(speeds) if s < cfg.raycast.evade_speed_m_s)
    assert all(x.behaviour == "scan" for x in d[k:])
    tau = cfg.raycast.rest_time_s  # the rest policy alone: v ← v·(1 - dt/τ) each tick
    assert speeds[25] / speeds[0] == pytest.approx((1 - TICK_S / tau) ** 25, rel=1e-9)


def test_evading_uses_the_speed_threshold(cfg, rig):
    high = load_config(sets=["raycast.evade_speed_m_s=0.5"])
    d = run(make(high, rig), 6, wall(2.1, 0.3))
    speeds = [float(np.hypot(*x.v_cmd)) for x in d]
    assert [x.behaviour for x in d] == ["retreat" if s >= 0.5 else "scan" for s in speeds]
    assert d[0].behaviour == "scan" and 0 < speeds[0] < 0.5


# ------------------------------------------------------------------ the formulas


def test_one_ray_matches_the_rmp_formulas(cfg):
    p = cfg.raycast
    d, v_toward = 1.0, 0.5
    ray = np.array([[d * math.cos(0.3), d * math.sin(0.3), 0.0]])
    u = ray[0, :2] / d
    v = v_toward * u + 0.2 * np.array([-u[1], u[0]])  # plus a tangential part the damper ignores
    m, b = ray_rmp(ray, v, p)
    g = 88.0 * math.exp(-d / 1.2) + 140.0 / (d / 1.2 + 0.1) * v_toward ** 2
    s = g / (g + 0.2 * math.log(1 + math.exp(-0.4 * g)))
    k = (1 - d / 2.4) ** 2 * s * s / 360
    assert np.allclose(m, k * np.outer(u, u)) and np.allclose(b, -k * g * u)
    a = resolve(m, b, np.zeros(2), p)  # the rest metric dilutes it, along -u
    assert np.allclose(a, -g * u * k / (k + p.rest_metric))
    far = ray * (2.5 / d)
    assert np.all(ray_rmp(far, v, p)[0] == 0.0)  # beyond r: no weight


def test_nearest_rays_keeps_one_hit_per_azimuth_bin():
    pts = np.array([[1.0, 0.0, 0.3], [1.5, 0.001, 0.3], [2.0, 0.0, 0.0], [0.0, 1.0, 0.3], [5.0, 0.0, 0.0],
                    [np.nan, 0.0, 0.0]])
    rays = nearest_rays(pts, np.zeros(3), 0.0, 2.4, 360)
    assert rays.shape == (2, 3)
    assert {tuple(np.round(r, 6)) for r in rays} == {(1.0, 0.0, 0.3), (0.0, 1.0, 0.3)}
    yawed = nearest_rays(pts, np.array([1.0, 0.0, 0.0]), math.pi / 2, 2.4, 360)
    # seen from (1, 0) facing +y: (0, 1) is ahead-left at (1, 1); (1.5, 0) is 0.5 m to the right
    assert any(np.allclose(r, [1.0, 1.0, 0.3]) for r in yawed)
    assert any(np.allclose(r, [0.0, -0.5, 0.3], atol=0.01) for r in yawed)
