"""A real Unitree Go2 behind the :class:`aprebot.robot.interface.Robot` interface, over DDS with the
Unitree SDK2 Python binding (``unitree_sdk2py``, extra ``aprebot[go2]``).

Sensors come from DDS subscribers of the robot's ROS 2 drivers (the Livox MID-360's PointCloud2,
the RealSense colour, aligned depth and CameraInfo, a LIO node's Odometry) and of Unitree's
sport-mode state ``rt/sportmodestate``; each listener only keeps the newest message (older
unread ones are dropped and counted), and the mission thread converts it
(:mod:`aprebot.ros.convert`) when it asks. Sensor stamps are mapped to the robot clock
(:meth:`Go2Robot.now_s`, the host's monotonic clock from the bridge's start) per stream:
``go2.clock`` 'offset' estimates each stream's offset with :class:`aprebot.ros.clock.ClockOffset`
(the least-delayed arrival over a sliding window), so a stamp lands at its arrival time less the
transport delay; 'host' trusts stamps in host wall-clock time (a driver's host-time option, PTP
or chrony).

Every message is checked before it is used (:mod:`aprebot.robot.go2.gate`: finite, plausible,
the right shapes; odometry also in order and without frame jumps): a rejected one is counted in
``bad_messages`` (per stream in ``bad_by_stream``) and each stream's first is logged. The pose
comes from one source per run (:mod:`aprebot.robot.go2.odometry`, ``go2.odometry_source``).

Commands. :meth:`Go2Robot.send` stores the command and feeds a :class:`CommandWatchdog`; a
control thread at ``go2.control_rate_hz`` re-sends it through, in order, the speed envelope
(clip and slew), the geofence (around the start position, or a polygon, in the odometry frame)
and the last gate (:class:`aprebot.robot.go2.gate.SafetyGate`: finite, inside the envelope, a
finite fresh pose, the fence satisfied), as ``SportClient.Move``. It sends ``StopMove`` once and
then nothing (the sport mode stands) when the watchdog trips (no new command for
``robot.command_timeout_s``), the e-stop is engaged (latched: a key on stdin, a ``std_msgs/Bool``
true on ``go2.estop_topic``, L2 + B on the Unitree remote, or :meth:`Go2Robot.estop`, released
only by :meth:`Go2Robot.release_estop`) or the gate rejects the command (a stale or bad pose...:
counted in ``gate_reasons``, each reason logged once). The geofence is made at the first fresh
pose; a polygon that does not contain it refuses the run (:attr:`Go2Robot.fault`). Dry run
(``go2.dry_run``): everything runs, the commands are logged and counted, no SportClient exists.
Sport mode runs no skills (``supports_skills`` False).

Low level (``go2.mode`` 'lowlevel', :mod:`aprebot.robot.go2.lowlevel`): the same control thread
hands the shaped command to a :class:`LowLevelDriver` instead of ``Move`` (zero velocity on the
watchdog or a rejection: the walking policy keeps standing), which runs this project's walking
policy on ``rt/lowstate`` at 50 Hz and publishes ``rt/lowcmd``, every write through the gate's
joint checks; it stands up only once odometry and the geofence exist. A command's skill is
played on the joints (``supports_skills`` True) when the gate allows it (its table, fresh
odometry, cool and healthy motors, the fence containing its known displacement); the e-stop and
a stale ``rt/lowstate`` damp the joints (kp 0). Unitree's sport mode must not run meanwhile (it
writes ``rt/lowcmd`` too): the bridge asks the motion switcher and refuses to start while it is
active (unless ``go2.release_sport_mode``).

Faults. A safety watchdog thread checks that the control thread (and at low level the driver's
loop) is alive and ticking; if not — or the control thread's own stop failed, or the start lies
outside the fence — :attr:`Go2Robot.fault` holds a one-line reason, the robot is stopped
(``StopMove``; damping at low level; nothing for a refused start, which never sent anything) and
every later :meth:`Go2Robot.send` raises :class:`RobotError` with it, so the mission ends.

One DDS domain per process: the SDK's channel factory is a process-wide singleton, so every
Go2Robot of a process shares the first one's interface and domain id.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import replace

import numpy as np

from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame, SensorRig, VelocityCommand, rig_from_config
from aprebot.core.log import get_logger
from aprebot.robot.skill_tables import plan_skill
from aprebot.robot.go2 import dds_types as dt
from aprebot.robot.go2.channels import close_channel
from aprebot.robot.go2.gate import (QUAT_NORM_TOL, SafetyGate, fit_envelope, lidar_problem, odometry_problem,
                                    remote_stop_pressed, rgbd_problem)
from aprebot.robot.go2.lowlevel import LowLevelDriver
from aprebot.robot.go2.odometry import STILL_SPEED_M_S, STILL_YAW_RATE_RAD_S, OdometrySelector
from aprebot.robot.go2.safety import EStop, Geofence, SafetyError, SpeedEnvelope
from aprebot.robot.go2.streams import Latest, StreamClock
from aprebot.robot.interface import NO_SKILL, CommandWatchdog, Robot, RobotError, RobotHealth, SkillState
from aprebot.ros import convert

__all__ = ["Go2Robot", "SPORT_STATE_TOPIC", "WIRELESS_TOPIC", "FALL_TILT_RAD", "FALL_BODY_HEIGHT_M",
           "CONTROL_STALL_S"]

#: Unitree's sport-mode state (position, velocity, IMU, body height) on the Go2, ~500 Hz.
SPORT_STATE_TOPIC = "rt/sportmodestate"
#: The Unitree remote's sticks and keys (unitree_go/WirelessController): L2 + B is an e-stop.
WIRELESS_TOPIC = "rt/wirelesscontroller"
#: LiDAR frames kept between two reads (0.1 s at 100 Hz); an older one is dropped and counted.
LIDAR_QUEUE_FRAMES = 10
#: A base tilted more than this (rad) from upright is a fall (health).
FALL_TILT_RAD = 1.0
#: A standing sport mode holds the body near 0.3 m; below this (m) the robot is down (health).
FALL_BODY_HEIGHT_M = 0.12
#: A control (or low-level) thread silent for longer than this (s) has stalled: a fault. Longer
#: than the SportClient's 1 s RPC timeout, so one slow call is not a fault.
CONTROL_STALL_S = 2.0
#: A sport-mode body height beyond this (m) is not a measurement.
_MAX_BODY_HEIGHT_M = 2.0

_log = get_logger("aprebot.robot.go2")


class Go2Robot(Robot):
    """A Go2 over DDS (see the module doc). ``config`` is the full config (sections ``go2``,
    ``envelope``, ``robot``, ``camera``); ``interface``, ``domain_id``, ``dry_run`` override
    ``go2.*``; ``estop_stdin`` reads the operator's e-stop key from stdin (a line engages it; the
    word ``release`` releases it). :meth:`stats` counts what the bridge did; :attr:`fault` says
    why it refuses to go on (None while healthy)."""

    supports_skills = False

    def __init__(self, config, *, interface: str | None = None, domain_id: int | None = None,
                 dry_run: bool | None = None, estop_stdin: bool = False):
        g = config.go2
        self.config = config
        self.mode = g.mode
        self.supports_skills = g.mode == "lowlevel"  # the skills need the joints
        self.interface = interface or g.interface
        self.domain_id = int(g.domain_id if domain_id is None else domain_id)
        self.dry_run = bool(g.dry_run if dry_run is None else dry_run)
        self.control_period_s = 1.0 / float(g.control_rate_hz)
        self._stale_s = float(g.sensor_stale_s)
        self._t0 = time.monotonic()
        self._base_rig = rig_from_config(config)
        self._intrinsics = None
        self._lock = threading.Lock()
        self._count_lock = threading.Lock()
        self.envelope = SpeedEnvelope(config.envelope, self.control_period_s)
        self.geofence: Geofence | None = None  # made at the first fresh pose
        self.estop_state = EStop("go2")
        self.watchdog = CommandWatchdog(config.robot.command_timeout_s, name="go2")
        self.gate = SafetyGate(stale_s=self._stale_s, robot_radius_m=float(config.robot.radius_m),
                               motor_temp_limit_c=float(g.motor_temp_limit_c))
        self.odom_select = OdometrySelector(g.odometry_source, stale_s=self._stale_s,
                                            start_window_s=float(g.odometry_start_window_s))
        self.counters = {"moves_sent": 0, "stops_sent": 0, "dry_run_moves": 0, "dry_run_stops": 0,
                         "sdk_errors": 0, "bad_messages": 0, "lidar_dropped": 0, "rgbd_dropped": 0}
        self._bad_by_stream: dict[str, int] = {}
        self._command: np.ndarray | None = None  # the latest command (vx, vy, yaw rate), None before the first
        self._stopped = True
        self._ever_moved = False
        self._stop_reason = ""
        self._fault: str | None = None
        self._warned: set[str] = set()
        self._lidar_queue: list = []  # (message, arrival s) of the LiDAR frames not read yet
        self._streams = {k: Latest(StreamClock(g.clock, self._t0, f"go2.{k}"))
                         for k in ("lidar", "color", "depth", "info", "lio", "sport")}
        self._colors: dict[int, tuple] = {}  # stamp ns -> (msg, arrival); the last few, for pairing
        self._depths: dict[int, tuple] = {}
        self._last_rgbd_ns = -1
        self._sport_height_m: float | None = None
        self._sport_quat = None
        self._sport_arrival_s = -math.inf
        self._subs = []
        self._open_dds(g)
        self._low: LowLevelDriver | None = None
        self._sport = None
        if self.mode == "lowlevel":
            if not self.dry_run:
                self._check_sport_mode(g)
            self._low = self._make_lowlevel(g)
        elif not self.dry_run:
            self._sport = self._sport_client()
        self._next_tick = time.monotonic()
        self._running = True
        self._heartbeat_s = time.monotonic()  # the control loop's last pass (host monotonic s)
        self._control_exited = False  # the control loop ended because the bridge closed
        self._thread: threading.Thread | None = None
        self._start_threads(estop_stdin)
        _log.info("go2_bridge_started", interface=self.interface, domain_id=self.domain_id, dry_run=self.dry_run,
                  mode=self.mode, control_rate_hz=g.control_rate_hz, odometry_source=g.odometry_source)

    def _make_lowlevel(self, g) -> LowLevelDriver:
        return LowLevelDriver(g, estop=self.estop_state, now=self.now_s, dry_run=self.dry_run, gate=self.gate,
                              stand_blocker=self._stand_blocker, on_bad=self._bad)

    def _start_threads(self, estop_stdin: bool) -> None:
        """The control thread, the safety watchdog over it, and the stdin e-stop reader."""
        self._thread = threading.Thread(target=self._control_loop, name="go2-control", daemon=True)
        self._thread.start()
        threading.Thread(target=self._safety_watchdog, name="go2-safety-watchdog", daemon=True).start()
        if estop_stdin:
            threading.Thread(target=self._read_stdin, name="go2-estop-stdin", daemon=True).start()

    # -- DDS ------------------------------------------------------------------------------

    def _open_dds(self, g) -> None:
        from unitree_sdk2py.core.channel import ChannelFactoryInitialize, ChannelSubscriber
        from unitree_sdk2py.idl.nav_msgs.msg.dds_ import Odometry_
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import SportModeState_, WirelessController_

        try:
            ChannelFactoryInitialize(self.domain_id, self.interface)
        except Exception as exc:  # noqa: BLE001 — the SDK raises a bare Exception
            raise RobotError(f"go2.interface {self.interface!r}, domain {self.domain_id}: DDS could not start ({exc}); "
                             "is the interface up (`ip link`)?") from None
        subs = [(dt.ros_topic(g.lidar_topic), dt.PointCloud2_, "lidar"), (dt.ros_topic(g.color_topic), dt.Image_, "color"),
                (dt.ros_topic(g.depth_topic), dt.Image_, "depth"), (dt.ros_topic(g.camera_info_topic), dt.CameraInfo_, "info"),
                (dt.ros_topic(g.odometry_topic), Odometry_, "lio"), (SPORT_STATE_TOPIC, SportModeState_, "sport")]
        for topic, kind, key in subs:
            sub = ChannelSubscriber(topic, kind)
            sub.Init(lambda msg, key=key: self._on_message(key, msg), 0)
            self._subs.append(sub)
        for topic, kind, handler in ((dt.ros_topic(g.estop_topic), dt.Bool_, self._on_estop),
                                     (WIRELESS_TOPIC, WirelessController_, self._on_remote)):
            sub = ChannelSubscriber(topic, kind)
            sub.Init(handler, 0)
            self._subs.append(sub)

    def _sport_client(self):
        from unitree_sdk2py.go2.sport.sport_client import SportClient

        client = SportClient()
        client.SetTimeout(1.0)
        client.Init()
        return client

    def _check_sport_mode(self, g) -> None:
        """Low level, live: Unitree's sport mode writes rt/lowcmd too, so it must not run. Ask the
        motion switcher; an active mode is released (StandDown, then ReleaseMode, as Unitree's
        low-level examples do) when ``go2.release_sport_mode``, else the bridge refuses to start.
        No answer (a stand-in without one, older firmware) is logged and taken as none."""
        from unitree_sdk2py.comm.motion_switcher.motion_switcher_client import MotionSwitcherClient

        msc = MotionSwitcherClient()
        msc.SetTimeout(1.0)
        msc.Init()
        for attempt in range(10):
            code, result = msc.CheckMode()
            if code != 0 or not isinstance(result, dict):
                _log.warning("motion_switcher_silent", code=int(code),
                             action="assuming no sport mode runs; make sure nothing else writes rt/lowcmd")
                return
            name = str(result.get("name", ""))
            if not name:
                return
            if not g.release_sport_mode:
                raise RobotError(f"go2.mode lowlevel: Unitree's sport mode {name!r} is active and writes rt/lowcmd too; "
                                 "release it first, or set go2.release_sport_mode=true (the robot lies down first)")
            _log.warning("releasing_sport_mode", mode=name, attempt=attempt + 1, action="StandDown, then ReleaseMode")
            if self._sport is None:
                self._sport = self._sport_client()
            self._sport.StandDown()
            time.sleep(1.0)
            msc.ReleaseMode()
            time.sleep(0.5)
        raise RobotError("go2.mode lowlevel: Unitree's sport mode could not be released in 10 tries")

    def _on_message(self, key: str, msg) -> None:
        """A DDS listener thread: keep the newest message (sensor frames are converted and checked
        when read; odometry and the sport-mode state are checked here)."""
        now = self.now_s()
        s = self._streams[key]
        try:
            stamp = convert.stamp_to_s(msg.stamp if key == "sport" else msg.header.stamp)
        except Exception as exc:  # noqa: BLE001 — a malformed message is counted, never raised in a DDS thread
            self._bad(key, f"unreadable stamp ({exc})")
            return
        with self._lock:
            s.received += 1
            if key == "sport":
                self._on_sport(msg, s, stamp, now)
                return
            if key == "lio":
                if self.odom_select.wanted("lio") and "lio" not in self.odom_select.discontinuous:
                    self._on_lio(msg, s, stamp, now)
                return
            if key != "lidar":  # a LiDAR frame is observed at its newest point, once decoded (lidar())
                s.clock.observe(stamp, now)
            if key == "lidar":  # every frame is kept until read (100 Hz frames against a 50 Hz loop)
                self._lidar_queue.append((msg, now))
                if len(self._lidar_queue) > LIDAR_QUEUE_FRAMES:
                    self._lidar_queue.pop(0)
                    self.counters["lidar_dropped"] += 1
            s.msg, s.arrival_s, s.fresh = msg, now, True
            if key in ("color", "depth"):
                table = self._colors if key == "color" else self._depths
                table[round(stamp * 1e9)] = (msg, now)
                while len(table) > 4:
                    table.pop(min(table))

    def _on_sport(self, msg, s: "Latest", stamp: float, now: float) -> None:
        """The sport-mode state (under the lock): body height and orientation (health), and a pose
        for the odometry selector. Its position and velocity are in the odometry frame, the IMU
        quaternion (w, x, y, z) body → odometry, the gyroscope in the body frame."""
        try:
            odom = Odometry(0.0, np.asarray(msg.position, dtype=float), np.asarray(msg.imu_state.quaternion, dtype=float),
                            np.asarray(msg.velocity, dtype=float), np.asarray(msg.imu_state.gyroscope, dtype=float))
            height = float(msg.body_height)
        except (AttributeError, TypeError, ValueError) as exc:
            self._bad("sport", f"unreadable ({type(exc).__name__}: {exc})")
            return
        problem = odometry_problem(odom)
        if problem is None and not (math.isfinite(height) and abs(height) <= _MAX_BODY_HEIGHT_M):
            problem = f"body height {height!r} m"
        if problem is None and not stamp > self.odom_select.last_stamp("sport"):
            problem = "stamp not newer than the last accepted (out of order)"  # before the clock sees it
        if problem:
            self._bad("sport", problem)
            return
        s.clock.observe(stamp, now)
        s.msg, s.arrival_s, s.fresh = msg, now, True
        q = odom.q / np.linalg.norm(odom.q)
        self._sport_height_m, self._sport_quat, self._sport_arrival_s = height, q, now
        if self.odom_select.wanted("sport") and "sport" not in self.odom_select.discontinuous:
            reason = self.odom_select.offer("sport", replace(odom, t_s=s.clock.to_robot(stamp)), now, stamp,
                                            checked=True)  # odometry_problem ran above (with t_s 0)
            if reason:
                self._bad("sport", reason)

    def _on_lio(self, msg, s: "Latest", stamp: float, now: float) -> None:
        """The LIO node's nav_msgs/Odometry (under the lock): checked, then offered as a pose."""
        try:
            o = msg.pose.pose.orientation
            n = math.sqrt(float(o.x) ** 2 + float(o.y) ** 2 + float(o.z) ** 2 + float(o.w) ** 2)
            if not abs(n - 1.0) <= QUAT_NORM_TOL:
                raise ValueError(f"orientation norm {n:.4g} (not a rotation)")
            odom = convert.msg_to_odometry(msg)
            if not stamp > self.odom_select.last_stamp("lio"):
                raise ValueError("stamp not newer than the last accepted (out of order)")  # before the clock sees it
        except Exception as exc:  # noqa: BLE001 — counted and logged once
            self._bad("lio", exc)
            return
        s.clock.observe(stamp, now)
        s.msg, s.arrival_s, s.fresh = msg, now, True
        reason = self.odom_select.offer("lio", replace(odom, t_s=s.clock.to_robot(stamp)), now, stamp)
        if reason:
            self._bad("lio", reason)

    def _on_estop(self, msg) -> None:
        if bool(getattr(msg, "data", False)):
            self.estop_state.engage("e-stop topic")

    def _on_remote(self, msg) -> None:
        """rt/wirelesscontroller: L2 + B (Unitree's damping shortcut) engages the e-stop."""
        if remote_stop_pressed(getattr(msg, "keys", 0)):
            self.estop_state.engage("Unitree remote L2 + B")

    def _read_stdin(self) -> None:
        """The operator's key: any line on stdin engages the e-stop; ``release`` releases it."""
        try:
            for line in sys.stdin:
                if line.strip().lower() == "release":
                    self.estop_state.release("'release' typed on stdin")
                else:
                    self.estop_state.engage("key on stdin")
        except (OSError, ValueError):  # no readable stdin (a daemon, a test runner): the topic still works
            _log.info("estop_stdin_unavailable", action="e-stop by topic only")

    def _bad(self, what: str, problem) -> None:
        """A rejected message of stream ``what``: counted (``bad_messages``, ``bad_by_stream``),
        the stream's first logged."""
        with self._count_lock:
            self.counters["bad_messages"] += 1
            self._bad_by_stream[what] = self._bad_by_stream.get(what, 0) + 1
            first = what not in self._warned
            self._warned.add(what)
        if first:
            _log.warning("bad_message", stream=what, error=str(problem), action="skipped (counted; logged once)")

    # -- Robot interface ---------------------------------------------------------------------

    @property
    def rig(self) -> SensorRig:
        """The configured mounts; the camera intrinsics from CameraInfo once one has arrived."""
        if self._intrinsics is None:
            info = self._streams["info"].msg
            if info is not None:
                try:
                    self._intrinsics = convert.camera_info_to_intrinsics(info)
                except Exception as exc:  # noqa: BLE001
                    self._bad("camera_info", exc)
        if self._intrinsics is None:
            return self._base_rig
        return replace(self._base_rig, intrinsics=self._intrinsics)

    def now_s(self) -> float:
        return time.monotonic() - self._t0

    def odometry(self) -> Odometry | None:
        """The newest pose of the run's odometry source, in the run's frame (None before one)."""
        with self._lock:
            cur = self.odom_select.current()
        return None if cur is None else cur[0]

    @property
    def odometry_epoch(self) -> int:
        """How many times the odometry source switched this run (0: never). The bridge maps a new
        source into the run's frame; a consumer with registration state of its own may re-anchor
        when this changes."""
        return self.odom_select.epoch

    @property
    def fault(self) -> str | None:
        """Why the bridge refuses to go on (one line), or None while healthy."""
        return self._fault

    def lidar(self) -> LidarFrame | None:
        """Every LiDAR frame received since the last call, as one (each point keeps its own stamp:
        :meth:`LidarFrame.merge`); a bad one is counted and left out, the others still come."""
        s = self._streams["lidar"]
        with self._lock:
            queued, self._lidar_queue = self._lidar_queue, []
            s.fresh = False
        frames = []
        for msg, arrival in queued:
            try:
                frame = convert.pointcloud2_to_lidar(msg)
                problem = lidar_problem(frame)
                if problem:
                    raise ValueError(problem)
                newest = float(np.max(frame.t_offset_s)) if len(frame) else 0.0
                s.clock.observe(frame.t_s + newest, arrival)
                frames.append(replace(frame, t_s=s.clock.to_robot(frame.t_s)))
            except Exception as exc:  # noqa: BLE001
                self._bad("lidar", exc)
        return LidarFrame.merge(frames)

    def rgbd(self) -> RGBDFrame | None:
        with self._lock:
            both = sorted(set(self._colors) & set(self._depths))
            info = self._streams["info"].msg
            if not both or both[-1] <= self._last_rgbd_ns or info is None:
                return None
            ns = both[-1]
            self.counters["rgbd_dropped"] += sum(1 for k in both[:-1] if k > self._last_rgbd_ns)
            self._last_rgbd_ns = ns
            color, depth = self._colors[ns][0], self._depths[ns][0]
            clock = self._streams["color"].clock
        try:
            frame = convert.messages_to_rgbd(color, depth, info)
            problem = rgbd_problem(frame)
            if problem:
                raise ValueError(problem)
            return replace(frame, t_s=clock.to_robot(frame.t_s))
        except Exception as exc:  # noqa: BLE001
            self._bad("rgbd", exc)
            return None

    def send(self, command: VelocityCommand) -> None:
        """Store the command for the control thread (which shapes it, gates it and re-sends it);
        a skill starts when the gate allows it. After a fault: :class:`RobotError` (the fault)."""
        if self._fault is not None:
            raise RobotError(f"go2 bridge fault: {self._fault}")
        with self._lock:
            self._command = np.array([command.vx, command.vy, command.yaw_rate], dtype=float)
            self.watchdog.feed(self.now_s())
        if command.skill is not None and self._low is not None:
            self._start_skill(command.skill)

    def _start_skill(self, skill) -> None:
        """Start ``skill`` when the driver walks and the gate allows it (refusals counted)."""
        if self._low.phase != "walk":
            self._low.start_skill(skill)  # refused by the driver (counted): standing up, damping or a skill runs
            return
        plan = plan_skill(skill)
        now = self.now_s()
        with self._lock:
            cur = self.odom_select.current()
        odom, arrival = cur if cur is not None else (None, -math.inf)
        if self.estop_state.engaged:
            problem = ("estop", "e-stop engaged")
        else:
            problem = self.gate.skill_problem(plan, odom, arrival, now, self.geofence, self._low.motors())
        if problem:
            self._low.counters["skills_refused"] += 1
            self.gate.reject(f"skill:{problem[0]}", f"{skill.name}: {problem[1]}", action="skill refused")
            return
        self._low.start_skill(skill, plan)

    def skill_state(self) -> SkillState:
        """Low level: the skill the joints play now (sport mode: never any)."""
        return NO_SKILL if self._low is None else self._low.skill_state()

    def wait_tick(self) -> None:
        """Sleep to the next control period (re-synchronised when more than a period late)."""
        self._next_tick += self.control_period_s
        delay = self._next_tick - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -self.control_period_s:
            self._next_tick = time.monotonic()

    def health(self) -> RobotHealth:
        """Fallen when the sport-mode state (while fresh) shows the body below
        :data:`FALL_BODY_HEIGHT_M` or tilted more than :data:`FALL_TILT_RAD`; in low level the
        tilt is the fresh rt/lowstate IMU's (the sport-mode state may be silent there). Only
        checked messages count."""
        quat = self._sport_quat
        sport_fresh = quat is not None and self.now_s() - self._sport_arrival_s <= self._stale_s
        low = None if self._low is None else self._low.state()
        if low is not None and self.now_s() - low[0] <= self._stale_s:
            quat = low[3]
        elif not sport_fresh:
            return RobotHealth()
        w, x, y, z = quat
        up_z = 1.0 - 2.0 * (x * x + y * y)  # body z axis · world z
        tilt = math.acos(max(-1.0, min(1.0, up_z)))
        if tilt > FALL_TILT_RAD:
            return RobotHealth(True, f"base tilted {tilt:.2f} rad (limit {FALL_TILT_RAD})")
        if sport_fresh and self._sport_height_m is not None and self._sport_height_m < FALL_BODY_HEIGHT_M:
            return RobotHealth(True, f"body height {self._sport_height_m:.3f} m (limit {FALL_BODY_HEIGHT_M})")
        return RobotHealth()

    def close(self) -> None:
        """Stop the threads and the robot (StopMove, if it was ever moved; at low level the
        driver's last commands damp), close the subscribers."""
        if not self._running:
            return
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._ever_moved:
            try:
                self._stop("bridge closed", force=True)
            except Exception as exc:  # noqa: BLE001 — on the way out: logged, the rest still closes
                _log.error("stop_failed", error=f"{type(exc).__name__}: {exc}", when="closing")
        if self._low is not None:
            self._low.close()  # its last commands damp the joints
        for sub in self._subs:
            close_channel(sub)

    # -- safety and the control thread ---------------------------------------------------------

    def estop(self, reason: str = "requested") -> None:
        """Engage the e-stop (latched)."""
        self.estop_state.engage(reason)

    def release_estop(self) -> bool:
        """Release the e-stop explicitly; True when it was engaged. Refused (False, logged) after
        a fault: a faulted bridge does not move again."""
        if self._fault is not None:
            _log.warning("estop_release_refused", reason=f"bridge fault: {self._fault}")
            return False
        return self.estop_state.release()

    def stats(self) -> dict:
        """Counters: commands sent (or logged in dry run), stops, watchdog trips, e-stop
        engagements, envelope and fence clips, gate rejections (total and per reason) and
        corrections, messages received, dropped and malformed (per stream), the odometry source
        and its switches, the fault."""
        out = dict(self.counters)
        reasons = self.gate.reasons()
        out.update(watchdog_trips=self.watchdog.trips, estops=self.estop_state.engagements,
                   envelope_clipped=self.envelope.clipped,
                   geofence_clipped=0 if self.geofence is None else self.geofence.clipped,
                   gate_rejected=sum(reasons.values()), gate_reasons=reasons,
                   joint_clipped=self.gate.joint_clipped, torque_limited=self.gate.torque_limited,
                   bad_by_stream=dict(self._bad_by_stream), odometry_source=self.odom_select.active,
                   odometry_epoch=self.odom_select.epoch, odometry_discontinuous=sorted(self.odom_select.discontinuous),
                   fault=self._fault,
                   **{f"{k}_received": s.received for k, s in self._streams.items()})
        if self._low is not None:
            out.update(self._low.counters, lowlevel_phase=self._low.phase)
        return out

    def _set_fault(self, reason: str, *, stop: bool = True) -> None:
        """Record the first fault (later ones are logged only); with ``stop`` engage the e-stop
        and stop the robot now from this thread (StopMove; damping at low level)."""
        with self._count_lock:
            first = self._fault is None
            if first:
                self._fault = reason
        _log.error("go2_fault", reason=reason, first=first,
                   action=("stopping the robot; every later command raises" if stop else
                           "nothing is sent; every later command raises"))
        if not (first and stop):
            return
        self.estop_state.engage(f"bridge fault: {reason}")
        try:
            if self._low is not None:
                self._low.emergency_damp(f"bridge fault: {reason}")
            elif self._sport is not None:
                self.counters["stops_sent"] += 1
                code = self._sport.StopMove()
                if code != 0:
                    self._sdk_error("StopMove", code)
            elif self.dry_run and self._ever_moved:
                self.counters["dry_run_stops"] += 1
        except Exception as exc:  # noqa: BLE001 — the last resort failed too: say so (Unitree's own timeout stops)
            _log.error("emergency_stop_failed", error=f"{type(exc).__name__}: {exc}")

    def _stand_blocker(self) -> str | None:
        """Why the low level may not stand up now (None: it may): a fault, no geofence yet, or no
        fresh, finite pose."""
        if self._fault is not None:
            return f"bridge fault: {self._fault}"
        if self.geofence is None:
            return "no geofence yet (it is made at the first fresh pose)"
        with self._lock:
            cur = self.odom_select.current()
        odom, arrival = cur if cur is not None else (None, -math.inf)
        problem = self.gate.pose_problem(odom, arrival, self.now_s())
        return None if problem is None else f"odometry: {problem[1]}"

    def _safety_watchdog(self) -> None:
        """A thread of its own: the control thread (and at low level the driver's loop) must be
        alive and have ticked within :data:`CONTROL_STALL_S`; else a fault stops the robot."""
        while self._running:
            time.sleep(min(0.1, self.control_period_s))
            if not self._running or self._fault is not None:
                continue
            problem = self._thread_problem(time.monotonic())
            if problem and self._running:
                self._set_fault(problem)

    def _thread_problem(self, now: float) -> str | None:
        if self._thread is not None and not self._thread.is_alive() and not self._control_exited:
            return "the control thread died"
        if now - self._heartbeat_s > CONTROL_STALL_S:
            return f"the control thread has not ticked for {now - self._heartbeat_s:.1f} s"
        if self._low is not None and self._low._thread is not None:
            if not self._low.alive:
                return "the low-level thread died"
            if now - self._low.heartbeat_s > CONTROL_STALL_S:
                return f"the low-level thread has not ticked for {now - self._low.heartbeat_s:.1f} s"
        return None

    def _control_loop(self) -> None:
        next_t = time.monotonic()
        while self._running:
            self._heartbeat_s = time.monotonic()
            try:
                self._control_tick()
            except Exception as exc:  # noqa: BLE001 — the thread must not die silently with the robot moving
                _log.error("control_tick_failed", error=f"{type(exc).__name__}: {exc}", action="stopping")
                try:
                    self._stop("control error")
                except Exception as exc2:  # noqa: BLE001 — the stop itself failed: a fault, and this thread ends
                    self._set_fault(f"the control thread's stop failed after an error ({type(exc2).__name__}: "
                                    f"{exc2})")
                    return
            next_t += self.control_period_s
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()
        self._control_exited = True

    def _moving(self) -> bool:
        """Whether the bridge commands motion now (its last shaped command, or a skill)."""
        last = self.envelope.last
        return (float(np.hypot(last[0], last[1])) > STILL_SPEED_M_S or abs(float(last[2])) > STILL_YAW_RATE_RAD_S
                or (self._low is not None and self._low.phase == "skill"))

    def _make_fence(self, odom: Odometry) -> None:
        """The geofence at the first fresh pose: a circle around it, or the configured polygon,
        which must contain it (else a fault: the run is refused, nothing is ever sent)."""
        p = np.asarray(odom.p, dtype=float)[:2]
        g = self.config.go2
        try:
            fence = Geofence(radius_m=g.geofence_radius_m, center_xy_m=p, polygon_xy_m=list(g.geofence_polygon_xy_m),
                             lookahead_s=g.geofence_lookahead_s)
        except SafetyError as exc:
            self._set_fault(str(exc), stop=False)
            return
        if fence.polygon is not None:
            d = fence.inside_distance(p)[0]
            if not d > 0:
                self._set_fault(f"the start ({p[0]:.2f}, {p[1]:.2f}) m lies {-d:.2f} m outside "
                                "go2.geofence_polygon_xy_m (odometry frame): run refused", stop=False)
                return
        self.geofence = fence
        _log.info("geofence_set", center_xy_m=[round(float(c), 3) for c in p], radius_m=fence.radius_m,
                  polygon=fence.polygon is not None, odometry_source=self.odom_select.active)

    def _control_tick(self) -> None:
        now = self.now_s()
        moving = self._moving()
        with self._lock:
            cmd = None if self._command is None else self._command.copy()
            self.odom_select.select(now, commanded_still=not moving)
            cur = self.odom_select.current()
        if self._fault is not None:
            return  # stopped by the fault (or never started): nothing more is sent
        odom, arrival = cur if cur is not None else (None, -math.inf)
        if self.geofence is None and self.gate.pose_problem(odom, arrival, now) is None:
            self._make_fence(odom)
            if self._fault is not None:
                return
        if cmd is None:
            return  # never commanded: the robot stands as it was
        if self.estop_state.engaged:
            self._reject(("estop", self.estop_state.reason or "e-stop engaged"))
            return
        if self.watchdog.expired(now):
            self._stop("command watchdog")
            return
        if not np.all(np.isfinite(cmd)):
            self._reject(("bad_command", f"commanded {cmd.tolist()}"))
            return
        pose = self.gate.pose_problem(odom, arrival, now)
        if pose is not None:
            self._reject(pose)
            return
        if self.geofence is None:
            self._reject(("no_fence", "no geofence yet"))
            return
        if self._low is not None and self._low.phase != "walk":
            self.envelope.reset()  # standing up, a skill, damping: the policy starts again from rest
        v = self.envelope.slew(self.envelope.clip(cmd))
        vxy = self.geofence.limit_body(odom.p[:2], odom.yaw, v[:2])
        if not np.array_equal(vxy, v[:2]):
            v = fit_envelope(np.array([vxy[0], vxy[1], v[2]]), self.envelope)
            self.envelope.reset(v)
        problem = self.gate.velocity_problem(v, odom, arrival, now, self.envelope, self.geofence)
        if problem is not None:
            self._reject(problem)
            return
        self._move(v)

    def _reject(self, problem: tuple[str, str]) -> None:
        """The gate rejected this tick's command: counted, logged once per reason; the robot stands
        (zero velocity; at low level the e-stop's damping is the driver's own)."""
        self.gate.reject(problem[0], problem[1], action="stand (zero velocity)")
        self._stop(f"gate: {problem[0]}")

    def _move(self, v: np.ndarray) -> None:
        vx, vy, wz = (float(x) for x in v)
        self._stopped = False
        self._ever_moved = True
        if self._low is not None:  # the walking policy tracks it (dry run: its LowCmds are not sent)
            self._low.set_velocity(v)
            return
        if self.dry_run:
            self.counters["dry_run_moves"] += 1
            _log.debug("dry_run_move", vx=round(vx, 4), vy=round(vy, 4), yaw_rate=round(wz, 4))
            return
        code = self._sport.Move(vx, vy, wz)
        self.counters["moves_sent"] += 1
        if code != 0:
            self._sdk_error("Move", code)

    def _stop(self, reason: str, force: bool = False) -> None:
        """StopMove once per stop (then nothing: the sport mode stands); the slew restarts from rest."""
        self.envelope.reset()
        if self._stopped and not force:
            return
        self._stopped = True
        self._stop_reason = reason
        _log.info("go2_stop", reason=reason, dry_run=self.dry_run)
        if self._low is not None:  # the policy stands (the e-stop's damping is the driver's own)
            self._low.set_velocity((0.0, 0.0, 0.0))
            return
        if self.dry_run:
            self.counters["dry_run_stops"] += 1
            return
        code = self._sport.StopMove()
        self.counters["stops_sent"] += 1
        if code != 0:
            self._sdk_error("StopMove", code)

    def _sdk_error(self, call: str, code: int) -> None:
        self.counters["sdk_errors"] += 1
        if call not in self._warned:
            self._warned.add(call)
            _log.error("sport_call_failed", call=call, code=int(code),
                       hint="3102: not sent (no sport service on this interface/domain); 3104: no reply in time")

