"""The Go2 world of a trial (aprebot_sim.world.scene, aprebot_sim.backend.SimRobot) with real obstacles: standing up,
LiDAR and RGB-D geometry against the true scene, contacts, joint energy and the oracle tracks."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.frames import LidarFrame, RGBDFrame, VelocityCommand
from aprebot.core.transforms import Transform
import aprebot_sim.backend
from aprebot_sim.backend import SimRobot
from aprebot_sim.world.go2 import HULL_GEOM_GROUP, Go2Settings
from aprebot_sim.actors.obstacles import Ball, Human, Static, Stick
from aprebot_sim.scenarios.catalog import load_scenario
from aprebot_sim.world.scene import CLEARANCE_RANGE_M

HUMAN_XY = (3.0, 0.0)  # a person standing still 3 m in front of the robot's start
HUMAN_R, HUMAN_H = 0.25, 1.7


def standing_human(oid: int = 1) -> Human:
    # start_s far beyond any test: the person never moves
    return Human(id=oid, start_xy_m=HUMAN_XY, aim_xy_m=(0.0, 0.0), speed_m_s=1.0, start_s=1e3,
                 radius_m=HUMAN_R, height_m=HUMAN_H)


def tick(robot: SimRobot, n: int, command: VelocityCommand = VelocityCommand()) -> list:
    """Send ``command`` and step ``n`` ticks; the truth sample of each tick."""
    out = []
    for _ in range(n):
        robot.send(command)
        robot.wait_tick()
        out.append(robot.truth())
    return out


def world_from_body(robot: SimRobot) -> Transform:
    d = robot.world.data
    return Transform.from_pose(robot.go2.base_position(d), robot.go2.base_quat(d))


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    s = np.clip(((points - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + s[:, None] * ab), axis=1)


def robot_surface_distance(robot: SimRobot, points: np.ndarray) -> np.ndarray:
    """Signed distance (m, < 0 inside) from world points to the nearest collision primitive of the
    robot (the LiDAR's rays never test the body hulls)."""
    m, d = robot.model, robot.world.data
    out = np.full(len(points), np.inf)
    for g in robot.go2.robot_geom_ids:
        if m.geom_group[g] == HULL_GEOM_GROUP:
            continue
        q = (points - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)  # in the geom's frame
        size, kind = m.geom_size[g], m.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            dist = np.linalg.norm(q, axis=1) - size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axial = np.clip(q[:, 2], -size[1], size[1])
            dist = np.linalg.norm(q - np.c_[np.zeros((len(q), 2)), axial], axis=1) - size[0]
        else:
            if kind == mujoco.mjtGeom.mjGEOM_BOX:
                e = np.abs(q) - size
            elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
                e = np.c_[np.linalg.norm(q[:, :2], axis=1) - size[0], np.abs(q[:, 2]) - size[1]]
            else:
                raise AssertionError(f"robot geom {g} has an unexpected type {kind}")
            dist = np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)
        out = np.minimum(out, dist)
    return out


def latest_lidar_frame(robot: SimRobot, ticks: int = 15) -> LidarFrame | None:
    frame = None
    for _ in range(ticks):
        robot.send(VelocityCommand())
        robot.wait_tick()
        frame = robot.lidar() or frame
    return frame


# --------------------------------------------------------------------------------- standing


def test_robot_stands_up_from_a_real_scenario(cfg):
    trial = load_scenario("front_human").sample(3)
    with SimRobot(trial, cfg) as robot:
        d = robot.world.data
        assert robot.control_period_s == pytest.approx(0.02)
        assert robot.now_s() == 0.0  # the trial clock starts after the settle
        z0 = robot.go2.base_position(d)[2]
        samples = tick(robot, 50)  # 1 s of zero command
        assert robot.now_s() == pytest.approx(1.0)
        assert not robot.health().fallen
        assert not any(s.fallen for s in samples)
        heights = np.array([s.robot_p[2] for s in samples])
        assert 0.22 < heights.min() and heights.max() < 0.40  # Go2 trunk stands ~0.3 m high
        assert abs(heights[-1] - z0) < 0.03
        p = robot.go2.base_position(d)
        assert math.hypot(p[0] - trial.robot_start.x_m, p[1] - trial.robot_start.y_m) < 0.1
        assert np.linalg.norm(samples[-1].robot_v) < 0.1
        assert robot.go2.tilt_rad(d) < 0.1
        # odometry sees the same (noisy) pose
        odom = robot.odometry()
        assert odom.t_s == pytest.approx(robot.now_s())
        assert np.linalg.norm(odom.p - p) < 0.05


# --------------------------------------------------------------------------------- sensors


@pytest.fixture(scope="module")
def sensed(gl, cfg, make_trial):
    """A standing robot with a person 3 m ahead, a box to its left and a held ball, sensors on:
    the latest LiDAR frame and RGB-D frame after 0.3 s, and the robot (still at that instant)."""
    box = Static(id=2, center_m=(0.5, 2.5, 0.3), size_m=(0.6, 0.6, 0.6))
    ball = Ball(id=3, start_m=(-3.0, -3.0, 1.0), aim_m=(0.0, 0.0, 0.3), speed_m_s=3.0, start_s=1e3)
    # a 10 Hz frame sweeps the whole field of view (at 20 Hz a frame holds part of the elevation sweep)
    cfg = cfg.with_sets(["lidar.rate_hz=10", "lidar.points_per_frame=20000"])
    robot = SimRobot(make_trial(standing_human(1), box, ball), cfg)
    robot.enable_sensors(lidar=True, camera=True)
    lidar = rgbd = None
    for _ in range(15):  # 0.3 s: two LiDAR frames (10 Hz) and a few RGB-D frames (15 Hz)
        robot.send(VelocityCommand())
        robot.wait_tick()
        lidar = robot.lidar() or lidar
        rgbd = robot.rgbd() or rgbd
    yield robot, lidar, rgbd
    robot.close()


def test_lidar_frame_hits_the_scene_never_the_robot(sensed):
    robot, frame, _ = sensed
    assert isinstance(frame, LidarFrame)
    assert len(frame) > 500
    assert frame.points.shape == (len(frame), 3) and np.all(np.isfinite(frame.points))
    assert robot.lidar() is None  # a frame is handed out once
    # the robot stands still: points measured during the frame are in today's sensor pose
    world_from_lidar = world_from_body(robot).compose(robot.rig.body_from_lidar)
    pts = world_from_lidar.apply(frame.points.astype(float))
    # nothing but the robot lies within 1 m of its base (the floor is seen from ≥ 3 m: −7°)
    assert np.linalg.norm(pts - robot.go2.base_position(robot.world.data), axis=1).min() > 1.0
    assert robot_surface_distance(robot, pts).min() > 0.5
    # no point under the floor or inside the box; some on the floor
    assert pts[:, 2].min() > -0.1
    assert np.sum(np.abs(pts[:, 2]) < 0.05) > 50
    box = robot.obstacles[1]
    # the range noise (σ 0.02 m along the ray) allows 5σ
    inside_box = np.all(np.abs(pts - np.array(box.center_m)) < np.array(box.size_m) / 2 - 0.10, axis=1)
    assert not inside_box.any()


@pytest.mark.integration
def test_lidar_pitched_down_sees_past_its_body_never_onto_it(make_trial):
    # pitched down 0.5 rad, the MID-360's lowest rays (−7° − 29°) sweep the trunk and the legs
    config = load_config(sets=["robot.lidar_mount_rpy_rad=[0.0, 0.5, 0.0]", "lidar.rate_hz=10",
                               "lidar.points_per_frame=20000"])  # a frame sweeps all elevations
    with SimRobot(make_trial(standing_human(1)), config) as robot:
        robot.enable_sensors(lidar=True, camera=False)
        frame = latest_lidar_frame(robot)
        assert isinstance(frame, LidarFrame) and len(frame) > 500
        pts = world_from_body(robot).compose(robot.rig.body_from_lidar).apply(frame.points.astype(float))
        base = robot.go2.base_position(robot.world.data)
        # the floor right around the robot is seen (within 1 m of the base) ...
        assert np.sum(np.linalg.norm(pts - base, axis=1) < 1.0) > 50
        # ... but no return comes from the robot's own geoms (σ_range = 2 cm)
        assert robot_surface_distance(robot, pts).min() > 0.1


def test_lidar_points_lie_on_the_human_capsule(sensed):
    robot, frame, _ = sensed
    pts = world_from_body(robot).compose(robot.rig.body_from_lidar).apply(frame.points.astype(float))
    a = np.array([*HUMAN_XY, HUMAN_R])
    b = np.array([*HUMAN_XY, HUMAN_H - HUMAN_R])
    dist = segment_distance(pts, a, b)
    near = dist < HUMAN_R + 0.3
    assert near.sum() >= 30  # the person is hit ...
    # ... on its surface (σ_range = 2 cm), never inside it
    assert np.all(np.abs(dist[near] - HUMAN_R) < 0.08)
    assert np.median(np.abs(dist[near] - HUMAN_R)) < 0.03
    # the hits are on the side facing the sensor
    sensor = world_from_body(robot).apply(robot.rig.body_from_lidar.t)
    assert np.all(np.linalg.norm(pts[near, :2] - sensor[:2], axis=1)
                  < np.linalg.norm(np.array(HUMAN_XY) - sensor[:2]) + 0.05)


def test_rgbd_depth_at_the_human_is_the_true_distance(sensed, cfg):
    robot, _, frame = sensed
    assert isinstance(frame, RGBDFrame)
    h, w = cfg.camera.height_px, cfg.camera.width_px
    assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth_m.shape == (h, w)
    k = frame.intrinsics
    assert (k.width, k.height) == (w, h)
    rk = robot.rig.intrinsics
    assert (rk.width, rk.height) == (w, h)
    assert k.fx == pytest.approx(rk.fx, rel=1e-4) and k.cx == pytest.approx(rk.cx, abs=0.01)
    assert k.fy == pytest.approx(rk.fy, rel=1e-4) and k.cy == pytest.approx(rk.cy, abs=0.01)
    assert k.hfov_rad == pytest.approx(math.radians(cfg.camera.hfov_deg), rel=1e-3)

    world_from_cam = world_from_body(robot).compose(robot.rig.body_from_camera)
    cam = world_from_cam.t
    axis_pt = np.array([*HUMAN_XY, cam[2]])  # the person's axis at the camera's height
    pc = world_from_cam.inverse().apply(axis_pt)
    u, v = rk.project(pc)[0]
    assert 0 <= u <= w - 1 and 0 <= v <= h - 1
    # the ray through that pixel meets the surface r before the axis (a horizontal ray)
    ray = (axis_pt - cam) / np.linalg.norm(axis_pt - cam)
    surface = cam + (np.linalg.norm(axis_pt - cam) - HUMAN_R) * ray
    z_true = float(world_from_cam.inverse().apply(surface)[2])
    assert 2.4 < z_true < 2.9
    iu, iv = int(round(u)), int(round(v))
    patch = frame.depth_m[iv - 1:iv + 2, iu - 1:iu + 2]
    valid = patch[patch > 0]
    assert valid.size >= 5  # a few random holes at most
    assert float(np.median(valid)) == pytest.approx(z_true, abs=0.04)
    # beside the person (well left of it in the image) there is no such near depth
    side = frame.depth_m[iv, max(iu - 120, 0)]
    assert side == 0.0 or side > z_true + 1.0


# ------------------------------------------------------------------------ contacts and energy


def _ball_trial_contacts(config, make_trial, aim_y: float) -> tuple[list[bool], bool]:
    ball = Ball(id=1, start_m=(2.5, aim_y, 0.35), aim_m=(0.0, aim_y, 0.3), speed_m_s=4.0, start_s=0.1)
    with SimRobot(make_trial(ball), config) as robot:
        robot.truth()  # clear what the settle left
        samples = tick(robot, 60)  # 1.2 s: the ball passes x = 0 at ~0.7 s
        passed = ball.state(robot.now_s())[0][0] < -0.5
        return [bool(s.contact[0]) for s in samples], passed


def test_a_ball_thrown_at_the_base_contacts_the_robot(cfg, make_trial):
    contacts, passed = _ball_trial_contacts(cfg, make_trial, 0.0)
    assert passed
    assert any(contacts)
    first = contacts.index(True)
    assert 0.45 < 0.02 * first < 0.85  # when the ball reaches the trunk, not at the start


def test_a_ball_passing_two_metres_aside_never_contacts(cfg, make_trial):
    contacts, passed = _ball_trial_contacts(cfg, make_trial, 2.0)
    assert passed
    assert not any(contacts)


@pytest.mark.integration
def test_walking_into_a_wall_contacts_it_with_every_moving_obstacle_far(cfg, make_trial):
    far = Human(id=1, start_xy_m=(8.0, 8.0), aim_xy_m=(9.0, 8.0), speed_m_s=1.0, start_s=1e3)
    wall = Static(id=2, center_m=(1.2, 0.0, 0.5), size_m=(0.2, 3.0, 1.0))  # its face at x = 1.1 m
    with SimRobot(make_trial(far, wall), cfg) as robot:
        robot.truth()
        samples = tick(robot, 150, VelocityCommand(0.6, 0.0, 0.0))
    assert samples[-1].robot_p[0] < 0.9  # the wall stopped it
    assert not any(s.contact[0] for s in samples)
    assert any(s.contact[1] for s in samples)


def _stick_at_the_waist(config, make_trial, monkeypatch, hulls: bool) -> list:
    """A stick poked at the side of the standing robot's waist (x = −0.07 m, between the hips, at
    trunk height), stopping with its rounded end 0.08 m from the centre line: inside the real
    trunk (0.097 m half-width), 0.033 m outside the trunk's collision box (0.047 m)."""
    monkeypatch.setattr(aprebot_sim.backend, "Go2Settings", lambda: Go2Settings(body_hulls=hulls))
    with SimRobot(make_trial(standing_human()), config) as probe:
        z = float(probe.go2.base_position(probe.world.data)[2])  # the standing trunk's height
    stick = Stick(id=1, start_xy_m=(-0.07, 1.2), aim_xy_m=(-0.07, 0.6), height_m=z, speed_m_s=1.0,
                  stroke_m=0.5, start_s=0.1)  # the tip stops at y = 0.1, its cap reaching 0.08
    with SimRobot(make_trial(stick), config) as robot:
        robot.truth()
        return tick(robot, 100)


@pytest.mark.integration
def test_obstacles_hit_the_real_size_body_not_just_the_collision_primitives(cfg, make_trial, monkeypatch):
    real = _stick_at_the_waist(cfg, make_trial, monkeypatch, hulls=True)
    assert any(s.contact[0] for s in real)
    assert min(s.body_clearance_m[0] for s in real) == 0.0
    bare = _stick_at_the_waist(cfg, make_trial, monkeypatch, hulls=False)  # what the walking model alone has
    assert not any(s.contact[0] for s in bare)
    assert 0.02 < min(s.body_clearance_m[0] for s in bare) < 0.045


@pytest.mark.integration
def test_clearance_to_the_body_and_the_base_orientation_are_sampled(cfg, make_trial):
    # a person walking past 1.0 m from the robot's centre line, and a box 3 m behind it
    walker = Human(id=1, start_xy_m=(3.5, 1.0), aim_xy_m=(0.0, 1.0), speed_m_s=1.5, start_s=0.0)
    box = Static(id=2, center_m=(-3.0, 0.0, 0.25), size_m=(0.5, 0.5, 0.5))
    with SimRobot(make_trial(walker, box), cfg) as robot:
        robot.truth()
        samples = tick(robot, 250)
    clear = np.array([s.body_clearance_m for s in samples])
    assert clear.shape == (250, 2) and (clear >= 0.0).all() and (clear <= CLEARANCE_RANGE_M).all()
    assert not any(s.contact.any() for s in samples)
    # walking past: farther than the range at first, nearest as it passes, then farther again
    assert clear[0, 0] == CLEARANCE_RANGE_M and clear[-1, 0] == CLEARANCE_RANGE_M
    nearest = clear[:, 0].min()
    # its surface passes 1.0 − 0.25 m from the centre line; the body reaches ~0.15-0.2 m to the side
    assert 0.75 - 0.25 < nearest < 0.75 - 0.13
    # the box: its face 2.75 m from the base, beyond the range all along
    assert (clear[:, 1] == CLEARANCE_RANGE_M).all()
    for s in samples:
        q = np.asarray(s.robot_quat)
        assert q.shape == (4,) and np.linalg.norm(q) == pytest.approx(1.0)
        yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
        assert math.remainder(yaw - s.robot_yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_energy_is_positive_and_larger_when_walking(cfg, make_trial):
    far = Human(id=1, start_xy_m=(8.0, 8.0), aim_xy_m=(9.0, 8.0), speed_m_s=1.0, start_s=1e3)
    with SimRobot(make_trial(far), cfg) as robot:
        robot.truth()
        standing = [s.energy_increment_j for s in tick(robot, 50)]
        walking = [s.energy_increment_j for s in tick(robot, 75, VelocityCommand(0.5, 0.0, 0.0))]
        v = robot.go2.base_velocity_world(robot.world.data)
    assert all(e >= 0.0 for e in standing + walking)
    assert all(math.isfinite(e) for e in standing + walking)
    assert np.mean(standing) > 0.0  # holding the pose still costs some work
    assert np.mean(walking[25:]) > 10 * np.mean(standing)
    assert 0.3 < math.hypot(v[0], v[1]) < 0.8  # it did walk


# ---------------------------------------------------------------------------------- oracle


def test_oracle_tracks_are_the_true_moving_obstacles(cfg, make_trial):
    walker = Human(id=1, start_xy_m=(4.0, 3.0), aim_xy_m=(4.0, -3.0), speed_m_s=1.0, start_s=0.0,
                   ramp_s=0.0)
    box = Static(id=2, center_m=(-2.0, 0.0, 0.25), size_m=(0.5, 0.5, 0.5))
    ball = Ball(id=3, start_m=(2.0, 2.0, 0.5), aim_m=(0.0, 0.0, 0.3), speed_m_s=3.0, start_s=1e3)
    with SimRobot(make_trial(walker, box, ball), cfg) as robot:
        tick(robot, 25)
        t = robot.now_s()
        tracks, near_cam = robot.oracle_tracks()
        cam = world_from_body(robot).apply(robot.rig.body_from_camera.t)
    assert t == pytest.approx(0.5)
    assert tracks.ids.tolist() == [1, 3]  # the static box is not a track
    assert tracks.labels == ("human", "ball")
    assert tracks.r.tolist() == [walker.radius_m, ball.radius_m]
    # the walker started at (4, 3) at 1 m/s toward −y without a ramp: at 0.5 s it is at y = 2.5
    np.testing.assert_allclose(tracks.p[0], [4.0, 2.5, walker.pelvis_height_m], atol=1e-9)
    np.testing.assert_allclose(tracks.v[0], [0.0, -1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(tracks.p[1], [2.0, 2.0, 0.5], atol=1e-9)  # held ball
    np.testing.assert_allclose(tracks.v[1], 0.0, atol=1e-9)
    assert near_cam.shape == (2, 3)
    # the walker's nearest point to the camera is on its axis at the camera's height
    np.testing.assert_allclose(near_cam[0], [4.0, 2.5, cam[2]], atol=1e-9)
    np.testing.assert_allclose(near_cam[1], [2.0, 2.0, 0.5], atol=1e-9)  # a ball's core is its centre
    assert 0.28 < cam[2] < 0.42  # the camera rides on the standing trunk


def test_oracle_tracks_without_moving_obstacles_are_empty(cfg, make_trial):
    box = Static(id=1, center_m=(2.0, 0.0, 0.25), size_m=(0.5, 0.5, 0.5))
    with SimRobot(make_trial(box), cfg) as robot:
        tracks, near_cam = robot.oracle_tracks()
        sample = robot.truth()
    assert len(tracks) == 0 and near_cam.shape == (0, 3)
    assert sample.obstacle_p.shape == (1, 3) and not sample.contact.any()


# ------------------------------------------------------------------------- independent robots


@pytest.mark.integration
def test_robots_alive_at_once_walk_independently(cfg, make_trial):
    """Robots share the process's loaded walking policy but not its memory (the last action):
    a second robot standing up and walking must not change the first one's gait."""

    def walk(robot: SimRobot, n: int) -> np.ndarray:
        tick(robot, n, VelocityCommand(0.5, 0.0, 0.3))
        return robot.go2.base_position(robot.world.data)

    trial = make_trial(standing_human())
    with SimRobot(trial, cfg) as alone:
        expected = walk(alone, 30)
    with SimRobot(trial, cfg) as first:
        walk(first, 15)
        with SimRobot(trial, cfg) as second:
            walk(second, 1)
            got = walk(first, 15)
    np.testing.assert_array_equal(got, expected)


def test_privileged_static_occupancy_is_the_clutter_around_the_robot(cfg):
    """The oracle's Perception.static_xy on clutter_walk: cells of the static map's grid that the
    wall and the boxes cover, within the export radius of the robot; no cell elsewhere."""
    from aprebot.perception.modes import build_perception

    lt = cfg.lidar_tracking
    cell, radius = lt.static_cell_m, lt.static_export_radius_m
    assert radius > 0
    trial = load_scenario("clutter_walk").sample(0)
    boxes = [o for o in trial.obstacles if isinstance(o, Static)]
    with SimRobot(trial, cfg) as robot:
        perception = build_perception("privileged", cfg, robot.rig, oracle=robot.oracle_tracks)
        frame = perception.update(robot.now_s(), robot.odometry(), None, None)
        odom = robot.odometry()
        far = robot.oracle_tracks.static_xy(odom.p[:2], 50.0, cell)  # every clutter cell
        nothing = robot.oracle_tracks.static_xy(odom.p[:2], 0.0, cell)
    cells = frame.static_xy
    assert cells.shape[1] == 2 and len(cells) > 20
    assert nothing.shape == (0, 2)
    np.testing.assert_allclose(cells / cell - 0.5, np.round(cells / cell - 0.5), atol=1e-9)  # on the grid
    assert (np.hypot(*(cells - odom.p[:2]).T) <= radius + 1e-9).all()
    assert len(np.unique(cells, axis=0)) == len(cells)
    # every cell overlaps a box's footprint (its centre within half a cell's diagonal of it) ...
    def gap(xy, box):
        return math.hypot(*(np.asarray(box.closest_point(0.0, (*xy, box.center_m[2])))[:2] - xy))
    for xy in far:
        assert min(gap(xy, b) for b in boxes) <= cell * math.sqrt(0.5) + 1e-9
    # ... and every grid cell whose centre lies inside a box is there: none is missed
    lo, hi = far.min(axis=0) - 1.0, far.max(axis=0) + 1.0
    gx, gy = np.meshgrid(np.arange(np.floor(lo[0] / cell), np.ceil(hi[0] / cell)) * cell + cell / 2,
                         np.arange(np.floor(lo[1] / cell), np.ceil(hi[1] / cell)) * cell + cell / 2, indexing="ij")
    have = {tuple(np.round(c / cell - 0.5).astype(int)) for c in far}
    for xy in np.column_stack([gx.ravel(), gy.ravel()]):
        if min(gap(xy, b) for b in boxes) == 0.0:
            assert tuple(np.round(xy / cell - 0.5).astype(int)) in have
    # the wall on the robot's left is in view; the moving person is not clutter
    wall = boxes[0]
    assert any(gap(xy, wall) == 0.0 for xy in cells)
    assert frame.lidar.ids.tolist() == [1] and 1 not in [b.id for b in boxes]
    person = trial.primary.state(0.0)[0][:2]
    assert np.hypot(*(far - person).T).min() > trial.primary.radius_m
