"""A loopback stand-in of a Unitree Go2 on DDS, backed by the simulator: what the Go2 bridge
(:class:`aprebot.robot.go2.bridge.Go2Robot`) talks to in tests and rehearsals, never a network.

:class:`Go2StandIn` builds a :class:`aprebot_sim.backend.SimRobot` on a scenario's trial and
serves, on one DDS domain and interface (``lo``):

- the sport RPC service (``rt/api/sport/request`` → ``/response``, Unitree's ``unitree_sdk2py.rpc``
  Server with the sport API ids): ``Move`` sets the velocity the simulated walking policy tracks
  and holds it until the next call (no timeout of its own, so the bridge's watchdog is what
  stops it), ``StopMove`` sets zero; ``BalanceStand``, ``StandUp``, ``RecoveryStand`` answer OK;
- ``rt/sportmodestate`` (position and velocity of the simulated odometry, the true base height,
  the IMU quaternion and gyroscope) every control tick (50 Hz; the real robot sends ~500 Hz);
- the MID-360 as the Livox driver's PointCloud2, the RGB-D camera as colour ``rgb8``, aligned
  depth ``32FC1`` and CameraInfo, and LIO-like ``nav_msgs/Odometry``, on the ``go2.*`` topics;
- ``rt/aprebot/standin/status`` (std_msgs/String, JSON, 10 Hz): what it received (Move and
  StopMove counts, the last velocity; in low level the LowCmd count, the rejected ones and the
  last gains) and the true base pose — for the tests.

With ``lowlevel`` (``--lowlevel``) it is also the Go2's low level: it subscribes ``rt/lowcmd``,
checks each LowCmd's CRC (a bad one is counted and dropped, as the robot's motor board drops
it) and, from the first good one on, drives the simulated servos with its joint targets and
gains (:meth:`aprebot_sim.backend.SimRobot.set_joint_command`: the simulator's own walking
policy stands aside; until then it stands under it, as a Go2 in sport mode would); it publishes
``rt/lowstate`` (the motors' q, dq and torque in Unitree order, the IMU's quaternion and
gyroscope; CRC set) every control tick (50 Hz; the real robot sends ~500 Hz) and answers the
motion switcher's CheckMode with no active mode.

It steps the simulator in real time (``realtime=True``; behind real time it runs as fast as it
can); stamps are the simulator clock offset to wall-clock time at the start, so a slow
simulator shows up as stamps falling behind arrival times.
"""

from __future__ import annotations

import json
import threading
import time

from aprebot.core.frames import VelocityCommand
from aprebot.core.log import get_logger
from aprebot.robot.go2 import dds_types as dt
from aprebot.robot.go2.bridge import SPORT_STATE_TOPIC
from aprebot.robot.go2.lowlevel import LOWCMD_TOPIC, LOWSTATE_TOPIC, N_MOTORS, lowcmd_targets
from aprebot.ros import convert
from aprebot_sim.backend import SimRobot

__all__ = ["Go2StandIn", "STATUS_TOPIC"]

#: The stand-in's own status topic (std_msgs/String, JSON).
STATUS_TOPIC = "rt/aprebot/standin/status"

_log = get_logger("aprebot_sim.go2_standin")


def _rpc_server(service: str, version: str, handlers: dict):
    """A started Unitree RPC service (``unitree_sdk2py.rpc`` Server) named ``service``: API id →
    handler(parameter JSON) → (code, data JSON)."""
    from unitree_sdk2py.rpc.server import Server

    class StandInServer(Server):
        def __init__(self):
            super().__init__(service)

        def Init(self):
            self._SetApiVersion(version)
            for api_id, handler in handlers.items():
                self._RegistHandler(api_id, handler, False)

    server = StandInServer()
    server.Init()
    server.Start(False)
    return server


def _sport_server(on_move, on_stop):
    """A sport-mode RPC service answering Move and StopMove (and a few stand-up calls with OK)."""
    from unitree_sdk2py.go2.sport import sport_api as api

    def move(parameter: str):
        try:
            p = json.loads(parameter)
            v = (float(p["x"]), float(p["y"]), float(p["z"]))
        except (ValueError, KeyError, TypeError):
            from unitree_sdk2py.rpc.internal import RPC_ERR_SERVER_API_PARAMETER

            return RPC_ERR_SERVER_API_PARAMETER, ""
        on_move(v)
        return 0, ""

    def stop(parameter: str):
        on_stop()
        return 0, ""

    ok = {k: (lambda parameter: (0, "")) for k in (api.SPORT_API_ID_BALANCESTAND, api.SPORT_API_ID_STANDUP,
                                                  api.SPORT_API_ID_RECOVERYSTAND)}
    return _rpc_server(api.SPORT_SERVICE_NAME, api.SPORT_API_VERSION,
                       {api.SPORT_API_ID_MOVE: move, api.SPORT_API_ID_STOPMOVE: stop, **ok})


def _motion_switcher_server():
    """A motion switcher answering CheckMode with no active mode (ReleaseMode: OK): the low
    level is free, as on a Go2 whose sport mode was released."""
    from unitree_sdk2py.comm.motion_switcher import motion_switcher_api as api

    return _rpc_server(api.MOTION_SWITCHER_SERVICE_NAME, api.MOTION_SWITCHER_API_VERSION, {
        api.MOTION_SWITCHER_API_ID_CHECK_MODE: lambda parameter: (0, json.dumps({"form": "0", "name": ""})),
        api.MOTION_SWITCHER_API_ID_RELEASE_MODE: lambda parameter: (0, "")})


class Go2StandIn:
    """The simulated Go2 on DDS (see the module doc). ``trial`` a scenario trial, ``config`` the
    full config (``go2`` topics, sensors); ``lidar``/``camera`` which sensors to simulate (the
    camera needs OpenGL); ``lowlevel`` serves rt/lowcmd and rt/lowstate too."""

    def __init__(self, trial, config, *, interface: str = "lo", domain_id: int = 0, lidar: bool = True,
                 camera: bool = True, realtime: bool = True, lowlevel: bool = False):
        from unitree_sdk2py.core.channel import ChannelFactoryInitialize, ChannelPublisher
        from unitree_sdk2py.idl.default import unitree_go_msg_dds__SportModeState_
        from unitree_sdk2py.idl.nav_msgs.msg.dds_ import Odometry_
        from unitree_sdk2py.idl.std_msgs.msg.dds_ import String_
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import SportModeState_

        ChannelFactoryInitialize(int(domain_id), interface)
        self.config = config
        self.realtime = realtime
        self.robot = SimRobot(trial, config)
        self.robot.enable_sensors(lidar=lidar, camera=camera)
        self._lock = threading.Lock()
        self._velocity = (0.0, 0.0, 0.0)
        self.moves = 0
        self.stops = 0
        self._state = unitree_go_msg_dds__SportModeState_()
        g = config.go2
        self._pubs = {}
        for key, topic, kind in (("sport", SPORT_STATE_TOPIC, SportModeState_),
                                 ("lidar", dt.ros_topic(g.lidar_topic), dt.PointCloud2_),
                                 ("color", dt.ros_topic(g.color_topic), dt.Image_),
                                 ("depth", dt.ros_topic(g.depth_topic), dt.Image_),
                                 ("info", dt.ros_topic(g.camera_info_topic), dt.CameraInfo_),
                                 ("odom", dt.ros_topic(g.odometry_topic), Odometry_),
                                 ("status", STATUS_TOPIC, String_)):
            pub = ChannelPublisher(topic, kind)
            pub.Init()
            self._pubs[key] = pub
        self._String = String_
        self._server = _sport_server(self._on_move, self._on_stop)
        self.lowlevel = lowlevel
        self.lowcmds = 0
        self.bad_crc = 0
        self._joint_command = None  # the newest good LowCmd's (q, kp, kd), (12,) each
        if lowlevel:
            self._open_lowlevel()
        self._wall0 = time.time() - self.robot.now_s()  # stamps: the sim clock on the wall clock
        self._running = False

    def _open_lowlevel(self) -> None:
        from unitree_sdk2py.core.channel import ChannelPublisher, ChannelSubscriber
        from unitree_sdk2py.idl.default import unitree_go_msg_dds__LowState_
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import LowCmd_, LowState_
        from unitree_sdk2py.utils.crc import CRC

        self._crc = CRC()
        self._lowstate = unitree_go_msg_dds__LowState_()
        self._pubs["lowstate"] = ChannelPublisher(LOWSTATE_TOPIC, LowState_)
        self._pubs["lowstate"].Init()
        self._lowcmd_sub = ChannelSubscriber(LOWCMD_TOPIC, LowCmd_)
        self._lowcmd_sub.Init(self._on_lowcmd, 0)
        self._switcher = _motion_switcher_server()

    def _on_lowcmd(self, msg) -> None:
        """A DDS listener thread: a LowCmd with a good CRC becomes the servos' next command."""
        if self._crc.Crc(msg) != msg.crc:
            with self._lock:
                self.bad_crc += 1
            return
        command = lowcmd_targets(msg)
        with self._lock:
            self._joint_command = command
            self.lowcmds += 1

    def _publish_lowstate(self, t_s: float) -> None:
        r, d = self.robot, self.robot.world.data
        g = r.go2
        ls = self._lowstate
        q, dq, tau = g.joint_pos(d), g.joint_vel(d), g.joint_torque(d)
        for i in range(N_MOTORS):
            m = ls.motor_state[i]
            m.q, m.dq, m.tau_est = float(q[i]), float(dq[i]), float(tau[i])
        ls.imu_state.quaternion = [float(x) for x in g.base_quat(d)]
        ls.imu_state.gyroscope = [float(x) for x in g.base_angvel_body(d)]
        ls.tick = int(round(t_s * 1000.0)) & 0xFFFFFFFF  # ms, as the robot's own counter
        ls.crc = self._crc.Crc(ls)
        self._pubs["lowstate"].Write(ls)

    def _on_move(self, v) -> None:
        with self._lock:
            self._velocity = v
            self.moves += 1

    def _on_stop(self) -> None:
        with self._lock:
            self._velocity = (0.0, 0.0, 0.0)
            self.stops += 1

    def stamp(self, t_s: float) -> float:
        """The published stamp (s, wall-clock) of simulator time ``t_s``."""
        return self._wall0 + t_s

    def status(self) -> dict:
        """What the stand-in saw and where the simulated robot truly is (m, rad, W)."""
        r = self.robot
        truth = r.go2
        d = r.world.data
        with self._lock:
            v, moves, stops = self._velocity, self.moves, self.stops
            lowcmds, bad_crc, joint = self.lowcmds, self.bad_crc, self._joint_command
        low = {} if not self.lowlevel else {
            "lowcmds": lowcmds, "bad_crc": bad_crc,
            "kp": None if joint is None else [float(x) for x in joint[1]],
            "kd": None if joint is None else [float(x) for x in joint[2]]}
        return {**low, "t_s": round(r.now_s(), 4), "moves": moves, "stops": stops, "velocity": list(v),
                "p": [float(x) for x in r.true_base_position()], "yaw": float(truth.base_yaw(d)),
                "v_world": [float(x) for x in truth.base_velocity_world(d)]}

    def step(self) -> None:
        """One control tick: the held velocity to the walking policy, physics, then publish."""
        r = self.robot
        with self._lock:
            v, joint = self._velocity, self._joint_command
        r.send(VelocityCommand(*v))  # held every tick: the simulator's own watchdog never trips
        if joint is not None:  # the low level: the newest LowCmd drives the servos
            r.set_joint_command(*joint)
        r.wait_tick()
        t = r.now_s()
        if self.lowlevel:
            self._publish_lowstate(t)
        odom = r.odometry()
        s = self._state
        sec, nsec = convert.s_to_stamp(self.stamp(t))
        s.stamp.sec, s.stamp.nanosec = sec, nsec
        s.position = [float(x) for x in odom.p]
        s.velocity = [float(x) for x in odom.v]
        s.yaw_speed = float(odom.omega_body[2])
        s.body_height = float(r.true_base_position()[2])
        s.imu_state.quaternion = [float(x) for x in odom.q]
        s.imu_state.gyroscope = [float(x) for x in odom.omega_body]
        s.mode = 1 if r.health().fallen else 0
        self._pubs["sport"].Write(s)
        self._pubs["odom"].Write(dt.odometry_from(convert.odometry_to_msg(replace_t(odom, self.stamp(odom.t_s)))))
        lidar = r.lidar()
        if lidar is not None:
            self._pubs["lidar"].Write(dt.pointcloud2_from(convert.lidar_to_pointcloud2(
                replace_t(lidar, self.stamp(lidar.t_s)))))
        rgbd = r.rgbd()
        if rgbd is not None:
            image, depth, info = convert.rgbd_to_messages(replace_t(rgbd, self.stamp(rgbd.t_s)))
            self._pubs["info"].Write(dt.camera_info_from(info))
            self._pubs["depth"].Write(dt.image_from(depth))
            self._pubs["color"].Write(dt.image_from(image))

    def run(self, duration_s: float | None = None) -> None:
        """Step (in real time unless ``realtime`` is False) for ``duration_s`` simulated seconds,
        or until :meth:`stop`; the status topic at 10 Hz."""
        self._running = True
        r = self.robot
        t_start, wall_start = r.now_s(), time.monotonic()
        every = max(1, int(round(0.1 / r.control_period_s)))
        k = 0
        while self._running and (duration_s is None or r.now_s() - t_start < duration_s):
            self.step()
            k += 1
            if k % every == 0:
                self._pubs["status"].Write(self._String(json.dumps(self.status())))
            if self.realtime:
                ahead = (r.now_s() - t_start) - (time.monotonic() - wall_start)
                if ahead > 0:
                    time.sleep(ahead)

    def stop(self) -> None:
        """End :meth:`run` after the current tick."""
        self._running = False

    def close(self) -> None:
        self._running = False
        self.robot.close()


def replace_t(frame, t_s: float):
    """``frame`` (a LidarFrame, RGBDFrame or Odometry) with its time ``t_s``."""
    from dataclasses import replace

    return replace(frame, t_s=float(t_s))


def main_loop(standin: Go2StandIn, duration_s: float | None) -> None:
    """Run until the duration or Ctrl-C, logging the start and the end."""
    _log.info("go2_standin_running", duration_s=duration_s)
    try:
        standin.run(duration_s)
    except KeyboardInterrupt:
        pass
    finally:
        _log.info("go2_standin_stopped", **{k: v for k, v in standin.status().items() if k in ("moves", "stops", "t_s")})
        standin.close()


if __name__ == "__main__":  # python -m aprebot_sim.go2_standin SCENARIO DOMAIN [DURATION] [--no-camera] [--lowlevel]
    import sys

    from aprebot.config import load_config
    from aprebot.core.log import configure_logging
    from aprebot_sim.scenarios import load_scenario

    configure_logging("warning")
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    name, domain = args[0], int(args[1])
    duration = float(args[2]) if len(args) > 2 else None
    camera = "--no-camera" not in sys.argv
    cfg = load_config()
    s = Go2StandIn(load_scenario(name).sample(0), cfg, interface="lo", domain_id=domain, camera=camera,
                   lowlevel="--lowlevel" in sys.argv)
    print("ready", flush=True)
    main_loop(s, duration)
