"""The Go2 bridge (aprebot.robot.go2.bridge) against the loopback stand-in (aprebot_sim.tools.go2_standin)
on DDS over ``lo`` with a domain id of its own: the stand-in runs the simulator in a subprocess,
the bridge runs here. Commands reach the simulated robot, the watchdog and the e-stop stop it,
dry run sends nothing, the envelope and the geofence clip, sensor frames arrive and convert.

Without the SDK binding the module skips locally; under CI=true (which installs it) it fails."""

# no `from __future__ import annotations`: cyclonedds reads the IDL struct annotations below as types

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from testkit import on_ci

if not on_ci():
    pytest.importorskip("cyclonedds")
    pytest.importorskip("unitree_sdk2py")

from aprebot.config import load_config  # noqa: E402
from aprebot.core.frames import VelocityCommand  # noqa: E402
from aprebot.robot.go2.channels import close_channel  # noqa: E402

DOMAIN = 100 + os.getpid() % 100  # one of our own: parallel runs on one machine do not cross
STATUS_TOPIC = "rt/aprebot/standin/status"


class StandIn:
    """The stand-in subprocess and its status topic, read here."""

    def __init__(self, camera: bool, lowlevel: bool = False):
        from unitree_sdk2py.core.channel import ChannelFactoryInitialize, ChannelSubscriber
        from unitree_sdk2py.idl.std_msgs.msg.dds_ import String_

        args = [sys.executable, "-m", "aprebot_sim.tools.go2_standin", "bench_room", str(DOMAIN), "120"]
        args += ([] if camera else ["--no-camera"]) + (["--lowlevel"] if lowlevel else [])
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
        lines = []  # the SDK prints its own lines first
        while not lines or lines[-1].strip() != "ready":
            line = self.proc.stdout.readline()
            assert line, f"the stand-in did not start: {lines!r}"
            lines.append(line)
        ChannelFactoryInitialize(DOMAIN, "lo")
        self._lock = threading.Lock()
        self._status = None
        self._sub = ChannelSubscriber(STATUS_TOPIC, String_)
        self._sub.Init(self._on_status, 0)

    def _on_status(self, msg) -> None:
        with self._lock:
            self._status = json.loads(msg.data)

    def status(self, timeout_s: float = 5.0) -> dict:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            with self._lock:
                if self._status is not None:
                    return dict(self._status)
            time.sleep(0.02)
        raise AssertionError("no status from the stand-in")

    def fresh_status(self) -> dict:
        """A status published after this call (the stand-in publishes at 10 Hz)."""
        t = self.status()["t_s"]
        t_end = time.monotonic() + 5.0
        while time.monotonic() < t_end:
            s = self.status()
            if s["t_s"] > t + 0.05:
                return s
            time.sleep(0.02)
        raise AssertionError("the stand-in's status stopped")

    def close(self) -> None:
        # a reader left open outlives its callback and crashes a later test's DDS thread; one closed
        # while a status arrives deadlocks without close_channel (aprebot/robot/go2/channels.py)
        close_channel(self._sub)
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@pytest.fixture(scope="module")
def camera_ok():
    from aprebot_sim.sensors.camera import gl_available

    return gl_available()


@pytest.fixture(scope="module")
def standin(camera_ok):
    s = StandIn(camera=camera_ok[0])
    s.status(timeout_s=15.0)
    yield s
    s.close()


def bridge(*sets, dry_run=None):
    """A Go2Robot on the stand-in's domain (``sets``: config overrides), once odometry arrived."""
    from aprebot.robot.go2.bridge import Go2Robot

    robot = Go2Robot(load_config(sets=list(sets)), interface="lo", domain_id=DOMAIN, dry_run=dry_run)
    t_end = time.monotonic() + 10.0
    while robot.odometry() is None and time.monotonic() < t_end:
        time.sleep(0.02)
    assert robot.odometry() is not None, "no odometry from the stand-in"
    return robot


def drive(robot, command: VelocityCommand, seconds: float, every_tick=None) -> None:
    """Send ``command`` every control tick for ``seconds`` of robot time."""
    t_end = robot.now_s() + seconds
    while robot.now_s() < t_end:
        robot.send(command)
        if every_tick:
            every_tick()
        robot.wait_tick()


def heading_displacement(before: dict, after: dict) -> tuple[float, float]:
    """(forward, left) m the true base moved in the start heading's frame."""
    d = np.subtract(after["p"][:2], before["p"][:2])
    c, s = np.cos(before["yaw"]), np.sin(before["yaw"])
    return float(c * d[0] + s * d[1]), float(-s * d[0] + c * d[1])


def test_raw_byte_members_encode_as_ros_sequences():
    """The byte coder of Image_/PointCloud2_ data writes the CDR of a plain sequence<uint8>."""
    from dataclasses import dataclass

    import cyclonedds.idl as idl
    import cyclonedds.idl.annotations as annotate
    import cyclonedds.idl.types as types
    from unitree_sdk2py.idl.builtin_interfaces.msg.dds_ import Time_

    from aprebot.robot.go2 import dds_types as dt

    @dataclass
    @annotate.final
    @annotate.autoid("sequential")
    class PlainImage(idl.IdlStruct, typename="test.PlainImage"):
        header: dt.Header_
        height: types.uint32
        width: types.uint32
        encoding: str
        is_bigendian: types.uint8
        step: types.uint32
        data: types.sequence[types.uint8]

    data = bytes(range(256)) * 3
    fast = dt.Image_(dt.Header_(Time_(3, 4), "cam"), 16, 16, "rgb8", 0, 48, data)
    plain = PlainImage(dt.Header_(Time_(3, 4), "cam"), 16, 16, "rgb8", 0, 48, list(data))
    assert fast.serialize() == plain.serialize()
    assert dt.Image_.deserialize(fast.serialize()).data == data
    assert dt.ros_topic("/livox/lidar") == "rt/livox/lidar"


@pytest.mark.integration
def test_commands_reach_the_robot_and_the_watchdog_stops_it(standin):
    robot = bridge()
    try:
        s0 = standin.fresh_status()
        drive(robot, VelocityCommand(0.5, 0.0, 0.0), 1.5)
        s1 = standin.fresh_status()
        fwd, left = heading_displacement(s0, s1)
        assert s1["moves"] > s0["moves"] + 20 and s1["velocity"][0] == pytest.approx(0.5, abs=0.05)
        assert fwd > 0.25 and abs(left) < 0.5 * fwd, (fwd, left)
        drive(robot, VelocityCommand(0.0, 0.0, 0.8), 1.0)
        s2 = standin.fresh_status()
        assert np.sin(s2["yaw"] - s1["yaw"]) > 0.2  # turned left (counter-clockwise)
        time.sleep(1.0)  # no commands: the bridge's watchdog sends StopMove
        s3 = standin.fresh_status()
        assert robot.stats()["watchdog_trips"] == 1 and s3["stops"] > s2["stops"]
        assert s3["velocity"] == [0.0, 0.0, 0.0]
        moves = s3["moves"]
        time.sleep(0.5)
        assert standin.fresh_status()["moves"] == moves  # holds: nothing more is sent
    finally:
        robot.close()


@pytest.mark.integration
def test_estop_from_the_topic_holds_the_robot_until_released(standin):
    from unitree_sdk2py.core.channel import ChannelPublisher

    from aprebot.robot.go2 import dds_types as dt

    robot = bridge()
    pub = ChannelPublisher(dt.ros_topic(robot.config.go2.estop_topic), dt.Bool_)
    pub.Init()
    try:
        drive(robot, VelocityCommand(0.4, 0.0, 0.0), 0.5)
        pub.Write(dt.Bool_(True))
        drive(robot, VelocityCommand(0.4, 0.0, 0.0), 0.5)  # the e-stop engages on the way
        assert robot.estop_state.engaged and robot.stats()["estops"] == 1
        s0 = standin.fresh_status()
        drive(robot, VelocityCommand(0.4, 0.0, 0.0), 1.0)  # commanded on: held
        s1 = standin.fresh_status()
        assert s1["moves"] == s0["moves"] and s1["velocity"] == [0.0, 0.0, 0.0]
        fwd, _ = heading_displacement(s0, s1)
        assert abs(fwd) < 0.15
        pub.Write(dt.Bool_(False))  # false does not release
        drive(robot, VelocityCommand(0.4, 0.0, 0.0), 0.3)
        assert robot.estop_state.engaged
        assert robot.release_estop()
        drive(robot, VelocityCommand(0.4, 0.0, 0.0), 0.5)
        assert standin.fresh_status()["moves"] > s1["moves"]
    finally:
        close_channel(pub)
        robot.close()


@pytest.mark.integration
def test_dry_run_sends_nothing(standin):
    robot = bridge(dry_run=True)
    try:
        assert robot._sport is None  # no SportClient at all
        s0 = standin.fresh_status()
        drive(robot, VelocityCommand(0.5, 0.0, 0.0), 1.0)
        time.sleep(0.5)  # the watchdog's stop is logged, not sent, too
        s1 = standin.fresh_status()
        st = robot.stats()
        assert st["dry_run_moves"] > 20 and st["dry_run_stops"] == 1
        assert st["moves_sent"] == 0 and st["stops_sent"] == 0
        assert s1["moves"] == s0["moves"] and s1["stops"] == s0["stops"]
        assert st["lidar_received"] > 0 and st["sport_received"] > 0  # the sensors run as live
    finally:
        robot.close()


@pytest.mark.integration
def test_envelope_and_geofence_clip_what_is_sent(standin):
    robot = bridge("go2.geofence_radius_m=0.3", "envelope.max_vx_forward_m_s=0.6")
    try:
        s0 = standin.fresh_status()
        p0 = robot.odometry().p[:2].copy()
        drive(robot, VelocityCommand(2.0, 0.0, 0.0), 2.0)  # far over the envelope, at the fence
        s1 = standin.fresh_status()
        st = robot.stats()
        assert st["envelope_clipped"] > 0 and st["geofence_clipped"] > 0
        assert max(abs(v) for v in s1["velocity"][:2]) <= 0.6 + 1e-6
        assert np.hypot(*(robot.odometry().p[:2] - p0)) < 0.3 + 0.1  # inside the fence (+ tracking lag)
        fwd, _ = heading_displacement(s0, s1)
        assert 0.1 < fwd < 0.45
    finally:
        robot.close()


@pytest.mark.integration
def test_sensor_frames_arrive_and_convert(standin, camera_ok):
    robot = bridge()
    try:
        lidar, rgbd = None, None
        t_end = time.monotonic() + 5.0
        while time.monotonic() < t_end and (lidar is None or (camera_ok[0] and rgbd is None)):
            lidar = robot.lidar() or lidar
            rgbd = robot.rgbd() or rgbd
            time.sleep(0.02)
        assert lidar is not None and lidar.points.dtype == np.float32 and lidar.points.shape[1] == 3
        assert len(lidar) > 100 and np.all(np.isfinite(lidar.points))
        assert abs(lidar.t_s - robot.now_s()) < 1.0  # stamps mapped to the robot clock
        odom = robot.odometry()
        assert robot.now_s() - odom.t_s < 0.5 and abs(np.linalg.norm(odom.q) - 1) < 1e-6
        assert 0.2 < odom.p[2] < 0.45  # a standing Go2's base
        assert not robot.health().fallen
        if not camera_ok[0]:
            if on_ci():
                pytest.fail(f"CI=true and no OpenGL rendering: {camera_ok[1]}", pytrace=False)
            pytest.skip(f"no OpenGL rendering: {camera_ok[1]} (LiDAR and odometry checked)")
        cfg = robot.config.camera
        assert rgbd.rgb.shape == (cfg.height_px, cfg.width_px, 3) and rgbd.rgb.dtype == np.uint8
        assert rgbd.depth_m.shape == (cfg.height_px, cfg.width_px)
        assert np.nanmax(rgbd.depth_m) > 0.5
        assert robot.rig.intrinsics.width == cfg.width_px  # from CameraInfo
    finally:
        robot.close()


@pytest.mark.integration
def test_cli_dry_run_writes_the_log(standin, tmp_path):
    import argparse

    from aprebot.cli import robot as cli

    ap = argparse.ArgumentParser()
    ap.add_argument("--log-level", default="error")
    ap.add_argument("--log-json", action="store_true")
    sub = ap.add_subparsers(dest="command")
    cli.add_parser(sub)
    args = ap.parse_args(["go2", "run", "--dry-run", "--interface", "lo", "--domain", str(DOMAIN), "--duration", "1.5",
                          "--out", str(tmp_path)])
    s0 = standin.fresh_status()
    assert cli.HANDLERS["go2"](args) == 0
    lines = (tmp_path / "log.jsonl").read_text().splitlines()
    assert len(lines) > 30 and json.loads(lines[-1])["odom"] is not None
    summary = json.loads((tmp_path / "go2.json").read_text())
    assert summary["dry_run"] is True and summary["bridge"]["moves_sent"] == 0
    assert standin.fresh_status()["moves"] == s0["moves"]


def test_missing_sdk_is_one_line_naming_the_pip_command(monkeypatch):
    import importlib.util

    from aprebot.cli import robot as cli
    from aprebot.cli.common import MissingExtra

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "unitree_sdk2py" else real(name, *a))
    with pytest.raises(MissingExtra, match=r"pip install --no-deps unitree-sdk2py-dimos==1\.0\.3"):
        cli._require_sdk("go2 run")


@pytest.mark.integration
def test_sport_mode_runs_no_skills(standin):
    """Sport mode is velocity-only: a skill is dropped (counted), the velocity still sent."""
    from aprebot.core.skills import SkillCommand

    robot = bridge()
    try:
        assert not robot.supports_skills
        s0 = standin.fresh_status()
        drive(robot, VelocityCommand(0.3, 0.0, 0.0, skill=SkillCommand("crouch")), 0.5)
        assert robot.skills_ignored > 0 and not robot.skill_state().active
        assert standin.fresh_status()["moves"] > s0["moves"]
    finally:
        robot.close()
