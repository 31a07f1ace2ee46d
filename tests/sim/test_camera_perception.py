"""The RGB-D pathway on the simulator's rendered frames, with the committed detector
(``aprebot/models/detector.onnx``): a ball is detected, segmented and placed within a few cm of
its true centre, also with a depth hole at the centre pixel; ByteTrack keeps a person's id
through a frame the detector misses; the fusion binds each camera track to the right one of two
LiDAR tracks in view; and, in the closed loop, a person approaching from the rear makes the
robot turn until the camera takes over, after which the decision runs on T^C."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial
from aprebot.core.messages import RobotState, TrackSet
from aprebot.perception.camera.pipeline import CameraPipeline
from aprebot.perception.fusion import Fusion
from aprebot.core.codec import read_ticks
from aprebot.core.frames import RGBDFrame, VelocityCommand, rig_from_config
from aprebot.decision.threat import assess
from aprebot_sim.backend import SimRobot
from aprebot_sim.actors.obstacles import Ball, Human

REPO = Path(__file__).resolve().parents[2]
TREE = REPO / "trees" / "aprebot.yaml"
BALL_XYZ = (2.5, 0.3, 0.5)  # a ball held still in front of the robot (m, W)
BALL_R = 0.11


def held_ball(oid=1, xyz=BALL_XYZ) -> Ball:
    return Ball(id=oid, start_m=xyz, aim_m=(0.0, 0.0, 0.5), speed_m_s=4.0, start_s=1e3, radius_m=BALL_R)


def walker(oid=1, start=(4.0, 1.5), aim=(4.0, -3.0), speed=0.8, start_s=0.0) -> Human:
    return Human(id=oid, start_xy_m=start, aim_xy_m=aim, speed_m_s=speed, start_s=start_s)


def render(config, trial, n_frames=1):
    """``n_frames`` consecutive RGB-D frames with the world ← camera pose odometry gives for each,
    the robot standing, and the true obstacle states at the last one."""
    rig = rig_from_config(config)
    out = []
    with SimRobot(trial, config) as robot:
        robot.enable_sensors(lidar=False, camera=True)
        while len(out) < n_frames:
            robot.send(VelocityCommand())
            robot.wait_tick()
            f = robot.rgbd()
            if f is not None:
                out.append((f, robot.odometry().world_from_body.compose(rig.body_from_camera), robot.truth()))
        truth, _ = robot.oracle_tracks()
    return out, truth


def ground_z(config, wfc, rig):
    return float(wfc.apply(-rig.body_from_camera.R.T @ rig.body_from_camera.t)[2]) - config.lidar_tracking.base_height_m


@pytest.fixture(scope="module")
def ball_frame(gl, cfg, make_trial):
    (item,), truth = render(cfg, make_trial(held_ball()))
    return item, truth


def test_a_ball_in_view_is_detected_segmented_and_placed(cfg, ball_frame):
    (frame, wfc, _), _ = ball_frame
    rig = rig_from_config(cfg)
    pipe = CameraPipeline(cfg, rig)
    obs = pipe.process(frame, wfc, ground_z(cfg, wfc, rig))
    assert len(pipe.last_detections) >= 1 and "ball" in pipe.last_detections.label
    (o,) = obs
    tr = pipe.tracks[o.id]
    assert tr.label == "ball"
    assert np.linalg.norm(o.p - BALL_XYZ) < 0.05, o.p
    assert abs(tr.r_m - BALL_R) < 0.03


def test_a_depth_hole_at_the_centre_pixel_does_not_break_segmentation(cfg, ball_frame):
    (frame, wfc, _), _ = ball_frame
    rig = rig_from_config(cfg)
    pipe = CameraPipeline(cfg, rig)
    det = pipe.detector.detect(frame.rgb)
    x1, y1, x2, y2 = det.xyxy[list(det.label).index("ball")]
    cu, cv = int(round(0.5 * (x1 + x2))), int(round(0.5 * (y1 + y2)))
    depth = frame.depth_m.copy()
    depth[cv - 2:cv + 3, cu - 2:cu + 3] = 0.0  # a 5 × 5 px hole over the centre
    obs = pipe.process(RGBDFrame(frame.t_s, frame.rgb, depth, frame.intrinsics), wfc, ground_z(cfg, wfc, rig))
    assert pipe.counts["masks_fallback_seed"] == 1
    (o,) = obs
    assert np.linalg.norm(o.p - BALL_XYZ) < 0.05, o.p


@pytest.mark.integration
def test_bytetrack_keeps_the_id_through_a_missed_detection(gl, cfg, make_trial):
    frames, _ = render(cfg, make_trial(walker()), n_frames=5)
    rig = rig_from_config(cfg)
    pipe = CameraPipeline(cfg, rig)
    ids = []
    for k, (f, wfc, _) in enumerate(frames):
        rgb = np.zeros_like(f.rgb) if k == 2 else f.rgb  # the detector sees nothing in frame 2
        obs = pipe.process(RGBDFrame(f.t_s, rgb, f.depth_m, f.intrinsics), wfc, ground_z(cfg, wfc, rig))
        ids.append([o.id for o in obs])
    assert ids[2] == []
    assert ids[0] == ids[1] == ids[3] == ids[4] and len(ids[0]) == 1
    assert pipe.tracks[ids[0][0]].label == "human"


@pytest.mark.integration
def test_fusion_attaches_each_camera_track_to_the_right_lidar_track(gl, cfg, make_trial):
    trial = make_trial(held_ball(1, (2.2, -0.5, 0.6)), walker(2, start=(3.5, 0.6), aim=(3.5, 5.0), start_s=1e3))
    frames, truth = render(cfg, trial, n_frames=3)
    rig = rig_from_config(cfg)
    pipe = CameraPipeline(cfg, rig)
    fusion = Fusion(cfg.fusion, cfg.camera.rate_hz)
    rng = np.random.default_rng(0)
    # LiDAR tracks 11 (on the person) and 17 (on the ball), each 10-20 cm off the truth
    true_p = {int(i): p for i, p in zip(truth.ids, truth.p)}
    lidar = TrackSet.from_arrays([11, 17], [true_p[2] + rng.uniform(-0.15, 0.15, 3), true_p[1] + rng.uniform(-0.15, 0.15, 3)],
                                 np.zeros((2, 3)), [0.3, 0.15])
    for f, wfc, _ in frames:
        obs = pipe.process(f, wfc, ground_z(cfg, wfc, rig))
        cam_from_world = wfc.inverse()

        def project(p):
            pc = cam_from_world.apply(p)
            return f.intrinsics.project(pc), pc[:, 2] > 0

        bound = fusion.update(obs, lidar, project)
    labels = {pipe.tracks[c].label: lid for c, lid in bound.items()}
    assert labels == {"ball": 17, "human": 11}


@pytest.mark.integration
def test_rear_approach_turns_until_the_camera_takes_over_and_decides_on_t_c(gl, cfg, tmp_path):
    trial = dataclasses.replace(load_trial("rear_human", None, 5, 0), duration_s=6.0)
    assert trial.direction == "rear"
    metrics = run_trial(trial, cfg, TrialOptions(tree=str(TREE), perception="lidar+camera", out_dir=str(tmp_path),
                                                 plot=False))
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    with open(tmp_path / "perception.jsonl", encoding="utf-8") as fh:
        frames = [f for _, f in read_ticks(fh)]
    assert len(frames) == len(rows)
    behaviour = [r["decision"]["behaviour"] for r in rows]
    assert "reorient" in behaviour
    k_reorient = behaviour.index("reorient")
    # the camera takes over a target the LiDAR found: the first tick it reports one
    k_cam = next(k for k, r in enumerate(rows) if r["tracks"]["camera"])
    assert k_reorient < k_cam
    yaw = [r["truth"]["robot_yaw"] for r in rows]
    assert abs(math.remainder(yaw[k_cam] - yaw[0], 2 * math.pi)) > math.radians(60)  # it turned to see
    target = rows[k_cam + 5]["decision"]["target_id"]
    assert target in rows[k_cam + 5]["tracks"]["camera"]
    # the decision uses T^C: the fused threat is the camera track's, computed from the camera's state
    for k in range(k_cam + 5, min(len(rows), k_cam + 40)):
        d = rows[k]["decision"]
        f = frames[k]
        if d["target_id"] is None or d["target_id"] not in f.camera.ids.tolist():
            continue
        table = assess(RobotState(f.robot.p, f.robot.v, f.robot.yaw), f.lidar, f.camera, cfg.threat)
        t_c = table.camera_threat_of(d["target_id"])
        assert d["threat"] == pytest.approx(t_c, abs=2e-4)
        row = f.camera.index_of(d["target_id"])
        assert f.camera.labels[row] == "human"
    assert metrics["perception"] == "lidar+camera" and metrics["camera_frames_used"] > 0 and metrics["fusion_binds"] >= 1
