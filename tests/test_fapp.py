"""The FAPP baseline (``--method fapp``) on synthetic MID-360 frames: a ball's visible surface
sampled at 20 Hz while the controller ticks at 50 Hz, the robot standing at the origin.

It must track a ball with the right velocity, evade one on a collision course only once its
time to contact is within ``fapp.trigger_ttc_s``, stepping across its path to the side the robot
is on, and never evade a ball that misses, recedes or stands still; delete a track
``fapp.delete_after_frames`` frames after its last update; respect the 0.8 m association gate;
and its Kalman filter must be filterpy's on the same measurements (filterpy is a test
dependency only: the runtime module must not import it).
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, replace

import numpy as np
import pytest

from aprebot.core.frames import LidarFrame, Odometry, rig_from_config
from aprebot.core.messages import Perception, RobotState
from aprebot.methods import check_method
from aprebot.methods.fapp import ConstantVelocityKF, Fapp, FappTracker, _Track, closest_approach

TICK_S = 0.02      # control period (50 Hz)
FRAME_S = 0.05     # LiDAR period (lidar.rate_hz 20)
ROBOT_Z_M = 0.30   # base height: the ground is at z = 0 (lidar_tracking.base_height_m)
SENSOR_W = np.array([0.0, 0.0, ROBOT_Z_M + 0.10])  # robot.lidar_mount_xyz_m, no rotation


def make(config) -> Fapp:
    return check_method("fapp").factory(config, rig_from_config(config))


def odom(t_s: float) -> Odometry:
    return Odometry(t_s, np.array([0.0, 0.0, ROBOT_Z_M]), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))


@dataclass
class Ball:
    """A sphere of ``radius_m`` whose centre moves from ``p0`` (W, m) at ``v`` (m/s)."""

    p0: tuple
    v: tuple = (0.0, 0.0, 0.0)
    radius_m: float = 0.2

    def center(self, t_s: float) -> np.ndarray:
        return np.asarray(self.p0, dtype=float) + np.asarray(self.v, dtype=float) * t_s

    def surface(self, t_s: float, rng, n: int = 40) -> np.ndarray:
        """``n`` points (W) on the half of the sphere that faces the sensor, 1 cm range noise."""
        c = self.center(t_s)
        d = rng.normal(size=(4 * n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d = d[d @ (SENSOR_W - c) > 0][:n]
        return c + d * (self.radius_m + rng.normal(0.0, 0.01, (len(d), 1)))


def ground(rng, n: int = 200) -> np.ndarray:
    """Ground returns (z = 0) 1-6 m around the robot: a frame that is never empty."""
    a, r = rng.uniform(-np.pi, np.pi, n), rng.uniform(1.0, 6.0, n)
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(n)])


def frame_of(t_s: float, objects, rng) -> LidarFrame:
    pts = np.vstack([ground(rng)] + [o.surface(t_s, rng) for o in objects]) - SENSOR_W  # W → L
    n = len(pts)
    return LidarFrame(t_s, pts.astype(np.float32), np.zeros(n, np.float32), np.zeros(n, np.float32))


def run(source: Fapp, objects, t_end_s: float, seed: int = 0):
    """Tick at 50 Hz to ``t_end_s``; a frame of ``objects`` stamped every 50 ms reaches the first
    tick at or after its stamp. Yields (t, perception, decision) each tick."""
    rng = np.random.default_rng(seed)
    next_frame = 0
    for k in range(int(round(t_end_s / TICK_S)) + 1):
        t = k * TICK_S
        lidar = None
        if t >= next_frame * FRAME_S - 1e-9:
            lidar = frame_of(next_frame * FRAME_S, objects, rng)
            next_frame += 1
        perception = source.update(t, odom(t), lidar, None)
        yield t, perception, source.step(perception)


def nearest_track(perception: Perception, p: np.ndarray):
    """(row, horizontal distance) of the reported track nearest ``p``; (None, inf) when none."""
    tr = perception.lidar
    if not len(tr):
        return None, np.inf
    d = np.hypot(tr.p[:, 0] - p[0], tr.p[:, 1] - p[1])
    k = int(np.argmin(d))
    return k, float(d[k])


# -- a ball on a collision course -----------------------------------------------------------


def test_a_ball_on_a_collision_course_is_tracked_and_evaded_inside_the_ttc_across_its_path(cfg):
    ttc = cfg.fapp.trigger_ttc_s
    ball = Ball((3.8, 0.35, 0.6), (-2.0, 0.0, 0.0))  # its path runs 0.35 m left of the robot (miss < 0.7 m)
    t_ca_true = lambda t: 1.9 - t  # noqa: E731  it passes x = 0 at 1.9 s
    # it comes within reach (robot radius + ball radius + margin) sqrt(reach² − 0.35²)/2 s earlier
    reach = cfg.robot.radius_m + ball.radius_m + cfg.fapp.trigger_margin_m
    t_contact_true = lambda t: t_ca_true(t) - np.sqrt(reach ** 2 - 0.35 ** 2) / 2.0  # noqa: E731
    source = make(cfg)
    ticks = list(run(source, [ball], 2.8))

    # tracked with the right velocity (FAPP's loose Q follows the centroid's noisy finite
    # differences: ~0.13 m/s RMS across the path here), and reported predicted to each tick
    err = []
    for t, perception, _ in ticks:
        if 0.6 <= t <= 1.4:
            k, d = nearest_track(perception, ball.center(t))
            assert k is not None and d < 0.25, t
            err.append(perception.lidar.v[k, :2] - [-2.0, 0.0])
    err = np.array(err)
    assert np.abs(err.mean(axis=0)).max() < 0.1 and np.sqrt((err ** 2).mean(axis=0)).max() < 0.25
    assert np.abs(err).max() < 0.6
    between = [(t, p) for t, p, _ in ticks if 1.0 <= t <= 1.1]
    (t0, p0), (t1, p1) = between[0], between[1]
    k0, _ = nearest_track(p0, ball.center(t0))
    k1 = int(np.flatnonzero(p1.lidar.ids == p0.lidar.ids[k0])[0])
    assert p1.lidar.p[k1, 0] < p0.lidar.p[k0, 0]  # moved on between frames too

    evading = [(t, p, d) for t, p, d in ticks if d.behaviour == "retreat"]
    assert evading, "never evaded a ball coming straight at it"
    t_trig = evading[0][0]
    assert 0.3 < t_contact_true(t_trig) <= ttc + 0.1, t_trig  # inside the TTC, not at the last moment
    for t, perception, d in evading:
        if t > 1.85:
            break
        assert d.beta == 1.0 and d.threat >= 0.45 and d.yaw_rate == 0.0
        (row,) = np.flatnonzero(perception.lidar.ids == d.target_id)
        assert np.hypot(*d.v_cmd) == pytest.approx(cfg.fapp.max_speed_m_s, rel=1e-6)
        # across the target's path (the robot's yaw is 0: body = W): its estimated one exactly,
        # the true one (along −x) within the estimate's direction error
        assert np.dot(d.v_cmd, perception.lidar.v[row, :2]) == pytest.approx(0.0, abs=1e-9)
        assert abs(d.v_cmd[0]) < 0.3 * cfg.fapp.max_speed_m_s
        assert d.v_cmd[1] < 0  # the robot is right of the path (y = 0 < 0.35): it steps right
    # still stepping just after the ball went by (the hold), idle once it is well past
    assert any(d.behaviour == "retreat" for t, _, d in ticks if 1.95 <= t <= 2.0)
    assert all(d.behaviour == "scan" and not np.any(d.v_cmd) for t, _, d in ticks if t >= 2.5)
    assert all(d.threat < 0.5 for t, _, d in ticks if t < t_trig)


def test_the_side_follows_the_path_and_head_on_is_the_robots_left(cfg):
    source = make(cfg)
    path_v = np.array([-2.0, 0.0])  # coming along −x
    u = path_v / np.linalg.norm(path_v)

    def step_w(w, miss, yaw):  # the evasion direction in W that the chosen side gives
        return source._choose_side(path_v, w, miss, yaw) * np.array([-u[1], u[0]])

    # the side of the path the robot is on (w: from the path's closest point to the robot)
    assert step_w(np.array([0.0, -0.3]), 0.3, 0.0) == pytest.approx([0.0, -1.0])
    assert step_w(np.array([0.0, 0.3]), 0.3, 0.0) == pytest.approx([0.0, 1.0])
    assert step_w(np.array([0.0, 0.3]), 0.3, np.pi) == pytest.approx([0.0, 1.0])  # heading plays no part
    # head-on: the robot's own left, whatever its heading (yaw 0: +y; yaw π: −y)
    assert step_w(np.zeros(2), 0.0, 0.0) == pytest.approx([0.0, 1.0])
    assert step_w(np.array([0.0, -0.01]), 0.01, np.pi) == pytest.approx([0.0, -1.0])


def track(track_id: int, p_xy, v_xy, t_s: float, r_m: float = 0.25) -> _Track:
    """A confirmed track at ``p_xy`` (m, W, z 0.9) moving at ``v_xy`` (m/s), state at ``t_s``."""
    kf = ConstantVelocityKF(np.array([*p_xy, 0.9]), 0.09, 0.4)
    kf.x[3:5] = v_xy
    return _Track(track_id, kf, t_s, kf.x[:3].copy(), t_s, r_m, hits=5)


def test_the_engagement_holds_and_a_takeover_never_turns_back_across_the_path(cfg):
    """Track 1 (path 0.3 m left of the robot) triggers: the robot steps right. It then vanishes
    and track 2, a second track of the same walker whose path runs 0.25 m to the robot's right,
    triggers during the hold: the robot goes on stepping right. Alone, later, track 2 sends it left."""
    hold = cfg.fapp.hold_s
    source = make(cfg)
    still = Perception(0.0, RobotState.at_rest())

    def at(t: float):
        return source.step(replace(still, t=t))

    source.tracker._tracks = [track(1, (1.2, 0.3), (-1.5, 0.0), 0.0)]
    d = at(0.0)
    assert d.behaviour == "retreat" and d.target_id == 1 and d.v_cmd == pytest.approx([0.0, -1.0])
    source.tracker._tracks = []  # gone: the step goes on for the hold, then stops
    assert at(hold - 0.01).behaviour == "retreat" and at(hold - 0.01).v_cmd == pytest.approx([0.0, -1.0])
    source.tracker._tracks = [track(2, (1.2 - 1.5 * (hold - 0.01), -0.25), (-1.5, 0.0), hold - 0.01)]
    d = at(hold)
    assert d.target_id == 2 and d.v_cmd == pytest.approx([0.0, -1.0])  # not back across to +y
    source.tracker._tracks = []
    assert at(2 * hold + 0.02).behaviour == "scan"
    source.tracker._tracks = [track(3, (1.2, -0.25), (-1.5, 0.0), 3.0)]
    d = at(3.0)
    assert d.target_id == 3 and d.v_cmd == pytest.approx([0.0, 1.0])  # a fresh engagement: its own side


def test_closest_approach():
    t_ca, miss, w = closest_approach(np.array([[-4.0, -0.5], [1.0, 0.0], [0.0, -2.0]]),
                                     np.array([[-2.0, 0.0], [-1.0, 0.0], [1.0, 0.0]]))
    assert t_ca == pytest.approx([2.0, -1.0, 0.0])
    assert miss == pytest.approx([0.5, 0.0, 2.0])
    assert w[0] == pytest.approx([0.0, -0.5])


# -- no trigger -----------------------------------------------------------------------------


@pytest.mark.parametrize("ball, moving", [
    (Ball((3.8, 1.5, 0.6), (-2.0, 0.0, 0.0)), True),   # passes 1.5 m to the side
    (Ball((0.9, 0.0, 0.6), (2.0, 0.0, 0.0)), True),    # leaves
    (Ball((1.0, 0.1, 0.3), (0.0, 0.0, 0.0)), False),   # stands in front of the robot
], ids=["miss", "receding", "static"])
def test_a_ball_that_misses_recedes_or_stands_still_is_tracked_but_not_evaded(cfg, ball, moving):
    source = make(cfg)
    speeds = []
    for t, perception, d in run(source, [ball], 1.6):
        assert d.behaviour == "scan" and not np.any(d.v_cmd) and d.target_id is None, t
        k, dist = nearest_track(perception, ball.center(t))
        if 0.4 <= t <= 1.4 and dist < 0.3:  # (later the receding ball leaves the 8 × 8 m ROI)
            speeds.append(np.hypot(*perception.lidar.v[k, :2]))
    assert len(speeds) > 0.8 * (1.4 - 0.4) / TICK_S  # it was there to evade
    if moving:
        assert speeds == pytest.approx([2.0] * len(speeds), abs=0.3)
    else:  # the centroid's jitter alone: now and then over fapp.dynamic_speed_m_s, never a trigger
        assert np.median(speeds) < 0.5 * cfg.fapp.dynamic_speed_m_s


# -- track life cycle and association -------------------------------------------------------


def test_a_track_is_deleted_twenty_frames_after_its_last_update(cfg):
    n = cfg.fapp.delete_after_frames
    source = make(cfg)
    rng = np.random.default_rng(1)
    ball = Ball((2.0, 1.0, 0.5))
    for j in range(10):
        source.update(j * FRAME_S, odom(j * FRAME_S), frame_of(j * FRAME_S, [ball], rng), None)
    ids = source.tracks(10 * FRAME_S).ids
    assert len(ids) == 1
    (tr,) = source.tracker.tracks
    # the ball is gone: ground points only. The cloud still holds its last frame for
    # lidar_tracking.accumulate_s (the base class's window), which updates the track once more.
    j, last_update = 10, None
    while True:
        out = source.update(j * FRAME_S, odom(j * FRAME_S), frame_of(j * FRAME_S, [], rng), None)
        assert source.new_cloud
        if len(source.cloud.points_w):
            assert tr.last_det_t == pytest.approx(j * FRAME_S)
        else:
            last_update = last_update if last_update is not None else j - 1
            if j < last_update + n:
                assert out.lidar.ids.tolist() == ids.tolist(), j
            else:
                break
        j += 1
    assert last_update <= 10 + round(cfg.lidar_tracking.accumulate_s / FRAME_S)
    assert len(out.lidar) == 0  # the 20th frame without an update
    # frames that never come count by time: 20 frame periods (and half one) after the last update
    source = make(cfg)
    source.update(0.0, odom(0.0), frame_of(0.0, [ball], rng), None)
    assert len(source.update(n * FRAME_S, odom(n * FRAME_S), None, None).lidar) == 1
    assert len(source.update((n + 1) * FRAME_S, odom((n + 1) * FRAME_S), None, None).lidar) == 0


def test_two_balls_keep_their_own_tracks(cfg):
    balls = [Ball((2.0, 1.5, 0.6), (0.0, -1.0, 0.0)), Ball((3.5, 1.5, 0.6), (0.0, -1.0, 0.0))]
    source = make(cfg)
    ids_at = {}
    for t, perception, _ in run(source, balls, 1.5):
        if t >= 0.2:
            assert len(perception.lidar) == 2, t
            for b, ball in enumerate(balls):
                k, d = nearest_track(perception, ball.center(t))
                assert d < 0.25, t
                ids_at.setdefault(b, set()).add(int(perception.lidar.ids[k]))
    assert len(ids_at[0]) == 1 and len(ids_at[1]) == 1 and ids_at[0] != ids_at[1]


def static_tracker(config, p_xy) -> FappTracker:
    """A tracker that has seen detections at the points ``p_xy`` (list of (x, y), z 0.5) for six frames."""
    tracker = FappTracker(config)
    c = np.array([[x, y, 0.5] for x, y in p_xy])
    for j in range(6):
        tracker.step(j * FRAME_S, c, np.full(len(c), 0.2))
    return tracker


@pytest.mark.parametrize("jump_m, same", [(0.5, True), (0.75, True), (0.85, False), (1.2, False)])
def test_the_association_gate(cfg, jump_m, same):
    """A detection within the 0.8 m gate of a track's prediction updates it; beyond, it starts a
    new track and the old one coasts on."""
    tracker = static_tracker(cfg, [(2.0, 2.0)])
    (old,) = [tr.id for tr in tracker.tracks]
    tracker.step(6 * FRAME_S, np.array([[2.0 + jump_m, 2.0, 0.5]]), np.array([0.2]))
    ids = [tr.id for tr in tracker.tracks]
    if same:
        assert ids == [old] and tracker.tracks[0].misses == 0
        assert tracker.tracks[0].kf.x[0] > 2.0 + 0.5 * jump_m  # pulled to the detection
    else:
        assert len(ids) == 2 and ids[0] == old and tracker.tracks[0].misses == 1
        assert tracker.tracks[1].kf.x[0] == pytest.approx(2.0 + jump_m)


def test_association_is_greedy_nearest_first(cfg):
    """Tracks A (x 0) and B (x 1); detections at x 0.6 and 1.75. The nearest pair (B, 0.6) goes
    first, so 1.75 is left to start a track (0.75 from B, which is taken) and A misses; an
    optimal assignment would have paired A-0.6 and B-1.75."""
    tracker = static_tracker(cfg, [(0.0, 3.0), (1.0, 3.0)])
    a, b = (tr.id for tr in tracker.tracks)
    tracker.step(6 * FRAME_S, np.array([[0.6, 3.0, 0.5], [1.75, 3.0, 0.5]]), np.array([0.2, 0.2]))
    by_id = {tr.id: tr for tr in tracker.tracks}
    assert len(by_id) == 3 and by_id[a].misses == 1 and by_id[b].misses == 0
    assert by_id[b].last_c[0] == pytest.approx(0.6)
    (new,) = set(by_id) - {a, b}
    assert by_id[new].last_c[0] == pytest.approx(1.75)


# -- robustness -----------------------------------------------------------------------------


def test_bad_or_missing_frames_never_raise_and_tracks_coast(cfg):
    source = make(cfg)
    rng = np.random.default_rng(3)
    ball = Ball((3.0, 0.0, 0.6), (-1.0, 0.0, 0.0))
    for j in range(8):
        source.update(j * FRAME_S, odom(j * FRAME_S), frame_of(j * FRAME_S, [ball], rng), None)
    before = source.tracks(0.35)
    bad = [None, LidarFrame.empty(0.40), LidarFrame(0.45, np.zeros((5, 2), np.float32), np.zeros(5), np.zeros(5)),
           LidarFrame(0.50, np.full((4, 3), np.nan, np.float32), np.zeros(4), np.zeros(4)),
           LidarFrame(0.10, np.ones((4, 3), np.float32), np.zeros(4), np.zeros(4))]  # out of order
    for i, lidar in enumerate(bad):
        t = 0.40 + 0.05 * i
        out = source.update(t, odom(t), lidar, None)
        d = source.step(out)
        assert d.behaviour in ("scan", "retreat")
    after = source.tracks(0.60)
    assert after.ids.tolist() == before.ids.tolist()
    assert after.p[0, 0] == pytest.approx(before.p[0, 0] - 0.25, abs=0.1)  # coasted at −1 m/s
    assert source.stats()["lidar_frames_skipped"] >= 3
    # a robot state that is not finite holds it still
    d = source.step(Perception(0.6, RobotState(np.array([np.nan, 0.0, 0.3]), np.zeros(3), 0.0)))
    assert d.behaviour == "scan" and not np.any(d.v_cmd)


@pytest.mark.integration
def test_the_runtime_module_imports_neither_filterpy_nor_matplotlib():
    code = ("import sys, aprebot.methods.fapp; "
            "bad = [m for m in ('filterpy', 'matplotlib') if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


# -- the Kalman filter against filterpy -----------------------------------------------------

@pytest.fixture(scope="module")
def kalman():
    return pytest.importorskip("filterpy.kalman")


def filterpy_kf(kalman, p, z0: np.ndarray):
    kf = kalman.KalmanFilter(dim_x=6, dim_z=6)
    kf.x = np.r_[z0, 0.0, 0.0, 0.0]
    kf.P = np.diag([p.meas_noise_pos_m2] * 3 + [p.init_vel_sigma_m_s ** 2] * 3)
    kf.H = np.eye(6)
    kf.R = np.diag([p.meas_noise_pos_m2] * 3 + [p.meas_noise_vel_m2_s2] * 3)
    return kf


def detections(n: int, seed: int):
    """Uneven stamps (a skipped frame now and then) and noisy centroids of a walker turning."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.r_[0.0, rng.choice([0.05, 0.05, 0.05, 0.10], n - 1) + rng.uniform(-0.004, 0.004, n - 1)])
    c = np.column_stack([3.0 - 1.2 * t + 0.1 * t ** 2, 0.5 * np.sin(t), 0.9 + 0.0 * t])
    return t, c + rng.normal(0.0, 0.01, c.shape)


def _beside_filterpy(kalman, tracker_config, reference_config, t, c) -> list:
    """Feed one detection a frame to a FappTracker (of ``tracker_config``) and to filterpy's
    6-state filter (``reference_config``'s Q and R) with the measurement [centroid,
    finite-difference velocity]; (frame index, the track's state x and covariance P, filterpy's x
    and P) after each frame from the second."""
    tracker = FappTracker(tracker_config)
    tracker.step(t[0], c[:1], np.array([0.2]))
    p, frame_period_s = reference_config.fapp, 1.0 / reference_config.lidar.rate_hz
    kf = filterpy_kf(kalman, p, c[0])
    out = []
    for k in range(1, len(t)):
        dt = t[k] - t[k - 1]
        kf.predict(F=ConstantVelocityKF.transition(dt), Q=p.process_noise * dt / frame_period_s * np.eye(6))
        kf.update(np.r_[c[k], (c[k] - c[k - 1]) / dt])
        tracker.step(t[k], c[k:k + 1], np.array([0.2]))
        (tr,) = tracker.tracks
        out.append((k, tr.kf.x.copy(), tr.kf.P.copy(), kf.x.ravel().copy(), kf.P.copy()))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_the_trackers_filter_is_filterpys_on_the_same_measurements(cfg, kalman, seed):
    """FappTracker on one detection a frame, against filterpy's 6-state filter fed the same
    measurement [centroid, finite-difference velocity] with Q = q·I·dt/T and R = FAPP's."""
    t, c = detections(30, seed)
    for k, x, P, ref_x, ref_P in _beside_filterpy(kalman, cfg, cfg, t, c):
        assert x == pytest.approx(ref_x, abs=1e-9), k
        assert P == pytest.approx(ref_P, abs=1e-12, rel=1e-9), k
    assert x[3:5] == pytest.approx([-1.2 + 0.2 * t[-1], 0.5 * np.cos(t[-1])], abs=0.35)


def test_the_position_only_update_is_filterpys(kalman):
    """ConstantVelocityKF's update with a position-only H (a second detection at one stamp)."""
    rng = np.random.default_rng(4)
    mine = ConstantVelocityKF(np.array([1.0, 2.0, 0.5]), 0.09, 4.0)
    ref = kalman.KalmanFilter(dim_x=6, dim_z=3)
    ref.x, ref.P = mine.x.copy(), mine.P.copy()
    H, R = np.eye(3, 6), 0.09 * np.eye(3)
    for k in range(10):
        dt = rng.uniform(0.03, 0.12)
        mine.predict(dt, 0.1)
        ref.predict(F=ConstantVelocityKF.transition(dt), Q=0.1 * np.eye(6))
        z = np.array([1.0 + 0.5 * k * 0.05, 2.0, 0.5]) + rng.normal(0.0, 0.05, 3)
        mine.update(z, R, H)
        ref.update(z, R=R, H=H)
        assert mine.x == pytest.approx(ref.x.ravel(), abs=1e-10) and mine.P == pytest.approx(ref.P, abs=1e-12)


def test_the_comparison_would_catch_a_wrong_noise(cfg, kalman):
    """Doubling R's velocity term makes the tracker part from filterpy: the check above can fail."""
    wrong = cfg.with_sets([f"fapp.meas_noise_vel_m2_s2={2 * cfg.fapp.meas_noise_vel_m2_s2}"])
    t, c = detections(15, 0)
    *_, (_, x, _, ref_x, _) = _beside_filterpy(kalman, wrong, cfg, t, c)
    assert np.abs(x - ref_x).max() > 1e-3
