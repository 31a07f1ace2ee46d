"""The mission loop: robot → perception → behaviour tree → command → robot, once per control tick.

It is the same loop on the simulator and on a real Go2: it only uses the
:class:`aprebot.robot.interface.Robot` interface. Each tick the robot's skill state goes to the
tree with the perception frame (``Perception.skill_active``), and the skill the tree asks for
goes to the robot in the command (``VelocityCommand.skill``). Where the backend also has ground
truth (the simulator), a :class:`TruthSource` is sampled each tick for the metrics — never for
the controller.

Safe fallbacks, each logged once per episode (structlog) and counted in the result:
stale or non-finite odometry holds the robot still; a perception failure or a controller
exception holds it still for that tick; a fall ends the mission. Every way out of the loop —
the end of the mission, a fall, an exception, Ctrl-C, SIGTERM — sends a zero command last.
"""

from __future__ import annotations

import gc
import json
import math
import signal
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.messages import Decision, Perception, TrackSet
from aprebot.perception.base import PerceptionSource, odometry_to_state
from aprebot.core.codec import frame_to_json
from aprebot.robot.interface import NO_SKILL as _NO_SKILL, Robot, TruthSample, TruthSource
from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame, VelocityCommand

__all__ = ["MissionLog", "MissionResult", "MissionTerminated", "MissionTick", "MissionTap", "TargetView",
           "target_view", "forecast_horizon_s", "run_mission"]

#: The command sent on every way out of the mission loop.
STOP = VelocityCommand(0.0, 0.0, 0.0)


class MissionTerminated(KeyboardInterrupt):
    """SIGTERM stopped the mission. Raised by :func:`run_mission` after the clean stop (zero
    command sent, logs closed, the previous SIGTERM handler back), so the process still ends as
    a terminated one should; ``result`` is the :class:`MissionResult` so far (``end`` 'terminated')."""

    def __init__(self, result: "MissionResult"):
        super().__init__("mission terminated by SIGTERM")
        self.result = result


@dataclass(frozen=True)
class TargetView:
    """The engaged target as perception reported it this tick: its ``id``, ``p`` (3,) m and
    ``v`` (3,) m/s in W, radius ``r`` m, ``source`` 'camera' (a camera track: T^C applies) or
    'lidar', and ``distance_m``, the horizontal distance from the robot's base to its centre.

    ``p``, ``v`` are the state the tree acts on: with ``predicted``, the forecast ``horizon_s``
    ahead (:class:`~aprebot.perception.predict.source.PredictingSource`; None: unknown).
    ``p_now``, ``v_now`` (W) and ``distance_now_m`` are the state as measured at the tick
    (``p``, ``v`` themselves when not predicted)."""

    id: int
    p: np.ndarray
    v: np.ndarray
    r: float
    source: str
    distance_m: float
    p_now: np.ndarray | None = None
    v_now: np.ndarray | None = None
    distance_now_m: float | None = None
    predicted: bool = False
    horizon_s: float | None = None


def target_view(frame: Perception | None, target_id: int | None, horizon_s: float | None = None) -> TargetView | None:
    """The target ``target_id`` in ``frame``'s tracks (the camera's state first, as the tree
    uses it), or None when there is none or it is not in the frame. ``horizon_s``: how far ahead
    the source forecasts the tracks (s), recorded when the tracks are a forecast."""
    if frame is None or target_id is None:
        return None
    robot_xy = np.asarray(frame.robot.p[:2], dtype=float)
    for source, tracks in (("camera", frame.camera), ("lidar", frame.lidar)):
        row = tracks.index_of(target_id)
        if row is not None:
            p, v = np.asarray(tracks.p[row], dtype=float), np.asarray(tracks.v[row], dtype=float)
            predicted = tracks.p_now is not None
            p_now = np.asarray(tracks.p_now[row], dtype=float) if predicted else p
            v_now = np.asarray(tracks.v_now[row], dtype=float) if predicted else v
            return TargetView(int(target_id), p, v, float(tracks.r[row]), source, float(np.hypot(*(p[:2] - robot_xy))),
                              p_now, v_now, float(np.hypot(*(p_now[:2] - robot_xy))), predicted,
                              horizon_s if predicted else None)
    return None


def forecast_horizon_s(perception) -> float | None:
    """How far ahead (s) ``perception`` forecasts the tracks: a PredictingSource's ``latency_s``
    (``prediction.latency_s``, ``prediction.oracle_latency_s`` over an oracle); else None."""
    h = getattr(perception, "latency_s", None)
    return float(h) if isinstance(h, (int, float)) and math.isfinite(h) else None


@dataclass(frozen=True)
class MissionTick:
    """Everything one control tick consumed and produced, handed to each :class:`MissionTap`
    after the command is sent: tick ``k`` at robot time ``t_s`` (s); the frames the robot gave
    (``odom``, ``lidar``, ``rgbd``; None when there was no new one), the ``frame`` perception made
    (None when the tick held still before perception ran), the ``decision`` and the ``command``
    sent; whether a skill owned the legs before (``skill_before``) and after the send
    (``skill_after``), the skill ``started`` now (its name, or None); the ``target``; and the
    ``perception`` source and ``controller`` that ran (for taps that show their insides)."""

    k: int
    t_s: float
    odom: Odometry | None
    lidar: LidarFrame | None
    rgbd: RGBDFrame | None
    frame: Perception | None
    decision: Decision
    command: VelocityCommand
    skill_before: bool
    skill_after: bool
    started: str | None
    target: TargetView | None
    perception: PerceptionSource
    controller: object


class MissionTap(Protocol):
    """An observer of the mission loop (a recorder, a live view, a video): ``on_mission_tick``
    runs once per tick after the command is sent. A tap that raises is logged once and dropped
    for the rest of the mission: watching must never stop the robot."""

    def on_mission_tick(self, tick: MissionTick) -> None: ...


@dataclass
class MissionLog:
    """Everything recorded per tick, kept in memory for the metrics and the plot.

    ``truth[k]`` is sampled at ``t_s[k]``, before tick k's command runs, so its contacts and
    energy are those of tick k − 1; ``final_truth`` is sampled once more after the last tick
    (its contacts, energy and a fall that ended the mission belong to the last tick)."""

    t_s: list = field(default_factory=list)
    decisions: list = field(default_factory=list)
    truth: list = field(default_factory=list)
    targets: list = field(default_factory=list)
    final_truth: TruthSample | None = None


@dataclass
class MissionResult:
    """How the mission ended and what it cost: ``ticks`` run, ``sim_s`` robot-clock seconds,
    ``wall_s``, ``end`` ('duration', 'fell', 'stopped' by Ctrl-C or 'terminated' by SIGTERM),
    fallback ``counters``."""

    ticks: int
    sim_s: float
    wall_s: float
    end: str
    log: MissionLog
    counters: dict

    @property
    def rtf(self) -> float:
        """Real-time factor: robot seconds per wall-clock second."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf


def _odometry_ok(odom: Odometry | None, now_s: float, stale_s: float) -> str:
    if odom is None:
        return "no odometry yet"
    if not (np.all(np.isfinite(odom.p)) and np.all(np.isfinite(odom.v)) and np.all(np.isfinite(odom.q))):
        return "non-finite odometry"
    if now_s - odom.t_s > stale_s + 1e-6:  # the tolerance absorbs the clock's float rounding
        return f"odometry {now_s - odom.t_s:.3f} s old (limit {stale_s} s)"
    return ""


def _vec(a, digits=4) -> list:
    return [round(float(x), digits) for x in a]


def run_mission(
    robot: Robot,
    perception: PerceptionSource,
    controller,
    duration_s: float,
    *,
    stale_odometry_s: float = 0.1,
    truth: TruthSource | None = None,
    log_path: str | Path | None = None,
    replay_path: str | Path | None = None,
    progress: Callable[[int, int, Decision], None] | None = None,
    taps: tuple | list = (),
) -> MissionResult:
    """Run ``duration_s`` of robot time (s) at the robot's control period. ``truth`` (never shown
    to the controller) is sampled every tick and once after the last (see :class:`MissionLog`).
    ``log_path`` gets one JSON object per tick (decision, command, odometry, frames received,
    truth when known; ``"skill"``, the name of the skill this tick's command started or null, and
    ``"skill_active"``, whether a skill owns the legs this tick); ``replay_path`` the perception
    frames in the ``aprebot tree replay`` input format, so another tree can be tried offline on
    the same run. Both are flushed every
    tick: an interrupted run keeps what it recorded. Each of ``taps`` (:class:`MissionTap`) gets
    the tick's :class:`MissionTick` after its command is sent, before the robot advances (a failing tap is logged once and dropped, counted in
    ``tap_errors``). ``log.targets`` holds each tick's :class:`TargetView` (None: no target).

    On every way out a zero command is sent last. Ctrl-C ends the mission (``end`` 'stopped')
    and returns; SIGTERM (handled for the run, in the main thread, the previous handler restored
    after) stops it after the current tick and raises :class:`MissionTerminated`; any other
    exception propagates after the stop. A controller exception does not end the mission: that
    tick holds still (logged once, counted in ``controller_errors``)."""
    logger = get_logger("aprebot.robot.mission")
    n_ticks = max(1, int(round(duration_s / robot.control_period_s)))
    log = MissionLog()
    counters = {"lidar_frames": 0, "rgbd_frames": 0, "held_odometry": 0, "perception_errors": 0,
                "controller_errors": 0, "tap_errors": 0}
    taps = list(taps)
    warned: set[str] = set()
    skills_ok = bool(getattr(robot, "supports_skills", False))  # whether a skill asked for can run
    horizon_s = forecast_horizon_s(perception)  # how far ahead the tree's tracks are forecast (None: not)
    logf = open(log_path, "w", encoding="utf-8") if log_path else None
    replayf = open(replay_path, "w", encoding="utf-8") if replay_path else None
    end = "duration"
    terminate = _SigtermStop()
    gc.collect()
    gc.freeze()  # start-up objects (trees, models) leave the cyclic GC's scans: no long pauses
    start = time.perf_counter()
    t0 = robot.now_s()
    try:
        terminate.install()
        for k in range(n_ticks):
            t = robot.now_s()
            skill_active = robot.skill_state().active
            odom = robot.odometry()
            lidar, rgbd = robot.lidar(), robot.rgbd()
            counters["lidar_frames"] += lidar is not None
            counters["rgbd_frames"] += rgbd is not None
            problem = _odometry_ok(odom, t, stale_odometry_s)
            frame = None
            if problem:
                counters["held_odometry"] += 1
                if "odom" not in warned:
                    logger.warning("holding_still", t=round(t, 4), reason=problem)
                    warned.add("odom")
                decision = Decision.hold_still(t)
            else:
                try:
                    frame = perception.update(t, odom, lidar, rgbd)
                except Exception as exc:  # noqa: BLE001 — a perception bug must not run the robot blind
                    counters["perception_errors"] += 1
                    if "perception" not in warned:
                        logger.error("perception_failed", t=round(t, 4), mode=perception.name,
                                     error=f"{type(exc).__name__}: {exc}")
                        warned.add("perception")
                    frame = Perception(t, odometry_to_state(odom), TrackSet.empty(), TrackSet.empty(),
                                       skill_active=skill_active)
                    decision = Decision.hold_still(t)
                else:
                    if skill_active:  # the tree sees it as perception (the reflex starts no second skill)
                        frame = replace(frame, skill_active=True)
                    if not skills_ok:  # a velocity-only robot: a reflex must not wait for a skill
                        frame = replace(frame, skills_available=False)
                    try:
                        decision = controller.step(frame)
                    except Exception as exc:  # noqa: BLE001 — a decision bug holds still, as a perception one does
                        counters["controller_errors"] += 1
                        if "controller" not in warned:
                            logger.error("controller_failed", t=round(t, 4),
                                         error=f"{type(exc).__name__}: {exc}")
                            warned.add("controller")
                        decision = Decision.hold_still(t)
            command = VelocityCommand(float(decision.v_cmd[0]), float(decision.v_cmd[1]), float(decision.yaw_rate),
                                      decision.skill)
            robot.send(command)
            skill = robot.skill_state() if command.skill is not None or skill_active else _NO_SKILL
            # started: asked for while none ran, and running now (a velocity-only robot drops it)
            started = command.skill.name if command.skill is not None and not skill_active and skill.active else None
            sample = truth.truth() if truth is not None else None
            target = target_view(frame, decision.target_id, horizon_s)
            log.t_s.append(t)
            log.decisions.append(decision)
            log.truth.append(sample)
            log.targets.append(target)
            if taps:
                tick = MissionTick(k, t, odom, lidar, rgbd, frame, decision, command, skill_active,
                                   skill.active, started, target, perception, controller)
                for tap in list(taps):
                    try:
                        tap.on_mission_tick(tick)
                    except Exception as exc:  # noqa: BLE001 — an observer must never stop the robot
                        counters["tap_errors"] += 1
                        taps.remove(tap)
                        logger.error("tap_failed", t=round(t, 4), tap=type(tap).__name__,
                                     error=f"{type(exc).__name__}: {exc}", action="tap dropped for this mission")
            if logf:
                logf.write(json.dumps(_tick_json(t, odom, decision, frame, lidar, rgbd, sample, started,
                                                 skill.active, target)) + "\n")
                logf.flush()
            if replayf and frame is not None:
                replayf.write(json.dumps(frame_to_json(frame)) + "\n")
                replayf.flush()
            if progress:
                progress(k, n_ticks, decision)
            if terminate.requested:
                end = "terminated"
                break
            robot.wait_tick()
            health = robot.health()
            if health.fallen:
                logger.warning("fell", t=round(robot.now_s(), 4), reason=health.reason)
                end = "fell"
                break
            if terminate.requested:
                end = "terminated"
                break
    except KeyboardInterrupt:
        end = "terminated" if terminate.requested else "stopped"
    finally:
        _send_stop(robot, logger)
        terminate.restore()
        gc.unfreeze()
        for f in (logf, replayf):
            if f:
                f.close()
    wall = time.perf_counter() - start
    if truth is not None:  # what the last tick did (contacts, energy, the fall that ended it)
        log.final_truth = truth.truth()
    result = MissionResult(len(log.t_s), robot.now_s() - t0, wall, end, log, counters)
    if end == "terminated":
        logger.warning("terminated", t=round(robot.now_s(), 4), reason="SIGTERM: stopped the robot")
        raise MissionTerminated(result)
    return result


def _send_stop(robot: Robot, logger) -> None:
    """Send the zero command; a robot that cannot take it is logged, never masks the way out."""
    try:
        robot.send(STOP)
    except Exception as exc:  # noqa: BLE001 — already on the way out (maybe because the robot failed)
        logger.error("stop_not_sent", error=f"{type(exc).__name__}: {exc}")


class _SigtermStop:
    """For one mission: SIGTERM asks the loop to stop after the current tick (``requested``);
    a second SIGTERM interrupts at once. Only the main thread can install signal handlers: in
    any other thread this does nothing (the caller's own handling applies)."""

    def __init__(self) -> None:
        self.requested = False
        self._old = None
        self._installed = False

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        self._old = signal.signal(signal.SIGTERM, self._handle)
        self._installed = True

    def _handle(self, signum, frame) -> None:
        if self.requested:  # asked twice: the loop did not get round to it
            raise KeyboardInterrupt("second SIGTERM")
        self.requested = True

    def restore(self) -> None:
        if self._installed:
            signal.signal(signal.SIGTERM, self._old if self._old is not None else signal.SIG_DFL)
            self._installed = False


def _tick_json(t, odom, decision: Decision, frame, lidar, rgbd, sample: TruthSample | None,
               skill: str | None = None, skill_active: bool = False, target: TargetView | None = None) -> dict:
    out = {
        "t": round(float(t), 4),
        "decision": decision.to_json(4),
        "skill": skill,
        "skill_active": bool(skill_active),
        "odom": None if odom is None else {"p": _vec(odom.p), "v": _vec(odom.v), "yaw": round(odom.yaw, 4)},
        "tracks": None if frame is None else {
            "lidar": [int(i) for i in frame.lidar.ids], "camera": [int(i) for i in frame.camera.ids]},
        "frames": {"lidar": None if lidar is None else len(lidar), "rgbd": rgbd is not None},
        "target": None if target is None else {
            "id": target.id, "source": target.source, "p": _vec(target.p, 3), "v": _vec(target.v, 3),
            "r": round(target.r, 3), "distance_m": round(target.distance_m, 3),
            **({} if target.p_now is None else {"p_now": _vec(target.p_now, 3),
                                                "distance_now_m": round(target.distance_now_m, 3)})},
    }
    if sample is not None:
        out["truth"] = {
            "robot_p": _vec(sample.robot_p), "robot_yaw": round(sample.robot_yaw, 4),
            **({} if sample.robot_quat is None else {"robot_quat": _vec(sample.robot_quat, 5)}),
            "obstacle_p": [_vec(p, 3) for p in sample.obstacle_p],
            **({} if sample.body_clearance_m is None else {"clearance_m": _vec(sample.body_clearance_m)}),
            "contact": [bool(c) for c in sample.contact], "fallen": bool(sample.fallen),
            "energy_j": round(sample.energy_increment_j, 5),
        }
    return out
