"""Recordings and live data read by tools this project did not write: rosbags' ``AnyReader``
decodes every message of every channel of a fresh recording (the ticks as
``aprebot_msgs/msg/Tick``, registered from the file's own schema), a WebSocket client receives
every channel the live Foxglove server (``--foxglove``) advertises and decodes it with the
advertised schema, recordings made when the tick was JSON still replay, and a missing extra, a
bad port and a port in use are one line each.

One short simulated run (2 s of front_human, LiDAR and camera) is made for the module, recorded
and served live at once, with the client subscribed before the first tick.
"""

from __future__ import annotations

import dataclasses
import json
import socket
import struct
import sys
import threading
import types
from collections import Counter
from pathlib import Path

import pytest

from aprebot.cli.main import main

REPO = Path(__file__).resolve().parents[1]
TREE = str(REPO / "trees" / "aprebot.yaml")
MSG_DIR = REPO / "ros" / "aprebot_msgs" / "msg"


class _Client:
    """A Foxglove WebSocket client (``websockets``) on a thread: subscribes to every channel
    advertised and keeps, per topic, the channel's advertisement and the payloads received."""

    def __init__(self, url: str):
        self.url = url
        self.ws = None
        self.server_info = None
        self.channels: dict[int, dict] = {}  # channel id -> advertisement
        self.subscriptions: dict[int, int] = {}  # subscription id -> channel id
        self.payloads: dict[str, list[bytes]] = {}
        self.subscribed = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        assert self.subscribed.wait(10), "no advertisement from the server"

    def _run(self):
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        with connect(self.url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], max_size=None,
                     open_timeout=10) as ws:
            self.ws = ws
            try:
                for msg in ws:
                    if isinstance(msg, str):
                        self._control(json.loads(msg))
                    elif msg[0] == 0x01:  # messageData: opcode, subscription id u32, log time u64, payload
                        sid, _log_ns = struct.unpack_from("<IQ", msg, 1)
                        topic = self.channels[self.subscriptions[sid]]["topic"]
                        self.payloads.setdefault(topic, []).append(bytes(msg[13:]))
            except ConnectionClosed:
                pass

    def _control(self, op: dict) -> None:
        if op["op"] == "serverInfo":
            self.server_info = op
        elif op["op"] == "advertise":
            subs = []
            for ch in op["channels"]:
                sid = len(self.subscriptions) + 1
                self.channels[ch["id"]] = ch
                self.subscriptions[sid] = ch["id"]
                subs.append({"id": sid, "channelId": ch["id"]})
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            self.subscribed.set()

    def close(self):
        if self.ws is not None:
            self.ws.close()
        self.thread.join(10)


@pytest.fixture(scope="module")
def run(tmp_path_factory, cfg):
    """2 s of front_human with ``--record`` and ``--foxglove 0``, a client subscribed throughout."""
    from aprebot.cli.missions import _run_taps
    from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial
    from aprebot.view.foxglove_live import FoxgloveLive

    out = tmp_path_factory.mktemp("ros2")
    trial = dataclasses.replace(load_trial("front_human", None, 3), duration_s=2.0)
    args = types.SimpleNamespace(record=True, view=None, record_compression="lz4", method="aprebot")
    with FoxgloveLive(None, port=0) as live:
        client = _Client(live.url)
        build = _run_taps(args, out, TREE, "lidar+camera", {"scenario": trial.scenario, "seed": trial.seed}, live)
        run_trial(trial, cfg, TrialOptions(tree=TREE, out_dir=str(out), plot=False, taps=build))
    client.close()  # the server stopped with the run: the client has all it was sent
    return types.SimpleNamespace(mcap=out / "run.mcap", client=client, live=live)


def test_the_msg_files_are_the_definitions_the_recorder_embeds():
    from aprebot.record.tick_msg import MSG_FILES

    assert {p.stem: p.read_text() for p in MSG_DIR.glob("*.msg")} == MSG_FILES
    cmake = (MSG_DIR.parent / "CMakeLists.txt").read_text()
    assert all(f'"msg/{name}.msg"' in cmake for name in MSG_FILES)
    assert "<name>aprebot_msgs</name>" in (MSG_DIR.parent / "package.xml").read_text()


@pytest.mark.integration
def test_rosbags_anyreader_decodes_every_message_of_every_channel(run):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from aprebot.record.reader import open_recording

    with open(run.mcap, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {s.name: s for s in summary.schemas.values()}
    tick_schema = schemas["aprebot_msgs/msg/Tick"]
    assert tick_schema.encoding == "ros2msg" and all(s.encoding == "ros2msg" for s in schemas.values())
    text = tick_schema.data.decode()
    assert "=" * 80 + "\nMSG: aprebot_msgs/Track\n" in text and "\nMSG: std_msgs/Header\n" in text
    counts: Counter = Counter()
    ticks = []
    with AnyReader([run.mcap]) as reader:  # default type store: none; every type comes from the file
        assert "aprebot_msgs/msg/Tick" in reader.typestore.types
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
            if conn.topic == "/aprebot/tick":
                ticks.append(msg)
    assert sum(counts.values()) == summary.statistics.message_count
    topics = {c.topic for c in summary.channels.values()}
    assert set(counts) == topics and len(topics) == 10, counts  # every channel has messages
    ours = open_recording(run.mcap).ticks()
    assert len(ticks) == len(ours) == 100
    for msg, rec in zip(ticks, ours):
        assert msg.t_s == rec["t"] and msg.decision.behaviour == rec["decision"]["behaviour"]
        assert [t.id for t in msg.tracks] == [t["id"] for t in rec["tracks"]]
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == round(rec["t"] * 1e9)
    assert any(len(m.tracks) for m in ticks) and any(m.has_camera for m in ticks) and all(len(m.tree) for m in ticks)


@pytest.mark.integration
def test_the_live_server_serves_every_channel_decoded_by_its_advertised_schema(run):
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    client = run.client
    assert client.server_info["name"] == "aprebot"
    advertised = {ch["topic"]: ch for ch in client.channels.values()}
    assert len(advertised) == 10 and advertised["/aprebot/tick"]["schemaName"] == "aprebot_msgs/msg/Tick"
    assert set(client.payloads) == set(advertised), set(advertised) - set(client.payloads)
    store = get_typestore(Stores.EMPTY)  # an independent store: only what the server advertised
    types_ = {}
    for ch in advertised.values():
        assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg"
        types_.update(get_types_from_msg(ch["schema"], ch["schemaName"]))
    store.register(types_)
    for topic, payloads in client.payloads.items():
        for data in payloads:
            store.deserialize_cdr(data, advertised[topic]["schemaName"])
    ticks = [store.deserialize_cdr(d, "aprebot_msgs/msg/Tick") for d in client.payloads["/aprebot/tick"]]
    assert run.live.dropped == 0 and len(ticks) == run.live.served == 100
    assert [t.t_s for t in ticks] == sorted(t.t_s for t in ticks)


def _as_json_recording(src: Path, dst: Path) -> None:
    """``src`` rewritten as recordings were before the tick was a ROS 2 message: the tick channel
    JSON with a JSON schema, tick format 2."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from aprebot.record.tick_msg import tick_from_cdr

    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(g)
        w.start(profile="ros2", library="aprebot")
        ids, chan = {}, {}
        for s in summary.schemas.values():
            if s.name != "aprebot_msgs/msg/Tick":
                ids[s.id] = w.register_schema(s.name, s.encoding, s.data)
        for c in summary.channels.values():
            if c.topic == "/aprebot/tick":
                sid = w.register_schema("aprebot/Tick", "jsonschema", json.dumps({"type": "object"}).encode())
                chan[c.id] = w.register_channel(c.topic, "json", sid)
            else:
                chan[c.id] = w.register_channel(c.topic, c.message_encoding, ids[c.schema_id])
        for m in reader.iter_metadata():
            w.add_metadata(m.name, {**m.metadata, "tick_format": "2"} if m.name == "aprebot" else m.metadata)
        for _, channel, message in reader.iter_messages(log_time_order=False):
            data = message.data
            if channel.topic == "/aprebot/tick":
                data = json.dumps(tick_from_cdr(data)).encode()
            w.add_message(chan[channel.id], message.log_time, data, message.publish_time, message.sequence)
        w.finish()


@pytest.mark.integration
def test_a_recording_with_json_ticks_still_replays(tmp_path):
    sys.path.insert(0, str(REPO / "tests"))
    from recordings import write_recording

    from aprebot.record.reader import open_recording
    from aprebot.record.replay import recorded_setup, replay_recording

    new = write_recording(tmp_path / "new.mcap", ticks=60)
    old = tmp_path / "old.mcap"
    _as_json_recording(new, old)
    a, b = open_recording(new), open_recording(old)
    assert b.meta["tick_format"] == "2" and a.meta["tick_format"] == "3"
    assert json.dumps(b.ticks()) == json.dumps(a.ticks()) and len(b.ticks()) == 60  # NaN included
    results = []
    for rec, name in ((a, "new"), (b, "old")):
        cfg, tree = recorded_setup(rec, tmp_path / name)
        results.append(replay_recording(rec, tmp_path / name, cfg, tree, method="aprebot", perception="lidar"))
    for s in results:
        assert s["ticks"] == 60 and s["decisions"]["compared"] == 60 and s["problems"] == {}
    assert (tmp_path / "new" / "log.jsonl").read_text() == (tmp_path / "old" / "log.jsonl").read_text()
    rc = main(["replay", str(old), "--out", str(tmp_path / "cli")])
    assert rc == 0


#: A tick object with every part filled: a camera target forecast with an unknown horizon, a skill
#: asked for with the planner's view, a track of unknown threat, clusters, no camera boxes, a tree.
RICH = {"t": 1.24, "stamps": {"odom": 1.24, "lidar": 1.2, "rgbd": None}, "skill_before": False, "skill_after": True,
        "skill": "hop", "robot": {"p": [1.0, 2.0, 0.3], "v": [0.1, 0.0, 0.0], "yaw": 0.12345},
        "decision": {"t": 1.24, "behaviour": "reflex", "target_id": 3, "threat_lidar": 0.5, "threat": 0.7, "beta": 0.9,
                     "yaw_rate": 0.1, "v_cmd": [0.2, -0.1], "skill": {"name": "hop", "direction": -1.0, "intensity": 0.8},
                     "reflex_plan": {"mode": "commit", "carry_on_m": -0.2, "bin": 2, "candidates": {"hop": 0.3, "dash": 0.1},
                                     "commit": 4, "choice": "hop", "clear_m": 0.3}},
        "command": [0.2, -0.1, 0.1],
        "target": {"id": 3, "source": "camera", "p": [1.0, 2.0, 3.0], "v": [0.0, 0.0, 1.0], "r": 0.1, "distance_m": 2.0,
                   "p_now": [1.0, 2.0, 2.9], "v_now": [0.0, 0.0, 1.0], "distance_now_m": 2.1, "predicted": True,
                   "horizon_s": None},
        "tracks": [{"id": 3, "source": "lidar", "p": [1.0, 2.0, 3.0], "v": [0.0, 0.0, 1.0], "r": 0.1, "label": "",
                    "threat": None, "ttc_s": None}],
        "clusters": {"center": [[1.0, 2.0, 3.0]], "min": [[0.0, 1.0, 2.0]], "max": [[2.0, 3.0, 4.0]], "n_points": [12]},
        "camera": [], "tree": {"status": "RUNNING", "nodes": [[0, "root", "Selector", "RUNNING"], [1, "a", "B", "INVALID"]]}}


def test_a_tick_object_round_trips_through_the_message():
    from aprebot.record.tick_msg import tick_from_cdr, tick_to_cdr

    assert tick_from_cdr(tick_to_cdr(RICH)) == RICH
    bare = {**RICH, "robot": None, "target": None, "clusters": None, "camera": None, "tree": None, "skill": None,
            "decision": {**RICH["decision"], "target_id": None, "reflex_plan": {"mode": "skill running"}}}
    del bare["decision"]["skill"]
    assert tick_from_cdr(tick_to_cdr(bare)) == bare


def test_a_truncated_tick_and_a_misshapen_record_are_one_line_errors():
    from aprebot.record.tick_msg import TickMessageError, tick_from_cdr, tick_to_cdr

    data = tick_to_cdr({"t": 1.0, "decision": {"behaviour": "scan"}, "tracks": [{"id": 3, "p": [0, 0, 0]}]})
    assert tick_from_cdr(data)["tracks"][0]["id"] == 3
    with pytest.raises(TickMessageError, match=r"aprebot_msgs/msg/Tick: cannot deserialize 30 bytes"):
        tick_from_cdr(data[:30])
    with pytest.raises(TickMessageError, match=r"t=2\.0: expected 3 numbers, found 2"):
        tick_to_cdr({"t": 2.0, "robot": {"p": [0, 0]}})


# ---------------------------------------------------------------- one-line errors

def _aprebot(capsys, *args) -> tuple[int, str]:
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:
        rc = exc.code
    return rc, capsys.readouterr().err


def _one_line(rc: int, err: str, *needles: str) -> None:
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err and "internal error" not in err, err
    assert all(n in err for n in needles), err


@pytest.fixture
def no_simulation(monkeypatch):
    """The errors below come before the simulator starts; a run that got that far fails at once."""
    monkeypatch.setattr("aprebot.eval.missions.trial.run_trial", lambda *a, **k: pytest.fail("the simulator was started"))


@pytest.mark.parametrize("value", ["abc", "70000", "-1", "80.5"])
def test_a_bad_port_is_one_line_naming_it(capsys, no_simulation, value):
    rc, err = _aprebot(capsys, "run", "--no-plot", "--foxglove", value)
    _one_line(rc, err, "--foxglove", repr(value), "not a port number")


def test_a_port_in_use_is_one_line_before_the_simulator_starts(capsys, no_simulation, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc, err = _aprebot(capsys, "run", "--no-plot", "--foxglove", port, "--out", tmp_path / "out")
    _one_line(rc, err, f"--foxglove {port}", f"127.0.0.1:{port}", "in use")
    assert not (tmp_path / "out").exists()


def test_go2_run_checks_the_port_before_dds(capsys):
    pytest.importorskip("unitree_sdk2py")
    rc, err = _aprebot(capsys, "go2", "run", "--foxglove", "nope")
    _one_line(rc, err, "--foxglove 'nope'", "not a port number")


def test_a_missing_foxglove_extra_is_one_line(capsys, monkeypatch, no_simulation):
    import importlib.metadata

    from aprebot.view.foxglove_live import FoxgloveError, FoxgloveLive

    real = importlib.metadata.distribution

    def distribution(name):
        if name == "foxglove-sdk":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", distribution)
    rc, err = _aprebot(capsys, "run", "--no-plot", "--foxglove")
    _one_line(rc, err, "foxglove-sdk", "pip install 'aprebot[foxglove]'", "not installed")
    monkeypatch.setitem(sys.modules, "foxglove", None)  # the tap itself, without the package
    with pytest.raises(FoxgloveError, match=r"needs foxglove-sdk .*pip install 'aprebot\[foxglove\]'"):
        FoxgloveLive(None, port=0)


def test_bench_record_names_the_foxglove_taps_cost_beside_the_others():
    from aprebot.eval.bench.record import format_bench_record

    row = {"rtf": 0.6, "ratio_to_reference": 0.75, "loop_ms_per_tick": 1.6}
    text = format_bench_record({
        "scenario": "front_human", "seed": 0, "seconds": 8.0, "repeats": 2, "core": 0, "rtf_reference": 0.8,
        "recorded": {"lz4": {**row, "writer_ms_per_tick": 2.3, "mb_per_min": 252.0}}, "replay": None, "view": row,
        "foxglove": {**row, "thread_ms_per_tick": 2.9, "ticks": 400, "served": 400, "dropped": 0,
                     "client_messages": 2247, "client_mb_per_min": 877.6}})
    lines = text.splitlines()
    assert any(ln.startswith("  --record (lz4)") for ln in lines) and any(ln.startswith("  --view") for ln in lines)
    fox = next(ln for ln in lines if ln.startswith("  --foxglove"))
    assert "1.60 ms/tick in the loop + 2.90 ms/tick in its converter thread" in fox and "400 of 400" in fox
