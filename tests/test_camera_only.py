"""Camera-only targets (issue 12 item 4): a camera track whose id is in no LiDAR track — an object
the LiDAR misses — is a track the tree can select, with T^C as its threat, and the decision
reports its id. Driven through ``aprebot tree replay`` on the codec's JSONL format and through
the controller."""

from __future__ import annotations

import json

import numpy as np

from aprebot.cli.main import main
from aprebot.decision.threat import assess
from aprebot.core.messages import RobotState
from testkit import DEFAULT_TREE, controller, frame, tracks


def row(i, p, v, r=0.05, label=""):
    return {"id": i, "p": list(p), "v": list(v), "r": r, **({"label": label} if label else {})}


def tick(t, lidar=(), camera=()):
    return {"t": t, "robot": {"p": [0.0, 0.0, 0.3], "v": [0.0, 0.0, 0.0], "yaw": 0.0},
            "lidar_tracks": list(lidar), "camera_tracks": list(camera)}


def replay(tmp_path, capsys, ticks):
    path = tmp_path / "ticks.jsonl"
    path.write_text("".join(json.dumps(t) + "\n" for t in ticks))
    rc = main(["tree", "replay", "--tree", str(DEFAULT_TREE), "--ticks", str(path)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return [json.loads(line) for line in out.splitlines()]


def test_a_camera_only_stick_is_selected_in_replay_and_reported_as_the_target(tmp_path, capsys):
    # a stick poked at the robot from 1.6 m ahead, low (under the LiDAR's −7° edge): the camera
    # alone sees it (id -3); the LiDAR has a walker far off to the left (id 5, low threat)
    walker = row(5, [0.0, 4.0, 0.9], [0.0, -0.3, 0.0], 0.3)
    ticks = []
    for k in range(10):
        t = 0.02 * k
        stick = row(-3, [1.6 - 0.8 * t, 0.0, 0.2], [-0.8, 0.0, 0.0], 0.03, "stick")
        ticks.append(tick(t, [walker], [stick]))
    out = replay(tmp_path, capsys, ticks)
    assert len(out) == 10
    assert all(d["target_id"] == -3 for d in out)  # the camera-only track, by its own id
    assert all(d["behaviour"] in ("track", "retreat", "reflex") for d in out)  # in view: no reorientation
    # its threat is T^C (the LiDAR's T^L_max is the walker's, far lower)
    first = out[0]
    assert first["threat"] > 0.3 > first["threat_lidar"]
    assert np.linalg.norm(first["v_cmd"]) > 0.1  # and it is evaded


def test_the_camera_id_of_a_lidar_track_is_not_camera_only(tmp_path, capsys):
    # the same camera row under the LiDAR id it refines: the LiDAR track and the camera state are one target
    lidar = row(7, [1.7, 0.0, 0.5], [-0.8, 0.0, 0.0], 0.3)
    cam = row(7, [1.6, 0.0, 0.5], [-0.8, 0.0, 0.0], 0.3)
    (d,) = replay(tmp_path, capsys, [tick(0.0, [lidar], [cam])])
    assert d["target_id"] == 7


def test_a_camera_only_track_outranks_a_lidar_track_only_by_its_threat():
    robot = RobotState.at_rest()
    near_lidar = (5, [1.0, 0.5, 0.8], [-1.0, 0.0, 0.0], 0.3)
    far_cam = (-2, [4.0, 0.0, 0.4], [-0.3, 0.0, 0.0], 0.05)
    c = controller()
    d = c.step(frame(robot=robot, lidar=[near_lidar], camera=[far_cam]))
    assert d.target_id == 5  # the LiDAR track is the greater threat
    c = controller()
    d = c.step(frame(robot=robot, lidar=[(5, [4.0, 3.0, 0.8], [0.0, 0.0, 0.0], 0.3)],
                     camera=[(-2, [1.2, 0.0, 0.4], [-1.5, 0.0, 0.0], 0.05)]))
    assert d.target_id == -2 and d.behaviour in ("track", "retreat", "reflex")


def test_a_camera_only_target_is_kept_through_the_hysteresis_and_released_when_it_goes():
    c = controller()
    stick = (-4, [1.4, 0.0, 0.3], [-1.0, 0.0, 0.0], 0.03)
    walker = (1, [0.0, -5.0, 0.8], [0.0, 0.4, 0.0], 0.3)
    assert c.step(frame(t=0.0, lidar=[walker], camera=[stick])).target_id == -4
    assert c.step(frame(t=0.02, lidar=[walker], camera=[stick])).target_id == -4
    # the camera loses it: the target's track has died, the walker takes over at once (or nothing)
    d = c.step(frame(t=0.04, lidar=[walker]))
    assert d.target_id in (1, None) and d.target_id != -4


def test_threat_table_marks_camera_only_rows(cfg):
    lidar = tracks((3, [2.0, 0.0, 0.5], [0.0, 0.0, 0.0], 0.3))
    camera = tracks((3, [2.0, 0.0, 0.5], [0.0, 0.0, 0.0], 0.3), (-1, [1.0, 0.0, 0.2], [0.0, 0.0, 0.0], 0.03))
    table = assess(RobotState.at_rest(), lidar, camera, cfg.threat)
    assert table.camera_only.tolist() == [False, True]
    assert table.threat_of(-1) == table.camera_threat[1] > 0
    assert assess(RobotState.at_rest(), tracks(), camera, cfg.threat).camera_only.tolist() == [True, True]
    assert assess(RobotState.at_rest(), lidar, tracks(), cfg.threat).camera_only.tolist() == []
