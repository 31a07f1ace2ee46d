"""A loopback stand-in of a Unitree Go2 on DDS, backed by the simulator: what the Go2 bridge
(:class:`aprebot.robot.go2.bridge.Go2Robot`) talks to in tests and rehearsals, never a network.

:class:`Go2StandIn` builds a :class:`aprebot_sim.backend.SimRobot` on a scenario's trial and
serves, on one DDS domain and interface (``lo``):

- the sport RPC service (``rt/api/sport/request`` → ``/response``, Unitree's ``unitree_sdk2py.rpc``
  Server with the sport API ids): ``Move`` sets the velocity the simulated walking policy tracks
  and holds it for :data:`SPORT_MOVE_TIMEOUT_S` (1 s) of simulated time after the last call, then
  stands (zero velocity, counted in ``move_timeouts``) — what a Go2's sport mode is reported to do
  when the Moves stop (docs/go2.md, "When the host dies"); ``StopMove`` sets zero at once;
  ``BalanceStand``, ``StandUp``, ``RecoveryStand`` answer OK;
- ``rt/sportmodestate`` (position and velocity of the simulated odometry, the true base height,
  the IMU quaternion and gyroscope) every control tick (50 Hz; the real robot sends ~500 Hz);
- the MID-360 as the Livox driver's PointCloud2, the RGB-D camera as colour ``rgb8``, aligned
  depth ``32FC1`` and CameraInfo, and LIO-like ``nav_msgs/Odometry``, on the ``go2.*`` topics;
- ``rt/wirelesscontroller`` (unitree_go WirelessController_, 10 Hz): the Unitree remote, sticks
  centred and no key pressed, unless :meth:`Go2StandIn.remote_stop` presses the stop;
- ``rt/aprebot/standin/status`` (std_msgs/String, JSON, 10 Hz): what it received (Move and
  StopMove counts, the held velocity and its age; in low level the LowCmd count, the rejected
  ones, the last gains and the age of the last LowCmd), which streams are paused, and the true
  base pose — for the tests.

Hooks for tests, in-process or over ``rt/aprebot/standin/control`` (std_msgs/String, JSON: see
:meth:`Go2StandIn.control`): :meth:`~Go2StandIn.pause` / :meth:`~Go2StandIn.resume` a stream
(``odometry``: both the sport-mode state and the LIO odometry; ``sport``, ``lio``, ``lowstate``),
:meth:`~Go2StandIn.set_motor` (a motor's temperature °C and error flags in ``rt/lowstate``),
:meth:`~Go2StandIn.remote_stop` (the remote's stop keys on ``rt/wirelesscontroller``).

With ``lowlevel`` (``--lowlevel``) it is also the Go2's low level: it subscribes ``rt/lowcmd``,
checks each LowCmd's CRC (a bad one is counted and dropped, as the robot's motor board drops
it) and, from the first good one on, drives the simulated servos with its joint targets and
gains (:meth:`aprebot_sim.backend.SimRobot.set_joint_command`: the simulator's own walking
policy stands aside; until then it stands under it, as a Go2 in sport mode would); it publishes
``rt/lowstate`` (the motors' q, dq and torque in Unitree order, their temperatures — a
realistic 33–38 °C at rest — and zero error flags, the IMU's quaternion and gyroscope, the
remote's keys in ``wireless_remote``; CRC set)
every control tick (50 Hz; the real robot sends ~500 Hz) and answers the motion switcher's
CheckMode with no active mode. When the LowCmds stop (the host died) the servos keep the last
good LowCmd's targets and gains for as long as the stand-in runs: no timeout, no damping — the
worst case docs/go2.md describes, since nothing documents a Go2 doing better.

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
from aprebot.robot.go2.bridge import SPORT_STATE_TOPIC, WIRELESS_TOPIC
from aprebot.robot.go2.channels import close_channel
from aprebot.robot.go2.gate import REMOTE_STOP_KEYS  # L2 + B, the keys the remote's stop presses
from aprebot.robot.go2.lowlevel import LOWCMD_TOPIC, LOWSTATE_TOPIC, N_MOTORS, lowcmd_targets
from aprebot.ros import convert
from aprebot_sim.backend import SimRobot

__all__ = ["Go2StandIn", "STATUS_TOPIC", "CONTROL_TOPIC", "WIRELESS_TOPIC", "SPORT_MOVE_TIMEOUT_S",
           "REMOTE_STOP_KEYS", "STREAMS", "REST_TEMPERATURE_C"]

#: The stand-in's own status topic (std_msgs/String, JSON).
STATUS_TOPIC = "rt/aprebot/standin/status"
#: The stand-in's test hooks (std_msgs/String, JSON: :meth:`Go2StandIn.control`).
CONTROL_TOPIC = "rt/aprebot/standin/control"
#: How long (s, simulated) the sport mode keeps walking a Move's velocity after the last Move call
#: before it stands: users report a single Move walks the Go2 "a second or two" (docs/go2.md).
SPORT_MOVE_TIMEOUT_S = 1.0
#: The streams :meth:`Go2StandIn.pause` can silence (``odometry`` is ``sport`` and ``lio``).
STREAMS = ("odometry", "sport", "lio", "lowstate", "lidar", "camera")
#: The leg motors' temperatures at rest, °C (per motor, Unitree order): a Go2 indoors runs its
#: motors at 30–40 °C; the real robot reports uint8 °C in rt/lowstate.
REST_TEMPERATURE_C = tuple(33 + (i * 5) % 6 for i in range(12))

_log = get_logger("aprebot_sim.tools.go2_standin")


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
        from unitree_sdk2py.core.channel import ChannelFactoryInitialize, ChannelPublisher, ChannelSubscriber
        from unitree_sdk2py.idl.default import unitree_go_msg_dds__SportModeState_
        from unitree_sdk2py.idl.nav_msgs.msg.dds_ import Odometry_
        from unitree_sdk2py.idl.std_msgs.msg.dds_ import String_
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import SportModeState_, WirelessController_

        ChannelFactoryInitialize(int(domain_id), interface)
        self.config = config
        self.realtime = realtime
        self.robot = SimRobot(trial, config)
        self.robot.enable_sensors(lidar=lidar, camera=camera)
        self._lock = threading.Lock()
        self._velocity = (0.0, 0.0, 0.0)
        self._move_t = -1.0  # sim time of the last Move (s), -1 before the first
        self.moves = 0
        self.stops = 0
        self.move_timeouts = 0
        self._paused: set[str] = set()
        self._temperature_c = list(REST_TEMPERATURE_C)
        self._motor_error = [0] * 12
        self._remote_keys = 0
        self._remote_until = -1.0  # wall-clock monotonic time the pressed keys are released
        self.controls = 0  # hooks applied from the control topic
        self._state = unitree_go_msg_dds__SportModeState_()
        g = config.go2
        self._pubs = {}
        for key, topic, kind in (("sport", SPORT_STATE_TOPIC, SportModeState_),
                                 ("lidar", dt.ros_topic(g.lidar_topic), dt.PointCloud2_),
                                 ("color", dt.ros_topic(g.color_topic), dt.Image_),
                                 ("depth", dt.ros_topic(g.depth_topic), dt.Image_),
                                 ("info", dt.ros_topic(g.camera_info_topic), dt.CameraInfo_),
                                 ("odom", dt.ros_topic(g.odometry_topic), Odometry_),
                                 ("status", STATUS_TOPIC, String_),
                                 ("remote", WIRELESS_TOPIC, WirelessController_)):
            pub = ChannelPublisher(topic, kind)
            pub.Init()
            self._pubs[key] = pub
        self._String = String_
        self._Wireless = WirelessController_
        self._control_sub = ChannelSubscriber(CONTROL_TOPIC, String_)
        self._control_sub.Init(self._on_control, 0)
        self._server = _sport_server(self._on_move, self._on_stop)
        self.lowlevel = lowlevel
        self.lowcmds = 0
        self.bad_crc = 0
        self._joint_command = None  # the newest good LowCmd's (q, kp, kd), (12,) each
        self._lowcmd_t = -1.0  # sim time of the newest good LowCmd (s), -1 before the first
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
            self._joint_command = command  # held until the next one: the servos have no timeout
            self._lowcmd_t = self.robot.now_s()
            self.lowcmds += 1

    def _publish_lowstate(self, t_s: float) -> None:
        r, d = self.robot, self.robot.world.data
        g = r.go2
        ls = self._lowstate
        q, dq, tau = g.joint_pos(d), g.joint_vel(d), g.joint_torque(d)
        with self._lock:
            temps, errors = list(self._temperature_c), list(self._motor_error)
            if self._remote_keys and time.monotonic() >= self._remote_until:
                self._remote_keys = 0
            keys = self._remote_keys
        remote = [0] * 40  # the remote's raw frame, as rt/lowstate carries it: keys at bytes 2-3
        remote[2], remote[3] = keys & 0xFF, (keys >> 8) & 0xFF
        ls.wireless_remote = remote
        for i in range(N_MOTORS):
            m = ls.motor_state[i]
            m.q, m.dq, m.tau_est = float(q[i]), float(dq[i]), float(tau[i])
            m.temperature = int(temps[i])
            m.reserve = [int(errors[i]), 0]  # the motor's error flags (0: none)
        ls.imu_state.quaternion = [float(x) for x in g.base_quat(d)]
        ls.imu_state.gyroscope = [float(x) for x in g.base_angvel_body(d)]
        ls.tick = int(round(t_s * 1000.0)) & 0xFFFFFFFF  # ms, as the robot's own counter
        ls.crc = self._crc.Crc(ls)
        self._pubs["lowstate"].Write(ls)

    def _on_move(self, v) -> None:
        with self._lock:
            self._velocity = v
            self._move_t = self.robot.now_s()
            self.moves += 1

    def _on_stop(self) -> None:
        with self._lock:
            self._velocity = (0.0, 0.0, 0.0)
            self.stops += 1

    def stamp(self, t_s: float) -> float:
        """The published stamp (s, wall-clock) of simulator time ``t_s``."""
        return self._wall0 + t_s

    # -- test hooks -----------------------------------------------------------------------

    def pause(self, stream: str) -> None:
        """Stop publishing ``stream`` (one of :data:`STREAMS`; ``odometry`` is the sport-mode state
        and the LIO odometry together) until :meth:`resume`: the robot goes on as before."""
        names = self._streams(stream)
        with self._lock:
            self._paused |= names
        _log.info("go2_standin_paused", streams=sorted(names))

    def resume(self, stream: str) -> None:
        """Publish ``stream`` again (see :meth:`pause`)."""
        names = self._streams(stream)
        with self._lock:
            self._paused -= names
        _log.info("go2_standin_resumed", streams=sorted(names))

    @staticmethod
    def _streams(stream: str) -> set[str]:
        if stream not in STREAMS:
            raise ValueError(f"unknown stream {stream!r} (known: {', '.join(STREAMS)})")
        return {"sport", "lio"} if stream == "odometry" else {stream}

    def set_motor(self, index: int, *, temperature_c: int | None = None, error: int | None = None) -> None:
        """Report leg motor ``index`` (0–11, Unitree order) in rt/lowstate with ``temperature_c``
        (°C, 0–255) and/or the error flags ``error`` (MotorState_.reserve[0]; 0: none)."""
        if not 0 <= int(index) < N_MOTORS:
            raise ValueError(f"motor index must be 0..{N_MOTORS - 1}, got {index!r}")
        with self._lock:
            if temperature_c is not None:
                self._temperature_c[int(index)] = max(0, min(255, int(temperature_c)))
            if error is not None:
                self._motor_error[int(index)] = int(error) & 0xFFFFFFFF

    def remote_stop(self, hold_s: float = 0.5) -> None:
        """Press the remote's stop (:data:`REMOTE_STOP_KEYS`) for ``hold_s`` s (wall clock) on
        rt/wirelesscontroller, published at once and with every status tick meanwhile."""
        with self._lock:
            self._remote_keys = REMOTE_STOP_KEYS
            self._remote_until = time.monotonic() + float(hold_s)
        self._publish_remote()

    def control(self, request: dict) -> None:
        """Apply one hook request: ``{"pause": STREAM}``, ``{"resume": STREAM}``,
        ``{"motor": INDEX, "temperature_c": T, "error": E}`` or ``{"remote_stop": HOLD_S}``."""
        if "pause" in request:
            self.pause(str(request["pause"]))
        elif "resume" in request:
            self.resume(str(request["resume"]))
        elif "motor" in request:
            self.set_motor(int(request["motor"]), temperature_c=request.get("temperature_c"),
                           error=request.get("error"))
        elif "remote_stop" in request:
            self.remote_stop(float(request["remote_stop"]))
        else:
            raise ValueError(f"unknown control request {request!r}")
        with self._lock:
            self.controls += 1

    def _on_control(self, msg) -> None:
        """A DDS listener thread: one JSON hook request on the control topic (a bad one is logged)."""
        try:
            request = json.loads(msg.data)
            if not isinstance(request, dict):
                raise ValueError("not a JSON object")
            self.control(request)
        except (ValueError, TypeError, KeyError) as exc:
            _log.warning("go2_standin_bad_control", error=str(exc), data=str(msg.data)[:200])

    def _publish_remote(self) -> None:
        with self._lock:
            if self._remote_keys and time.monotonic() >= self._remote_until:
                self._remote_keys = 0
            keys = self._remote_keys
        self._pubs["remote"].Write(self._Wireless(0.0, 0.0, 0.0, 0.0, int(keys)))

    def status(self) -> dict:
        """What the stand-in saw and where the simulated robot truly is (m, rad, W)."""
        r = self.robot
        truth = r.go2
        d = r.world.data
        t = r.now_s()
        with self._lock:
            v, moves, stops, move_t = self._velocity, self.moves, self.stops, self._move_t
            lowcmds, bad_crc, joint, lowcmd_t = self.lowcmds, self.bad_crc, self._joint_command, self._lowcmd_t
            paused, keys, controls = sorted(self._paused), self._remote_keys, self.controls
            temps, errors = list(self._temperature_c), list(self._motor_error)
        low = {} if not self.lowlevel else {
            "lowcmds": lowcmds, "bad_crc": bad_crc,
            "lowcmd_age_s": None if lowcmd_t < 0 else round(t - lowcmd_t, 4),
            "q": None if joint is None else [float(x) for x in joint[0]],
            "kp": None if joint is None else [float(x) for x in joint[1]],
            "kd": None if joint is None else [float(x) for x in joint[2]],
            "temperature_c": temps, "motor_error": errors}
        return {**low, "t_s": round(t, 4), "moves": moves, "stops": stops, "velocity": list(v),
                "move_age_s": None if move_t < 0 else round(t - move_t, 4), "move_timeouts": self.move_timeouts,
                "paused": paused, "remote_keys": keys, "controls": controls,
                "p": [float(x) for x in r.true_base_position()], "yaw": float(truth.base_yaw(d)),
                "v_world": [float(x) for x in truth.base_velocity_world(d)]}

    def step(self) -> None:
        """One control tick: the held velocity to the walking policy, physics, then publish."""
        r = self.robot
        with self._lock:
            if self._move_t >= 0 and any(self._velocity) and r.now_s() - self._move_t > SPORT_MOVE_TIMEOUT_S:
                self._velocity = (0.0, 0.0, 0.0)  # no Move for the timeout: the sport mode stands
                self.move_timeouts += 1
                _log.info("go2_standin_move_timeout", timeout_s=SPORT_MOVE_TIMEOUT_S, action="standing")
            v, joint, paused = self._velocity, self._joint_command, set(self._paused)
        r.send(VelocityCommand(*v))  # held every tick: the simulator's own watchdog never trips
        if joint is not None:  # the low level: the newest LowCmd drives the servos
            r.set_joint_command(*joint)
        r.wait_tick()
        t = r.now_s()
        if self.lowlevel and "lowstate" not in paused:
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
        if "sport" not in paused:
            self._pubs["sport"].Write(s)
        if "lio" not in paused:
            self._pubs["odom"].Write(dt.odometry_from(convert.odometry_to_msg(replace_t(odom, self.stamp(odom.t_s)))))
        lidar = r.lidar()
        if lidar is not None and "lidar" not in paused:
            self._pubs["lidar"].Write(dt.pointcloud2_from(convert.lidar_to_pointcloud2(
                replace_t(lidar, self.stamp(lidar.t_s)))))
        rgbd = r.rgbd()
        if rgbd is not None and "camera" not in paused:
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
                self._publish_remote()
            if self.realtime:
                ahead = (r.now_s() - t_start) - (time.monotonic() - wall_start)
                if ahead > 0:
                    time.sleep(ahead)

    def stop(self) -> None:
        """End :meth:`run` after the current tick."""
        self._running = False

    def close(self) -> None:
        self._running = False
        close_channel(self._control_sub)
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


if __name__ == "__main__":  # python -m aprebot_sim.tools.go2_standin SCENARIO DOMAIN [DURATION] [--no-camera] [--lowlevel]
    import sys

    from aprebot.config import load_config
    from aprebot.core.log import configure_logging
    from aprebot_sim.scenarios.catalog import load_scenario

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
