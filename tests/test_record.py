"""Recording a run as MCAP, replaying it, and the calibration check (``aprebot run --record``,
``aprebot replay``, ``aprebot calib check``).

One short simulated run (5 s of front_human) is recorded once for the module, with a tap beside
the recorder that keeps the frames the mission consumed, so the file can be checked against them.
"""

from __future__ import annotations

import dataclasses
import json
import types
from pathlib import Path

import numpy as np
import pytest

from aprebot.cli.main import main
from aprebot.core.frames import rig_from_config
from aprebot.core.transforms import Transform

REPO = Path(__file__).resolve().parents[1]
TREE = str(REPO / "trees" / "aprebot.yaml")
DECISION_FIELDS = ("behaviour", "target_id", "beta", "yaw_rate", "v_cmd", "skill")


class _Capture:
    """Keeps what each tick consumed (frames and decision)."""

    def __init__(self):
        self.ticks = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def on_mission_tick(self, tick):
        self.ticks.append(tick)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, cfg):
    from aprebot.cli.missions import _run_taps
    from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial

    out = tmp_path_factory.mktemp("rec")
    trial = dataclasses.replace(load_trial("front_human", None, 3), duration_s=5.0)
    capture = _Capture()
    args = types.SimpleNamespace(record=True, view=None, record_compression="lz4", method="aprebot")
    build = _run_taps(args, out, TREE, "lidar+camera", {"scenario": trial.scenario, "seed": trial.seed})
    metrics = run_trial(trial, cfg, TrialOptions(tree=TREE, out_dir=str(out), plot=False,
                                                 taps=lambda robot, rig, config: build(robot, rig, config) + [capture]))
    return types.SimpleNamespace(out=out, mcap=out / "run.mcap", capture=capture, metrics=metrics, config=cfg)


def _log(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


@pytest.mark.integration
def test_replay_gives_the_live_decisions_tick_for_tick(recorded, tmp_path):
    from aprebot.record.reader import open_recording
    from aprebot.record.replay import recorded_setup, replay_recording

    rec = open_recording(recorded.mcap)
    cfg, tree = recorded_setup(rec, tmp_path)
    assert Path(tree).resolve() == Path(TREE).resolve()  # the recorded tree, unchanged on disk
    summary = replay_recording(rec, tmp_path, cfg, tree, method=rec.meta["method"], perception=rec.meta["perception"])
    live = _log(recorded.out / "log.jsonl")
    again = _log(tmp_path / "log.jsonl")
    assert summary["ticks"] == len(live) == 250
    assert summary["decisions"]["differ"] == 0 and summary["decisions"]["compared"] == 250
    engaged = [t for t in live if t["decision"]["behaviour"] != "scan"]
    assert len(engaged) > 20, "the run should engage the walker, or the comparison proves little"
    for a, b in zip(live, again):
        assert a["t"] == b["t"]
        for key in ("decision", "skill", "skill_active", "tracks", "frames", "target", "odom"):
            assert a[key] == b[key], (a["t"], key, a[key], b[key])
    assert summary["frames"]["lidar_frames"] == sum(1 for t in live if t["frames"]["lidar"] is not None)
    assert summary["frames"]["rgbd_frames"] == sum(1 for t in live if t["frames"]["rgbd"])
    assert summary["problems"] == {}


@pytest.mark.integration
def test_the_file_holds_exactly_what_the_run_consumed(recorded):
    from aprebot.record.reader import open_recording
    from aprebot.record.replay import _exact

    rec = open_recording(recorded.mcap)
    ticks = rec.ticks()
    by_ns = {int(round(t["t"] * 1e9)): t for t in ticks}
    lidar = [t.lidar for t in recorded.capture.ticks if t.lidar is not None]
    rgbd = [t.rgbd for t in recorded.capture.ticks if t.rgbd is not None]
    odom = [t.odom for t in recorded.capture.ticks]
    got = {"lidar": [], "rgbd": [], "odom": []}
    for m in rec.messages({"lidar", "rgbd", "odom"}):
        got[m.role].append(_exact(m.value, by_ns[m.log_time_ns]["stamps"][m.role]))
    assert len(got["lidar"]) == len(lidar) > 50 and len(got["rgbd"]) == len(rgbd) > 30 and len(got["odom"]) == len(odom)
    for a, b in zip(lidar, got["lidar"]):
        assert a.t_s == b.t_s and b.points.dtype == np.float32 and b.t_offset_s.dtype == np.float32
        assert np.array_equal(a.points, b.points) and np.array_equal(a.intensity, b.intensity)
        # point times travel as ns (the Livox driver's float64 timestamp): offsets are exact down
        # to the ns; below it (the simulator's float noise around 0, ~1e-15 s) they come back
        # within a ns
        ns = np.abs(a.t_offset_s) >= 1e-9
        assert np.array_equal(a.t_offset_s[ns], b.t_offset_s[ns])
        assert np.all(np.abs(a.t_offset_s - b.t_offset_s) < 1e-9)
    for a, b in zip(rgbd, got["rgbd"]):
        assert a.t_s == b.t_s and b.depth_m.dtype == np.float32 and b.rgb.dtype == np.uint8
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth_m, b.depth_m)
        assert b.intrinsics.K.tolist() == a.intrinsics.K.tolist()
    for a, b in zip(odom, got["odom"]):
        assert a.t_s == b.t_s and np.array_equal(a.p, b.p) and np.array_equal(a.q, b.q)
        assert np.allclose(a.v, b.v, atol=1e-12) and np.allclose(a.omega_body, b.omega_body, atol=1e-12)


@pytest.mark.integration
def test_the_file_is_standard_mcap_with_ros2_types(recorded):
    from mcap.reader import make_reader

    with open(recorded.mcap, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {s.id: s for s in summary.schemas.values()}
        channels = {c.topic: (c.message_encoding, schemas[c.schema_id].name, schemas[c.schema_id].encoding)
                    for c in summary.channels.values()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert channels["/livox/lidar"] == ("cdr", "sensor_msgs/msg/PointCloud2", "ros2msg")
    assert channels["/camera/camera/color/image_raw"][:2] == ("cdr", "sensor_msgs/msg/Image")
    assert channels["/camera/camera/aligned_depth_to_color/image_raw"][:2] == ("cdr", "sensor_msgs/msg/Image")
    assert channels["/camera/camera/color/camera_info"][:2] == ("cdr", "sensor_msgs/msg/CameraInfo")
    assert channels["/Odometry"][:2] == ("cdr", "nav_msgs/msg/Odometry")
    assert channels["/cmd_vel"][:2] == ("cdr", "geometry_msgs/msg/Twist")
    assert channels["/tf_static"][:2] == ("cdr", "tf2_msgs/msg/TFMessage")
    assert channels["/aprebot/tick"] == ("cdr", "aprebot_msgs/msg/Tick", "ros2msg")
    assert summary.statistics.message_count > 250 * 3
    assert "config_yaml" in meta["aprebot"] and meta["aprebot"]["method"] == "aprebot"


@pytest.mark.integration
def test_tick_messages_carry_tracks_target_and_tree(recorded):
    from aprebot.record.reader import open_recording
    from aprebot.record.tick import tree_text

    ticks = open_recording(recorded.mcap).ticks()
    engaged = [t for t in ticks if t["target"] is not None]
    assert engaged
    t = engaged[len(engaged) // 2]
    row = next(r for r in t["tracks"] if r["id"] == t["target"]["id"])
    assert len(row["p"]) == 3 and len(row["v"]) == 3 and row["r"] > 0 and row["threat"] is not None
    assert t["decision"]["target_id"] == t["target"]["id"]
    text = tree_text(t["tree"])
    assert "Read perception (ReadPerception)" in text and "[✓]" in text
    assert any(t["clusters"] for t in ticks) and any(t["camera"] for t in ticks)


@pytest.mark.integration
def test_a_truncated_recording_replays_up_to_the_cut(recorded, tmp_path, capsys):
    data = recorded.mcap.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    rc = main(["replay", str(cut), "--out", str(tmp_path / "out"), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert summary["problems"] == {"truncated": 1}
    assert 80 < summary["ticks"] < 250
    assert summary["decisions"]["differ"] == 0  # what survived replays identically
    assert len(_log(tmp_path / "out" / "log.jsonl")) == summary["ticks"]


@pytest.mark.integration
def test_a_recording_garbled_mid_file_skips_the_damaged_chunk_and_goes_on(recorded, tmp_path, capsys):
    """20 KB of random bytes over the middle of the file: the chunk(s) they hit are skipped by the
    summary's chunk index and counted, and the replay goes on to the end (it used to stop there,
    reported as 'truncated')."""
    data = bytearray(recorded.mcap.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 20_000] = np.random.default_rng(7).integers(0, 256, 20_000, dtype=np.uint8).tobytes()
    bad = tmp_path / "garbled.mcap"
    bad.write_bytes(bytes(data))
    rc = main(["replay", str(bad), "--out", str(tmp_path / "out"), "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert summary["problems"].get("corrupt_chunk", 0) >= 1 and "truncated" not in summary["problems"]
    assert summary["damaged"] is True
    assert 230 <= summary["ticks"] < 250  # a chunk holds a few ticks; everything after the damage is read
    ticks = _log(tmp_path / "out" / "log.jsonl")
    assert ticks[-1]["t"] == _log(recorded.out / "log.jsonl")[-1]["t"]  # to the last tick
    rc = main(["replay", str(bad), "--out", str(tmp_path / "out2")])
    out = capsys.readouterr().out
    assert rc == 0 and "corrupt_chunk" in out and "the recording is damaged" in out


@pytest.mark.parametrize("content, expected", [
    (None, "no such file"), (b"", "empty file"), (b"hello, not a recording", "not an MCAP file")])
def test_unreadable_recordings_are_one_line(tmp_path, capsys, content, expected):
    path = tmp_path / "bad.mcap"
    if content is not None:
        path.write_bytes(content)
    for argv in (["replay", str(path)], ["calib", "check", str(path)]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert expected in err and "\n" not in err and "Traceback" not in err


@pytest.mark.integration
def test_unknown_topics_wrong_encodings_and_time_going_back_are_skipped_and_counted(recorded, tmp_path):
    """A file rebuilt from the recording with an unknown topic, a tick channel in the wrong
    encoding and an odometry message whose log time goes back: all skipped, counted."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from aprebot.record.reader import open_recording

    src = open(recorded.mcap, "rb")
    reader = make_reader(src)
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        ids: dict[int, int] = {}
        summary = reader.get_summary()
        for sc in summary.schemas.values():
            ids[sc.id] = w.register_schema(sc.name, sc.encoding, sc.data)
        chan = {}
        for c in summary.channels.values():
            chan[c.id] = w.register_channel(c.topic, c.message_encoding, ids[c.schema_id])
        junk = w.register_channel("/some/other/topic", "cdr", 0)
        wrong = w.register_channel("/aprebot/tick", "protobuf", 0)
        odom_id = next(c.id for c in summary.channels.values() if c.topic == "/Odometry")
        last_odom = None
        for k, (_, channel, message) in enumerate(reader.iter_messages(log_time_order=False)):
            w.add_message(chan[channel.id], message.log_time, message.data, message.publish_time)
            if channel.id == odom_id:
                if last_odom is not None and k % 50 == 0:
                    w.add_message(chan[odom_id], last_odom.log_time - 1, last_odom.data, last_odom.publish_time)
                last_odom = message
            if k % 100 == 0:
                w.add_message(junk, message.log_time, b"\x00\x01", message.log_time)
                w.add_message(wrong, message.log_time, b"\x00\x01", message.log_time)
        w.finish()
    src.close()
    rec = open_recording(path)
    n = sum(1 for _ in rec.messages())
    assert n > 250
    assert rec.problems["unknown_topic"] > 0 and rec.problems["wrong_encoding"] > 0
    assert rec.problems["out_of_order"] > 0


@pytest.mark.integration
def test_a_rosbag2_folder_without_aprebot_ticks_replays(recorded, tmp_path):
    """A bag recorded elsewhere (here: the sensor topics copied into a rosbag2 folder with
    rosbags' writer) replays on the control period from its first odometry."""
    from mcap.reader import make_reader
    from rosbags.rosbag2 import StoragePlugin, Writer

    from aprebot.record.reader import open_recording
    from aprebot.record.replay import replay_recording

    bag = tmp_path / "bag"
    keep = {"/livox/lidar", "/Odometry", "/camera/camera/color/image_raw",
            "/camera/camera/aligned_depth_to_color/image_raw", "/camera/camera/color/camera_info"}
    with open(recorded.mcap, "rb") as src, Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        reader = make_reader(src)
        conns = {}
        for schema, channel, message in reader.iter_messages():
            if channel.topic not in keep:
                continue
            if channel.topic not in conns:
                from aprebot.ros.convert import typestore

                conns[channel.topic] = w.add_connection(channel.topic, schema.name, typestore=typestore())
            w.write(conns[channel.topic], message.log_time, message.data)
    rec = open_recording(bag)
    assert rec.kind == "rosbags" and rec.ticks() == []
    summary = replay_recording(rec, tmp_path / "out", recorded.config, TREE)
    assert summary["ticks"] >= 240
    assert summary["frames"]["lidar_frames"] > 50 and summary["frames"]["rgbd_frames"] > 30
    log = _log(tmp_path / "out" / "log.jsonl")
    assert any(t["decision"]["behaviour"] != "scan" for t in log)  # it sees the walker and reacts


@pytest.mark.integration
def test_a_ros1_bag_replays(recorded, tmp_path):
    """A ROS 1 bag (ROS 1 serialisation, CameraInfo's upper-case K and D) replays through rosbags'
    reader: here the recording's LiDAR, odometry and camera info re-encoded with rosbags' writer."""
    from mcap.reader import make_reader
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from aprebot.record.reader import open_recording
    from aprebot.record.replay import replay_recording
    from aprebot.ros.convert import typestore

    bag = tmp_path / "run.bag"
    ros1, ros2 = get_typestore(Stores.ROS1_NOETIC), typestore()
    keep = {"/livox/lidar", "/Odometry", "/camera/camera/color/camera_info"}
    with open(recorded.mcap, "rb") as src, Writer(bag) as w:
        conns = {}
        for schema, channel, message in make_reader(src).iter_messages():
            if channel.topic in keep:
                if channel.topic not in conns:
                    conns[channel.topic] = w.add_connection(channel.topic, schema.name, typestore=ros1)
                w.write(conns[channel.topic], message.log_time, ros2.cdr_to_ros1(message.data, schema.name))
    rec = open_recording(bag)
    assert rec.kind == "rosbags"
    live = next(t.rgbd for t in recorded.capture.ticks if t.rgbd is not None).intrinsics  # the simulator's camera
    assert rec.rig_with(rig_from_config(recorded.config)).intrinsics.K.tolist() == live.K.tolist()  # ROS 1 CameraInfo
    summary = replay_recording(rec, tmp_path / "out", recorded.config, TREE, perception="lidar")
    assert summary["ticks"] >= 240 and summary["frames"]["lidar_frames"] > 50
    assert summary["problems"] == {}
    assert any(t["decision"]["behaviour"] != "scan" for t in _log(tmp_path / "out" / "log.jsonl"))


@pytest.mark.integration
def test_calib_check_passes_the_true_rig_and_flags_a_wrong_one(recorded):
    from aprebot.record.calib import calib_check
    from aprebot.record.reader import open_recording

    rec = open_recording(recorded.mcap)
    rig = rec.rig_with(rig_from_config(recorded.config))
    good = calib_check(rec, rig, max_offset_s=0.1, step_s=0.02)
    assert good["pairs"] >= 20
    assert good["at_zero_offset"]["in_box"] >= 0.8 and good["at_zero_offset"]["h_err_px"] < 6
    assert abs(good["best_offset_s"]) <= 0.02 and good["verdict"] == "ok"
    yaw = np.radians(4.0)  # the camera mounted 4° off in yaw
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    bad_rig = dataclasses.replace(rig, body_from_camera=Transform(Rz @ rig.body_from_camera.R, rig.body_from_camera.t))
    bad = calib_check(rec, bad_rig, max_offset_s=0.1, step_s=0.02)
    assert bad["at_zero_offset"]["h_err_px"] > good["at_zero_offset"]["h_err_px"] + 10
    assert "extrinsics" in bad["verdict"] or "yaw" in bad["verdict"]


def test_tree_export_groot_has_every_node_and_port(tmp_path, capsys, cfg):
    import xml.etree.ElementTree as ET

    from aprebot.decision.controller import Controller
    from aprebot.decision.tree.registry import REGISTRY

    out = tmp_path / "tree.xml"
    assert main(["tree", "export", TREE, "--groot", str(out)]) == 0
    root = ET.parse(out).getroot()
    assert root.get("BTCPP_format") == "4" and root.get("main_tree_to_execute") == "APREBot"
    names = {el.get("name") for el in root.iter() if el.get("name") and el.tag not in ("input_port", "output_port")}
    info = Controller(TREE, cfg).tree.info

    def walk(i):
        yield i
        for c in i.children:
            yield from walk(c)

    assert {i.name for i in walk(info)} <= names
    models = {el.get("ID"): el for el in root.find("TreeNodesModel")}
    reflex = models["ReflexEvade"]
    ports = {p.get("name") for p in reflex}
    assert {p.name for p in REGISTRY["ReflexEvade"].params} <= ports
    assert "command_skill" in {p.get("name") for p in reflex if p.tag == "output_port"}
    node = next(el for el in root.iter("ReflexEvade"))
    assert node.get("policy") == "planned" and node.get("command_skill") == "{command/skill}"
    assert root.find(".//Fallback[@name='Heading']") is not None  # Selector → BehaviorTree.CPP's Fallback
    assert main(["tree", "export", str(tmp_path / "none.yaml"), "--groot", str(out)]) == 2
    assert "no such tree file" in capsys.readouterr().err
