"""``--perception lidar+camera`` on generated frames: the camera pipeline with a scripted detector
(boxes given per frame), the hand-over to a LiDAR track's id, coasting through a missed frame,
and bad RGB-D frames. The detector itself is tested in test_detector.py, on the simulator's
renders in tests/sim."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.messages import Perception, RobotState, TrackSet
from aprebot.perception.camera.pipeline import CameraPipeline, LidarCameraPerception
from aprebot.perception.camera.detector import Detections, Detector
from aprebot.perception.fusion import Fusion, los_frame
from aprebot.core.frames import Odometry, RGBDFrame, SensorRig
from aprebot.core.transforms import Transform
from camera_scenes import CAM_H, INTR, WORLD_FROM_CAM, scene, sphere_box

BALL_R = 0.11
BODY_FROM_CAMERA = Transform.mount(0.3, 0.0, 0.05, optical=True)
RIG = SensorRig(Transform.mount(0.0, 0.0, 0.1), BODY_FROM_CAMERA, INTR)
#: odometry that puts the camera exactly where camera_scenes renders from
ODOM_P = np.array([-0.3, 0.0, CAM_H - 0.05])


class ScriptedDetector(Detector):
    """Returns the boxes it is given for each call, in order ([] : nothing found)."""

    labels = ("human", "ball", "stick")

    def __init__(self, frames):
        self.frames = list(frames)
        self.calls = 0

    def detect(self, rgb):
        boxes = self.frames[min(self.calls, len(self.frames) - 1)]
        self.calls += 1
        if not boxes:
            return Detections.empty()
        xyxy = np.array([b[0] for b in boxes], np.float32)
        return Detections(xyxy, np.array([b[1] for b in boxes], np.float32),
                          np.array([self.labels.index(b[2]) for b in boxes], np.int64), tuple(b[2] for b in boxes))


def odom(t):
    return Odometry(t, ODOM_P.copy(), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))


def ball_at(t, v=(-2.0, 0.0, 2.5), p0=(3.0, 0.2, 0.6)):
    """A thrown ball (in flight, under gravity) at ``t`` s."""
    return np.asarray(p0) + np.asarray(v) * t - np.array([0.0, 0.0, 4.905 * t * t])


def frame_of(t, centre):
    depth = scene([("sphere", centre, BALL_R)])
    return RGBDFrame(t, np.zeros((INTR.height, INTR.width, 3), np.uint8), depth, INTR)


def test_world_pose_of_the_camera_matches_the_test_scene():
    assert np.allclose(odom(0).world_from_body.compose(BODY_FROM_CAMERA).R, WORLD_FROM_CAM.R)
    assert np.allclose(odom(0).world_from_body.compose(BODY_FROM_CAMERA).t, WORLD_FROM_CAM.t)


def test_pipeline_measures_a_moving_ball_and_its_velocity(cfg):
    times = [k / 15 for k in range(8)]
    boxes = [[(sphere_box(ball_at(t), BALL_R), 0.9, "ball")] for t in times]
    pipe = CameraPipeline(cfg, RIG, ScriptedDetector(boxes))
    for t in times:
        obs = pipe.process(frame_of(t, ball_at(t)), WORLD_FROM_CAM, 0.0)
        assert len(obs) == 1 and np.linalg.norm(obs[0].p - ball_at(t)) < 0.02
    (tr,) = pipe.tracks.values()
    p, v = tr.state(times[-1] + 0.02)
    assert tr.label == "ball" and abs(tr.r_m - BALL_R) < 0.01
    assert np.linalg.norm(v - (-2.0, 0.0, 2.5 - 9.81 * (times[-1] + 0.02))) < 0.1  # v_z from the parabola: no lag
    assert np.linalg.norm(p - ball_at(times[-1] + 0.02)) < 0.03
    assert set(pipe.last_timing_ms) >= {"detect", "track", "segment", "state", "total"}


class FakeLidar:
    """Stands in for the LiDAR pathway: returns the tracks it is given (and keeps a pose buffer)."""

    def __init__(self, real, tracks):
        self.real, self.tracks = real, tracks
        self.pipeline = real.pipeline

    def update(self, t_s, odometry, lidar, rgbd):
        self.pipeline.poses.add(odometry)
        return Perception(t_s, RobotState(odometry.p, odometry.v, 0.0), self.tracks(t_s), TrackSet.empty())

    def stats(self):
        return {}


def mode_with(config, boxes, lidar_tracks) -> LidarCameraPerception:
    m = LidarCameraPerception(config, RIG, ScriptedDetector(boxes))
    m.lidar = FakeLidar(m.lidar, lidar_tracks)
    return m


def two_tracks(t):
    """LiDAR tracks 4 (on the ball, 10 cm off) and 8 (a second object 1 m to its left)."""
    b = ball_at(t)
    return TrackSet.from_arrays([4, 8], [b + (0.1, 0.0, 0.0), b + (0.0, 1.0, 0.0)],
                                [(-2.0, 0.0, 0.0), (0.0, 0.0, 0.0)], [0.2, 0.3])


def run_ticks(mode, n_ticks, frame_every=3, frame_fn=None):
    outs = []
    for k in range(n_ticks):
        t = 0.02 * k
        rgbd = (frame_fn or (lambda t: frame_of(t, ball_at(t))))(t) if k % frame_every == 0 else None
        outs.append(mode.update(t, odom(t), None, rgbd))
    return outs


def test_the_camera_reports_under_the_right_lidar_id_and_replaces_its_state(cfg):
    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    mode = mode_with(cfg, boxes, two_tracks)
    outs = run_ticks(mode, 30)
    assert len(outs[0].camera) == 0  # one frame is not enough to hand over (fusion.confirm_frames 2)
    last = outs[-1]
    assert last.camera.ids.tolist() == [4] and last.camera.labels == ("ball",)
    # the camera's across its ray; in range (here x) weighed against the LiDAR's 10 cm off
    assert np.linalg.norm(last.camera.p[0] - ball_at(last.t)) < 0.03
    assert last.lidar.ids.tolist() == [4, 8]  # the LiDAR keeps covering everything
    s = mode.stats()
    assert s["camera_frames_used"] == 10 and s["fusion_binds"] == 1 and s["camera_frames_bad"] == 0


def test_a_bound_track_combines_the_sensors_per_axis_of_the_line_of_sight(cfg):
    """The LiDAR's track 15 cm off to the side and 10 cm off in range (the ray runs along +x):
    the reported lateral position is the camera's, the range lies between the two, weighted
    by their variances; ``fusion.per_axis: false`` reports the camera's own state."""
    off = np.array([0.10, 0.15, 0.0])

    def lidar(t):
        return TrackSet.from_arrays([4], [ball_at(t) + off], [(-2.0, 0.0, 0.0)], [0.2])

    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    fused = run_ticks(mode_with(cfg, boxes, lidar), 30)[-1]
    alone = run_ticks(mode_with(load_config(sets=["fusion.per_axis=false"]), boxes, lidar), 30)[-1]
    assert fused.camera.ids.tolist() == alone.camera.ids.tolist() == [4]
    truth = ball_at(fused.t)
    err, err_alone = fused.camera.p[0] - truth, alone.camera.p[0] - truth
    assert abs(err_alone[0]) < 0.01 and abs(err_alone[1]) < 0.01  # the camera's own (noise-free depth)
    R = los_frame(fused.camera.p[0] - WORLD_FROM_CAM.t)
    along, across = R[:, 0] @ err, R[:, 1] @ err
    lidar_along, lidar_across = R[:, 0] @ off, R[:, 1] @ off
    assert abs(across) < 0.15 * abs(lidar_across)  # lateral: the camera's
    assert 0.05 * lidar_along < along < 0.6 * lidar_along  # range: between, the LiDAR weighed in


def test_a_missed_detection_keeps_the_camera_track(cfg):
    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    boxes[4] = []  # the detector misses the ball in frame 4
    mode = mode_with(cfg, boxes, two_tracks)
    outs = run_ticks(mode, 24)
    ids = [o.camera.ids.tolist() for o in outs[3:]]
    assert all(i == [4] for i in ids)  # bound from frame 1 on, through the miss
    assert len(mode.camera.tracks) == 1 and mode.camera.counts["tracks"] == 1


def test_the_camera_track_ends_after_the_gap(cfg):
    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(4)] + [[]] * 20
    mode = mode_with(cfg, boxes, two_tracks)
    outs = run_ticks(mode, 60)
    assert outs[10].camera.ids.tolist() == [4]
    gap = cfg.camera_state.max_gap_s
    assert all(len(o.camera) == 0 for o in outs if o.t > 0.18 + gap + 0.02)


@pytest.mark.parametrize("bad, why", [
    (lambda f: RGBDFrame(f.t_s, f.rgb[:, :, :2], f.depth_m, INTR), "rgb image"),
    (lambda f: RGBDFrame(f.t_s, f.rgb.astype(np.float32), f.depth_m, INTR), "rgb image"),
    (lambda f: RGBDFrame(f.t_s, f.rgb, f.depth_m[:100], INTR), "depth image"),
    (lambda f: RGBDFrame(f.t_s - 1.0, f.rgb, f.depth_m, INTR), "stale"),
    (lambda f: RGBDFrame(math.nan, f.rgb, f.depth_m, INTR), "non-finite"),
])
def test_bad_frames_are_counted_logged_once_and_skipped(cfg, bad, why, capsys):
    from aprebot.core.log import configure_logging

    configure_logging(level="info")
    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    mode = mode_with(cfg, boxes, two_tracks)
    run_ticks(mode, 30, frame_fn=lambda t: bad(frame_of(t, ball_at(t))) if 0.2 < t < 0.5 else frame_of(t, ball_at(t)))
    s = mode.stats()
    assert s["camera_frames_bad"] == 5 and s["camera_frames_used"] == 5
    err = capsys.readouterr().err
    assert err.count("camera_frame_skipped") == 1 and why in err


def test_an_out_of_order_frame_and_nan_depth(cfg):
    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    mode = mode_with(cfg, boxes, two_tracks)
    f0 = frame_of(0.0, ball_at(0.0))
    mode.update(0.0, odom(0.0), None, f0)
    mode.update(0.02, odom(0.02), None, f0)  # the same frame again
    depth = frame_of(0.06, ball_at(0.06)).depth_m
    depth[::2] = np.nan  # every other row lost: NaN is a hole
    out = mode.update(0.06, odom(0.06), None, RGBDFrame(0.06, f0.rgb, depth, INTR))
    s = mode.stats()
    assert s["camera_frames_bad"] == 1 and s["camera_frames_used"] == 2
    assert out.camera.ids.tolist() == [4]


def far_track_only(t):
    """Only LiDAR track 8, 1 m to the ball's left: the LiDAR misses the ball itself."""
    b = ball_at(t)
    return TrackSet.from_arrays([8], [b + (0.0, 1.0, 0.0)], [(0.0, 0.0, 0.0)], [0.3])


def test_a_camera_track_the_lidar_misses_is_reported_under_its_own_id(cfg):
    from aprebot.perception.fusion import camera_only_id, is_camera_only_id

    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    mode = mode_with(cfg, boxes, far_track_only)
    outs = run_ticks(mode, 30)
    need = Fusion(cfg.fusion, cfg.camera.rate_hz).camera_only_min_frames  # 3-D measurements before it is reported
    first = next(k for k, o in enumerate(outs) if len(o.camera))
    assert first == 3 * (need - 1)  # a frame every 3 ticks: reported at its need-th measurement
    (cid,) = mode.camera.tracks
    for o in outs[first:]:
        assert o.camera.ids.tolist() == [camera_only_id(cid)] == [-cid]
        assert is_camera_only_id(o.camera.ids[0]) and o.camera.ids[0] not in o.lidar.ids  # a range of its own
        assert o.lidar.ids.tolist() == [8]
    last = outs[-1]
    assert last.camera.labels == ("ball",) and np.linalg.norm(last.camera.p[0] - ball_at(last.t)) < 0.03
    s = mode.stats()
    assert s["camera_only_ticks"] == len(outs) - first and s["fusion_binds"] == 0


def test_a_camera_track_with_a_lidar_partner_is_not_reported_twice(cfg):
    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    mode = mode_with(cfg, boxes, two_tracks)
    outs = run_ticks(mode, 30)
    assert all(np.all(o.camera.ids > 0) for o in outs)  # pairing, then bound: never under a camera-only id
    assert mode.stats()["camera_only_ticks"] == 0


def test_camera_only_tracks_can_be_switched_off():
    config = load_config(sets=["fusion.camera_only=false"])
    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    outs = run_ticks(mode_with(config, boxes, far_track_only), 30)
    assert all(len(o.camera) == 0 for o in outs)


def test_a_camera_only_track_becomes_the_lidar_id_once_the_lidar_finds_it(cfg):
    boxes = [[(sphere_box(ball_at(k * 0.06), BALL_R), 0.9, "ball")] for k in range(20)]
    mode = mode_with(cfg, boxes, lambda t: far_track_only(t) if t < 0.25 else two_tracks(t))
    outs = run_ticks(mode, 30)
    ids = [o.camera.ids.tolist() for o in outs]
    assert ids[10][0] < 0 and ids[-1] == [4]  # camera-only, then bound to the LiDAR's track 4
    assert all(len(i) <= 1 for i in ids)  # never both at once
