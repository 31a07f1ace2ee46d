"""The live view (rerun): RerunView writes an .rrd holding the cloud, clusters, tracks, target,
camera image with boxes and masks, the robot and its path, and T^L, T, β and the behaviour;
a recording converts tick by tick; the video overlay draws the target into the chase frames."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from aprebot.core import keys
from aprebot.core.frames import CameraIntrinsics, LidarFrame, Odometry, RGBDFrame, SensorRig, VelocityCommand
from aprebot.core.messages import Decision, Perception, RobotState, ThreatTable, TrackSet
from aprebot.core.transforms import Transform, yaw_to_quat
from aprebot.perception.base import CameraBox
from aprebot.perception.lidar.frontend import Clusters
from aprebot.robot.mission import MissionTick, target_view
from aprebot.view import height_rgb, merged_tracks, threat_rgb

pytest.importorskip("rerun")

from aprebot.view.rerun_view import RerunView, TickFrames, ViewError, recording_to_rrd  # noqa: E402

K = CameraIntrinsics(64, 48, 50.0, 50.0, 31.5, 23.5)
RIG = SensorRig(Transform.mount(0.0, 0.0, 0.1), Transform.mount(0.3, 0.0, 0.05, optical=True), K)
CONFIG = SimpleNamespace(robot=SimpleNamespace(radius_m=0.35))


class FakePerception:
    """inspect() as a LiDAR + camera source reports it: clusters on LiDAR ticks, boxes on RGB-D ticks."""

    def __init__(self, seen):
        self.seen = seen

    def inspect(self):
        return self.seen


class FakeController:
    """A blackboard with a threat table and a ticked two-node tree."""

    def __init__(self, table):
        import py_trees

        self.table = table
        self.root = py_trees.composites.Sequence("root", memory=False, children=[py_trees.behaviours.Success("ok")])
        self.root.tick_once()

    def read(self, key):
        if key != keys.THREATS:
            raise KeyError(key)
        return self.table


def synthetic_ticks(n=30, dt=0.05):
    """``n`` MissionTicks of a robot walking +x while a ball (id 7) flies at it from +x; a LiDAR
    frame every 2nd tick, an RGB-D frame every 3rd; the tree tracks from tick 10 and retreats
    from tick 20."""
    out = []
    for k in range(n):
        t = k * dt
        p_robot = np.array([0.2 * t, 0.0, 0.3])
        odom = Odometry(t, p_robot, yaw_to_quat(0.1), np.array([0.2, 0.0, 0.0]), np.zeros(3))
        ball_p = np.array([4.0 - 3.0 * t, 0.1, 0.5 + 0.5 * t])
        ball = TrackSet.from_arrays([7], [ball_p], [[-3.0, 0.0, 0.5]], [0.11], ["ball"])
        person = TrackSet.from_arrays([3], [[1.0, 2.0, 0.9]], [[0.0, -0.5, 0.0]], [0.3], ["person"])
        lidar_tracks = TrackSet.from_arrays([3, 7], [[1.0, 2.0, 0.9], ball_p], [[0.0, -0.5, 0.0], [-3.0, 0.0, 0.5]],
                                            [0.3, 0.11], ["", ""])
        camera_tracks = ball if k >= 10 else TrackSet.empty()
        frame = Perception(t, RobotState(p_robot, odom.v, 0.1), lidar_tracks, camera_tracks)
        threat = min(1.0, 0.05 * k)
        table = ThreatTable(lidar_tracks, np.array([0.1, threat]), np.array([5.0, 1.0]),
                            camera_tracks, np.full(len(camera_tracks), threat), np.full(len(camera_tracks), 1.0))
        behaviour = "scan" if k < 10 else "track" if k < 20 else "retreat"
        target_id = None if k < 10 else 7
        decision = Decision(t, behaviour, target_id, threat, threat if target_id else 0.0, 0.5 if k >= 20 else 0.0,
                            0.0, np.zeros(2))
        lidar = rgbd = None
        seen = {}
        if k % 2 == 0:
            rng = np.random.default_rng(k)
            pts = rng.uniform([-3, -3, -0.3], [3, 3, 1.5], size=(200, 3)).astype(np.float32)
            lidar = LidarFrame(t, pts, np.zeros(200, np.float32), np.zeros(200, np.float32))
            seen["clusters"] = Clusters(center=np.array([ball_p]), radius=np.array([0.11]), box_min=np.array([ball_p - 0.1]),
                                        box_max=np.array([ball_p + 0.1]), t_s=np.array([t]), n_points=np.array([12]))
        if k % 3 == 0:
            rgb = np.full((K.height, K.width, 3), 80, np.uint8)
            rgbd = RGBDFrame(t, rgb, np.ones((K.height, K.width), np.float32), K)
            u, v = np.meshgrid(np.arange(20, 30), np.arange(10, 20))
            seen["camera"] = [CameraBox(7, [18, 8, 32, 22], "ball", 0.9, u.ravel(), v.ravel())]
        tick = MissionTick(k, t, odom, lidar, rgbd, frame, decision, VelocityCommand(0.2, 0.0, 0.0),
                           False, False, "hop" if k == 21 else None, target_view(frame, target_id),
                           FakePerception(seen), FakeController(table))
        out.append(tick)
    return out


def entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return set(RrdReader(str(path)).store().schema().entity_paths())


def test_rerun_view_writes_an_rrd_with_every_entity(tmp_path):
    path = tmp_path / "sub" / "run.rrd"
    with RerunView(CONFIG, RIG, path=path) as view:
        for tick in synthetic_ticks():
            view.on_mission_tick(tick)
    assert path.stat().st_size > 20_000
    got = entities(path)
    for e in ("/world/lidar/cloud", "/world/lidar/clusters", "/world/tracks", "/world/tracks/velocity",
              "/world/target", "/world/robot", "/world/robot/body", "/world/path", "/world/camera",
              "/world/camera/image", "/world/camera/image/boxes", "/world/camera/image/mask",
              "/plots/threat_lidar", "/plots/threat", "/plots/beta", "/plots/target_distance_m", "/log/behaviour",
              "/tree"):
        assert e in got, e
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}  # temporal rows per entity, over its chunks
    for line in str(RrdReader(str(path)).store().summary()).splitlines():
        if "rows=" in line and "static=False" in line:
            name = line.split()[0]
            rows[name] = rows.get(name, 0) + int(line.split("rows=")[1].split()[0])
    assert rows["/world/lidar/cloud"] == 15  # only the ticks with a new LiDAR frame
    assert rows["/world/camera/image"] == 10  # only the ticks with a new RGB-D frame
    assert rows["/plots/threat"] == 30
    assert rows["/log/behaviour"] == 4  # scan, track, retreat, and the hop started
    assert rows["/tree"] == 1  # the tree's text, logged once: it never changed


def test_tracks_merge_by_id_and_colours_follow_threat():
    tick = synthetic_ticks(12)[11]
    rec = tick.record
    merged = merged_tracks(rec)
    assert [t["id"] for t in merged] == [3, 7]
    assert merged[1]["source"] == "camera"  # the camera's state of the ball wins
    assert threat_rgb(0.0)[1] > threat_rgb(0.0)[0] and threat_rgb(1.0)[0] > threat_rgb(1.0)[1]
    assert threat_rgb(None) == (160, 160, 160)
    c = height_rgb(np.array([-1.0, 0.9, 5.0]))
    assert c.shape == (3, 3) and c.dtype == np.uint8 and c[0, 2] > c[0, 0] and c[2, 0] > c[2, 2]


def test_a_view_without_a_sink_is_one_line():
    with pytest.raises(ViewError, match="needs an .rrd path"):
        RerunView(CONFIG, RIG, spawn=False)


class FakeRecording:
    """A recording as aprebot.record.reader gives it: tick dicts and the decoded sensor messages
    logged at their ticks (with one stray message at a time no tick has)."""

    def __init__(self, ticks):
        self.meta = {"config_yaml": "robot:\n  radius_m: 0.4\n"}
        self.rig = RIG
        self._ticks = [t.record for t in ticks]
        msgs = []

        def add(role, t_s, value):
            msgs.append(SimpleNamespace(role=role, topic="/" + role, log_time_ns=int(round(t_s * 1e9)), value=value))

        for t in ticks:
            add("odom", t.t_s, t.odom)
            if t.lidar is not None:
                add("lidar", t.t_s, t.lidar)
            if t.rgbd is not None:
                add("rgbd", t.t_s, t.rgbd)
                add("masks", t.t_s, t.masks)
            if t.k == 4:
                add("lidar", t.t_s + 0.01, t.lidar)
        self._msgs = msgs

    def ticks(self):
        return list(self._ticks)

    def messages(self, roles=None):
        return (m for m in self._msgs if roles is None or m.role in roles)


def test_a_recording_converts_tick_by_tick(tmp_path):
    from aprebot.view.rerun_view import robot_radius_of

    rec = FakeRecording(synthetic_ticks(12))
    frames = list(TickFrames(rec))
    assert len(frames) == 12
    assert sum("lidar" in got for _, got in frames) == 6 and sum("rgbd" in got for _, got in frames) == 4
    counts = recording_to_rrd(rec, tmp_path / "rec.rrd")
    assert counts == {"ticks": 12, "clouds": 6, "images": 4, "skipped": 1}
    got = entities(tmp_path / "rec.rrd")
    assert {"/world/lidar/cloud", "/world/camera/image/mask", "/world/tracks", "/plots/beta"} <= got
    assert robot_radius_of(rec.meta) == pytest.approx(0.4) and robot_radius_of({}) == pytest.approx(0.35)


@pytest.mark.integration
def test_a_simulated_run_feeds_the_view_and_the_video_overlay(gl, tmp_path, cfg):
    """A thrown ball at the simulated Go2: the view gets real clouds, images and tracks, and the
    video's chase camera keeps the engaged ball in frame with the decision drawn on."""
    import cv2

    from aprebot.methods import build_method
    from aprebot.robot.mission import run_mission
    from aprebot_sim.backend import SimRobot, VideoRecorder
    from aprebot_sim.scenarios.catalog import load_scenario

    tree = str(Path(__file__).resolve().parents[1] / "trees" / "aprebot.yaml")
    trial = dataclasses.replace(load_scenario("thrown_ball_any").sample(3), duration_s=3.0)
    with SimRobot(trial, cfg, chase_camera=True) as robot:
        perception, controller = build_method("aprebot", cfg, robot.rig, perception="lidar+camera", tree=tree,
                                              oracle=robot.oracle_tracks)
        robot.enable_sensors(lidar=perception.needs_lidar, camera=perception.needs_camera)
        with VideoRecorder(robot, tmp_path / "video.mp4", cfg.mission.video_fps) as video, \
                RerunView(cfg, robot.rig, path=tmp_path / "run.rrd") as view:
            result = run_mission(robot, perception, controller, trial.duration_s, truth=robot, taps=[view, video])
    assert result.counters["tap_errors"] == 0
    engaged = sum(t is not None for t in result.log.targets[:: video._every])
    assert engaged > 0, "the ball was never engaged: pick another seed"
    assert video.frames == 3 * round(cfg.mission.video_fps)
    assert video.target_in_frame >= 0.8 * engaged  # the chase camera keeps the engaged ball in the picture
    cap = cv2.VideoCapture(str(tmp_path / "video.mp4"))
    try:
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == video.frames
    finally:
        cap.release()
    got = entities(tmp_path / "run.rrd")
    assert {"/world/lidar/cloud", "/world/lidar/clusters", "/world/tracks", "/world/camera/image",
            "/world/target", "/world/target_forecast", "/plots/target_distance_m",
            "/plots/target_forecast_distance_m", "/tree"} <= got  # the ball as measured, and as forecast


@pytest.mark.integration
def test_aprebot_view_draws_a_recording(gl, tmp_path, capsys, cfg):
    """`aprebot view FILE.mcap --png --rrd` on a 3-s simulator recording; bad input is one line."""
    pytest.importorskip("mcap")
    import argparse

    from aprebot.cli import view as view_cli
    from aprebot.cli.common import UsageError
    from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial
    from aprebot.record.writer import McapRecorder

    tree = str(Path(__file__).resolve().parents[1] / "trees" / "aprebot.yaml")
    trial = dataclasses.replace(load_trial("rear_human", None, 0), duration_s=3.0)
    mcap = tmp_path / "run.mcap"
    run_trial(trial, cfg, TrialOptions(tree=tree, out_dir=str(tmp_path), plot=False,
                                                  taps=lambda robot, rig, config: [McapRecorder(mcap, rig)]))
    ap = argparse.ArgumentParser()
    ap.add_argument("--log-level")
    ap.add_argument("--log-json", action="store_true")
    sub = ap.add_subparsers(dest="command")
    view_cli.add_parser(sub)

    def run(*argv):
        return view_cli.HANDLERS["view"](ap.parse_args(["view", *map(str, argv)]))

    assert run(mcap, "--png", tmp_path / "view.png", "--rrd", tmp_path / "view.rrd") == 0
    out = capsys.readouterr().out
    assert "wrote" in out and "LiDAR frames" in out
    assert (tmp_path / "view.png").read_bytes()[:4] == b"\x89PNG"
    assert {"/world/lidar/cloud", "/world/camera/image", "/plots/threat"} <= entities(tmp_path / "view.rrd")
    assert run(mcap, "--png", tmp_path / "early.png", "--t", 0.5) == 0
    assert "t = 0.50 s" in capsys.readouterr().out
    with pytest.raises(UsageError, match="say what to write"):
        run(mcap)
    with pytest.raises(UsageError, match="no such file"):
        run(tmp_path / "missing.mcap", "--png", tmp_path / "x.png")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(UsageError, match="not an MCAP file"):
        run(tmp_path / "junk.mcap", "--rrd", tmp_path / "x.rrd")


class CapturingStream:
    """A rerun stream that keeps what is logged: [(entity, archetypes, static)]."""

    def __init__(self):
        self.logged = []

    def log(self, entity, *archetypes, static=False):
        self.logged.append((entity, archetypes, static))

    def set_time(self, *args, **kwargs):
        pass

    def last(self, entity):
        return [a for e, arch, _ in self.logged if e == entity for a in arch][-1]

    def series_name(self, entity):
        return [a.names.pa_array.to_pylist()[0] for e, arch, st in self.logged if e == entity and st
                for a in arch if type(a).__name__ == "SeriesLines"][-1]


def _labels(archetype) -> list[str]:
    return [x for x in archetype.labels.pa_array.to_pylist() if x]


def test_the_view_draws_the_measured_target_and_its_forecast(tmp_path):
    """A ball 1 m out at 5 m/s: the view rings it where it is (``target measured (camera)``,
    1.0 m) and where the tree's forecast puts it (``forecast +0.37 s``, 0.1 m), and plots both
    distances; the reflex planner's choice is still logged."""
    import rerun as rr

    from engagement import FORECAST_M, MEASURED_M, engagement_ticks
    from aprebot.view.rerun_view import RerunLogger

    with RerunView(CONFIG, RIG, path=tmp_path / "e.rrd") as view:
        stream = CapturingStream()
        view.logger = RerunLogger(rr, stream, RIG, robot_radius_m=0.35)
        for tick in engagement_ticks():
            view.on_mission_tick(tick)
    assert _labels(stream.last("world/target")) == ["#7 target measured (camera) 1.00 m"]
    assert _labels(stream.last("world/target_forecast")) == ["#7 forecast +0.37 s 0.10 m"]
    near = stream.last("plots/target_distance_m").scalars.pa_array.to_pylist()[0]
    far = stream.last("plots/target_forecast_distance_m").scalars.pa_array.to_pylist()[0]
    assert near == pytest.approx(MEASURED_M, abs=0.01) and far == pytest.approx(FORECAST_M, abs=0.01)
    assert stream.series_name("plots/target_distance_m") == "distance to target, measured (m)"
    assert stream.series_name("plots/target_forecast_distance_m") == "distance to forecast +0.37 s (m)"
    assert "commit hop_left" in stream.last("log/reflex_plan").text.pa_array.to_pylist()[0]


def test_a_recording_without_the_measured_state_draws_one_target():
    """Tick records: one holding the measured state draws both rings; an older one (no
    ``p_now``) draws one ``target (camera)`` ring, claiming neither measured nor forecast."""
    import rerun as rr

    from engagement import engagement_ticks
    from aprebot.view import tick_target
    from aprebot.view.rerun_view import RerunLogger

    tick = engagement_ticks()[-1]
    new = {**tick.record, "target": tick_target(tick)}
    old = {**new, "target": {k: new["target"][k] for k in ("id", "source", "p", "v", "r", "distance_m")}}
    stream = CapturingStream()
    logger = RerunLogger(rr, stream, RIG, robot_radius_m=0.35)
    logger.log(old, k=0)
    assert _labels(stream.last("world/target")) == ["#7 target (camera) 0.10 m"]
    assert not any(e == "world/target_forecast" for e, _, _ in stream.logged)
    assert stream.series_name("plots/target_distance_m") == "distance to target (m)"
    logger.log(new, k=1)
    assert _labels(stream.last("world/target")) == ["#7 target measured (camera) 1.00 m"]
    assert _labels(stream.last("world/target_forecast")) == ["#7 forecast +0.37 s 0.10 m"]


def test_the_video_overlay_draws_the_measured_target_and_its_forecast(gl):
    """The overlay on a chase frame of the scripted engagement: a magenta circle where the ball
    is (``target measured (camera)``, 1.0 m) and a cyan one where the forecast puts it
    (``forecast +0.37 s``, 0.1 m), at different pixels; the reflex plan's line stays."""
    from engagement import FORECAST_M, MEASURED_M, engagement_ticks
    from aprebot_sim.backend import VideoRecorder

    k = CameraIntrinsics.from_hfov(640, 360, math.radians(60.0))  # the chase camera's size
    robot = SimpleNamespace(control_period_s=0.02, chase=None)
    video = VideoRecorder(robot, "unused.mp4", 25.0)
    tick = engagement_ticks()[-1]
    img = video._draw(np.full((k.height, k.width, 3), 80, np.uint8), tick, Transform.mount(-2.0, 0.0, 0.8, optical=True),
                      k)
    labels = {label: (uv, d) for label, uv, d in video.last_items}
    assert set(labels) == {"target measured (camera)", "forecast +0.37 s"}
    (uv_now, d_now), (uv_far, d_far) = labels["target measured (camera)"], labels["forecast +0.37 s"]
    assert d_now == pytest.approx(MEASURED_M, abs=0.01) and d_far == pytest.approx(FORECAST_M, abs=0.01)
    assert uv_now != uv_far and video.target_in_frame == 1
    px = img.astype(int)
    magenta = (px[..., 0] > 200) & (px[..., 1] < 80) & (px[..., 2] > 200)
    cyan = (px[..., 0] < 80) & (px[..., 1] > 140) & (px[..., 2] > 200)
    assert magenta.sum() > 20 and cyan.sum() > 20


def test_the_forecast_horizon_is_the_sources():
    """``prediction.latency_s`` for a sensing source, ``prediction.oracle_latency_s`` over an
    oracle; a source that does not forecast has none."""
    from engagement import ScriptedSource
    from aprebot.config import load_config
    from aprebot.perception.predict.source import PredictingSource
    from aprebot.view import forecast_label, horizon_of

    params = load_config(sets=["prediction.latency_s=0.37", "prediction.oracle_latency_s=0.2"])
    oracle = ScriptedSource(0.0)
    oracle.oracle = True
    assert horizon_of(PredictingSource(ScriptedSource(0.0), None, params)) == pytest.approx(0.37)
    assert horizon_of(PredictingSource(oracle, None, params)) == pytest.approx(0.2)
    assert horizon_of(ScriptedSource(0.0)) is None and horizon_of(None) is None
    assert forecast_label(0.2) == "forecast +0.20 s" and forecast_label(None) == "forecast"
