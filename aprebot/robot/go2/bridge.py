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

Commands. :meth:`Go2Robot.send` stores the command and feeds a :class:`CommandWatchdog`; a
control thread at ``go2.control_rate_hz`` re-sends it through, in order, the speed envelope
(clip and slew), the geofence (around the start position, or a polygon, in the odometry frame)
and the e-stop, as ``SportClient.Move``. It sends ``StopMove`` once and then nothing (the
sport mode stands) when the watchdog trips (no new command for ``robot.command_timeout_s``),
the e-stop is engaged (latched: a key on stdin, a ``std_msgs/Bool`` true on ``go2.estop_topic``,
or :meth:`Go2Robot.estop`, released only by :meth:`Go2Robot.release_estop`) or the odometry is
stale (a fence needs a pose). Dry run (``go2.dry_run``): everything runs, the commands are logged
and counted, no SportClient exists. Sport mode runs no skills (``supports_skills`` False).

Low level (``go2.mode`` 'lowlevel', :mod:`aprebot.robot.go2.lowlevel`): the same control thread
hands the shaped command to a :class:`LowLevelDriver` instead of ``Move`` (zero velocity on the
watchdog or stale odometry: the walking policy keeps standing), which runs this project's
walking policy on ``rt/lowstate`` at 50 Hz and publishes ``rt/lowcmd``; a command's skill is
played on the joints (``supports_skills`` True); the e-stop and a stale ``rt/lowstate`` damp the
joints (kp 0). Unitree's sport mode must not run meanwhile (it writes ``rt/lowcmd`` too): the
bridge asks the motion switcher and refuses to start while it is active (unless
``go2.release_sport_mode``).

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
from aprebot.robot.go2 import dds_types as dt
from aprebot.robot.go2.lowlevel import LowLevelDriver
from aprebot.robot.go2.safety import EStop, Geofence, SpeedEnvelope
from aprebot.robot.interface import NO_SKILL, CommandWatchdog, Robot, RobotError, RobotHealth, SkillState
from aprebot.ros import convert
from aprebot.ros.clock import ClockOffset

__all__ = ["Go2Robot", "SPORT_STATE_TOPIC", "FALL_TILT_RAD", "FALL_BODY_HEIGHT_M"]

#: Unitree's sport-mode state (position, velocity, IMU, body height) on the Go2, ~500 Hz.
SPORT_STATE_TOPIC = "rt/sportmodestate"
#: A base tilted more than this (rad) from upright is a fall (health).
FALL_TILT_RAD = 1.0
#: A standing sport mode holds the body near 0.3 m; below this (m) the robot is down (health).
FALL_BODY_HEIGHT_M = 0.12

_log = get_logger("aprebot.robot.go2")


class _StreamClock:
    """Map one stream's stamps (s, the sensor's clock) to the robot clock (s since the bridge
    started, host monotonic). 'offset': :class:`aprebot.ros.clock.ClockOffset` (the sliding
    minimum of arrival − stamp, re-estimated after a clock jump); 'host': the stamp is host
    wall-clock time (the drivers' host-time stamps, PTP or chrony).

    A LiDAR frame is observed at the time of its newest point (stamp + the largest point offset),
    not its stamp: the Livox driver stamps a frame with its first point and publishes it once it
    is complete, and the offset estimator would otherwise take the frame's span for clock offset
    and place every point that much late (``aprebot calib check`` on the stand-in found the
    streams aligned best with the LiDAR −20 ms before this)."""

    def __init__(self, mode: str, t0_monotonic: float, name: str):
        self.mode = mode
        self._t0 = t0_monotonic
        self._wall_minus_mono = time.time() - time.monotonic()
        self.offset = ClockOffset(name=name)

    def observe(self, stamp_s: float, arrival_s: float) -> None:
        """A message stamped ``stamp_s`` arrived at robot time ``arrival_s``."""
        if self.mode == "offset":
            self.offset.update(stamp_s, arrival_s)

    def to_robot(self, stamp_s: float) -> float:
        if self.mode == "host":
            return stamp_s - self._wall_minus_mono - self._t0
        return self.offset.to_host(stamp_s) if self.offset.ready else stamp_s


class _Latest:
    """The newest message of one topic, its arrival time, and how many were never read."""

    def __init__(self, clock: _StreamClock):
        self.clock = clock
        self.msg = None
        self.arrival_s = -math.inf
        self.fresh = False
        self.received = 0
        self.dropped = 0


class Go2Robot(Robot):
    """A Go2 over DDS (see the module doc). ``config`` is the full config (sections ``go2``,
    ``robot``, ``camera``); ``interface``, ``domain_id``, ``dry_run`` override ``go2.*``;
    ``estop_stdin`` reads the operator's e-stop key from stdin (a line engages it; the word
    ``release`` releases it). :meth:`stats` counts what the bridge did."""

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
        self._odom_source = g.odometry_source
        self._t0 = time.monotonic()
        self._base_rig = rig_from_config(config)
        self._intrinsics = None
        self._lock = threading.Lock()
        self.envelope = SpeedEnvelope.from_config(g, self.control_period_s)
        self.geofence: Geofence | None = None  # centred on the first pose
        self.estop_state = EStop("go2")
        self.watchdog = CommandWatchdog(config.robot.command_timeout_s, name="go2")
        self.counters = {"moves_sent": 0, "stops_sent": 0, "dry_run_moves": 0, "dry_run_stops": 0,
                         "sdk_errors": 0, "bad_messages": 0, "lidar_dropped": 0, "rgbd_dropped": 0}
        self._command: np.ndarray | None = None  # the latest command (vx, vy, yaw rate), None before the first
        self._stopped = True
        self._stop_reason = ""
        self._warned: set[str] = set()
        self._streams = {k: _Latest(_StreamClock(g.clock, self._t0, f"go2.{k}"))
                         for k in ("lidar", "color", "depth", "info", "lio", "sport")}
        self._colors: dict[int, tuple] = {}  # stamp ns -> (msg, arrival); the last few, for pairing
        self._depths: dict[int, tuple] = {}
        self._last_rgbd_ns = -1
        self._odom: Odometry | None = None
        self._sport_height_m: float | None = None
        self._sport_quat = None
        self._open_dds(g)
        self._low: LowLevelDriver | None = None
        self._sport = None
        if self.mode == "lowlevel":
            if not self.dry_run:
                self._check_sport_mode(g)
            self._low = LowLevelDriver(g, estop=self.estop_state, now=self.now_s, dry_run=self.dry_run)
        elif not self.dry_run:
            self._sport = self._sport_client()
        self._next_tick = time.monotonic()
        self._running = True
        self._thread = threading.Thread(target=self._control_loop, name="go2-control", daemon=True)
        self._thread.start()
        if estop_stdin:
            threading.Thread(target=self._read_stdin, name="go2-estop-stdin", daemon=True).start()
        _log.info("go2_bridge_started", interface=self.interface, domain_id=self.domain_id, dry_run=self.dry_run,
                  mode=self.mode, control_rate_hz=g.control_rate_hz)

    # -- DDS ------------------------------------------------------------------------------

    def _open_dds(self, g) -> None:
        from unitree_sdk2py.core.channel import ChannelFactoryInitialize, ChannelSubscriber
        from unitree_sdk2py.idl.nav_msgs.msg.dds_ import Odometry_
        from unitree_sdk2py.idl.unitree_go.msg.dds_ import SportModeState_

        try:
            ChannelFactoryInitialize(self.domain_id, self.interface)
        except Exception as exc:  # noqa: BLE001 — the SDK raises a bare Exception
            raise RobotError(f"go2.interface {self.interface!r}, domain {self.domain_id}: DDS could not start ({exc}); "
                             "is the interface up (`ip link`)?") from None
        subs = [(dt.ros_topic(g.lidar_topic), dt.PointCloud2_, "lidar"), (dt.ros_topic(g.color_topic), dt.Image_, "color"),
                (dt.ros_topic(g.depth_topic), dt.Image_, "depth"), (dt.ros_topic(g.camera_info_topic), dt.CameraInfo_, "info"),
                (dt.ros_topic(g.odometry_topic), Odometry_, "lio"), (SPORT_STATE_TOPIC, SportModeState_, "sport")]
        self._subs = []
        for topic, kind, key in subs:
            sub = ChannelSubscriber(topic, kind)
            sub.Init(lambda msg, key=key: self._on_message(key, msg), 0)
            self._subs.append(sub)
        estop = ChannelSubscriber(dt.ros_topic(g.estop_topic), dt.Bool_)
        estop.Init(self._on_estop, 0)
        self._subs.append(estop)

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
        """A DDS listener thread: keep the newest message (no conversion here)."""
        now = self.now_s()
        s = self._streams[key]
        try:
            stamp = convert.stamp_to_s(msg.stamp if key == "sport" else msg.header.stamp)
        except Exception:  # noqa: BLE001 — a malformed message is counted, never raised in a DDS thread
            self.counters["bad_messages"] += 1
            return
        with self._lock:
            if key != "lidar":  # a LiDAR frame is observed at its newest point, once decoded (lidar())
                s.clock.observe(stamp, now)
            if s.fresh and key in ("lidar",):
                self.counters["lidar_dropped"] += 1
            s.msg, s.arrival_s, s.fresh = msg, now, True
            s.received += 1
            if key in ("color", "depth"):
                table = self._colors if key == "color" else self._depths
                table[round(stamp * 1e9)] = (msg, now)
                while len(table) > 4:
                    table.pop(min(table))
            elif key == "sport":
                self._on_sport(msg, s.clock.to_robot(stamp))
            elif key == "lio" and self._odom_source != "sport":
                self._on_lio(msg, s.clock.to_robot(stamp))

    def _on_sport(self, msg, t_s: float) -> None:
        """The sport-mode state: body height and orientation (health); odometry when the LIO
        topic is not used or silent. Its position and velocity are in the odometry frame, the
        IMU quaternion (w, x, y, z) body → odometry, the gyroscope in the body frame."""
        q = np.asarray(msg.imu_state.quaternion, dtype=float)
        self._sport_height_m = float(msg.body_height)
        self._sport_quat = q
        lio = self._streams["lio"]
        if self._odom_source == "lio" or (self._odom_source == "auto" and self.now_s() - lio.arrival_s <= self._stale_s):
            return
        self._odom = Odometry(t_s, np.asarray(msg.position, dtype=float), q, np.asarray(msg.velocity, dtype=float),
                              np.asarray(msg.imu_state.gyroscope, dtype=float))

    def _on_lio(self, msg, t_s: float) -> None:
        try:
            odom = convert.msg_to_odometry(msg)
        except Exception as exc:  # noqa: BLE001 — counted and logged once
            self._bad("lio", exc)
            return
        self._odom = replace(odom, t_s=t_s)

    def _on_estop(self, msg) -> None:
        if bool(getattr(msg, "data", False)):
            self.estop_state.engage("e-stop topic")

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

    def _bad(self, what: str, exc: Exception) -> None:
        self.counters["bad_messages"] += 1
        if what not in self._warned:
            self._warned.add(what)
            _log.warning("bad_message", stream=what, error=str(exc), action="skipped (counted; logged once)")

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
        return self._odom

    def lidar(self) -> LidarFrame | None:
        s = self._streams["lidar"]
        with self._lock:
            if not s.fresh:
                return None
            msg, arrival, s.fresh = s.msg, s.arrival_s, False
        try:
            frame = convert.pointcloud2_to_lidar(msg)
            newest = float(np.max(frame.t_offset_s)) if len(frame) else 0.0
            s.clock.observe(frame.t_s + (newest if math.isfinite(newest) else 0.0), arrival)
            return replace(frame, t_s=s.clock.to_robot(frame.t_s))
        except Exception as exc:  # noqa: BLE001
            self._bad("lidar", exc)
            return None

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
            return replace(frame, t_s=clock.to_robot(frame.t_s))
        except Exception as exc:  # noqa: BLE001
            self._bad("rgbd", exc)
            return None

    def send(self, command: VelocityCommand) -> None:
        """Store the command for the control thread (which shapes it and re-sends it)."""
        with self._lock:
            self._command = np.array([command.vx, command.vy, command.yaw_rate], dtype=float)
            self.watchdog.feed(self.now_s())
        if command.skill is not None and self._low is not None:
            self._low.start_skill(command.skill)  # refused (counted) while one runs: it is never cut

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
        tilt is the fresh rt/lowstate IMU's (the sport-mode state may be silent there)."""
        quat = self._sport_quat
        sport_fresh = quat is not None and self.now_s() - self._streams["sport"].arrival_s <= self._stale_s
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
        """Stop the control thread and the robot (StopMove), close the subscribers."""
        if not self._running:
            return
        self._running = False
        self._thread.join(timeout=2.0)
        self._stop("bridge closed", force=True)
        if self._low is not None:
            self._low.close()  # its last commands damp the joints
        for sub in self._subs:
            try:
                sub.Close()
            except Exception:  # noqa: BLE001 — closing on the way out
                pass

    # -- safety and the control thread ---------------------------------------------------------

    def estop(self, reason: str = "requested") -> None:
        """Engage the e-stop (latched)."""
        self.estop_state.engage(reason)

    def release_estop(self) -> bool:
        """Release the e-stop explicitly; True when it was engaged."""
        return self.estop_state.release()

    def stats(self) -> dict:
        """Counters: commands sent (or logged in dry run), stops, watchdog trips, e-stop
        engagements, envelope and fence clips, messages received, dropped and malformed."""
        out = dict(self.counters)
        out.update(watchdog_trips=self.watchdog.trips, estops=self.estop_state.engagements,
                   envelope_clipped=self.envelope.clipped,
                   geofence_clipped=0 if self.geofence is None else self.geofence.clipped,
                   **{f"{k}_received": s.received for k, s in self._streams.items()})
        if self._low is not None:
            out.update(self._low.counters, lowlevel_phase=self._low.phase)
        return out

    def _control_loop(self) -> None:
        next_t = time.monotonic()
        while self._running:
            try:
                self._control_tick()
            except Exception as exc:  # noqa: BLE001 — the thread must not die silently with the robot moving
                _log.error("control_tick_failed", error=f"{type(exc).__name__}: {exc}", action="stopping")
                self._stop("control error")
            next_t += self.control_period_s
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()

    def _control_tick(self) -> None:
        now = self.now_s()
        with self._lock:
            cmd = None if self._command is None else self._command.copy()
            odom = self._odom
        if cmd is None:
            return  # never commanded: the robot stands as it was
        reason = ""
        if self.estop_state.engaged:
            reason = "e-stop"
        elif self.watchdog.expired(now):
            reason = "command watchdog"
        elif odom is None or now - odom.t_s > self._stale_s or not np.all(np.isfinite(odom.p)):
            reason = "no fresh odometry (the geofence needs a pose)"
        if reason:
            self._stop(reason)
            return
        if self.geofence is None:
            self.geofence = Geofence.from_config(self.config.go2, odom.p[:2])
            _log.info("geofence_set", center_xy_m=[round(float(c), 3) for c in odom.p[:2]],
                      radius_m=self.geofence.radius_m, polygon=self.geofence.polygon is not None)
        if self._low is not None and self._low.phase != "walk":
            self.envelope.reset()  # standing up, a skill, damping: the policy starts again from rest
        v = self.envelope.slew(self.envelope.clip(cmd))
        vxy = self.geofence.limit_body(odom.p[:2], odom.yaw, v[:2])
        if not np.array_equal(vxy, v[:2]):
            v = np.array([vxy[0], vxy[1], v[2]])
            self.envelope.reset(v)
        self._move(v)

    def _move(self, v: np.ndarray) -> None:
        vx, vy, wz = (float(x) for x in v)
        self._stopped = False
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

