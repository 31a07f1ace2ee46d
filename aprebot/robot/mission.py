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
import math
import signal
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.messages import Decision, Perception, TrackSet
from aprebot.perception.base import PerceptionSource, odometry_to_state
from aprebot.robot.interface import NO_SKILL as _NO_SKILL, Robot, TruthSample, TruthSource
from aprebot.robot.taps import MissionTap, PerceptionLog, TapSet, TickLog
from aprebot.robot.tick import MissionTick, TargetView, forecast_horizon_s, target_view
from aprebot.core.frames import Odometry, VelocityCommand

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

    Each tick's :class:`MissionTick` (the tick record, with its ``record`` description) goes to
    the taps (:mod:`aprebot.robot.taps`) after its command is sent, before the robot advances:
    first each of ``taps`` (:class:`MissionTap`; a failing one is logged once and dropped,
    counted in ``tap_errors``), then the mission's logs: ``log_path`` gets one JSON object per
    tick (:class:`~aprebot.robot.taps.TickLog`: decision, odometry, frames received, truth when
    known; ``"skill"``, the name of the skill this tick's command started or null, and
    ``"skill_active"``, whether a skill owns the legs this tick); ``replay_path`` the perception
    frames in the ``aprebot tree replay`` input format (:class:`~aprebot.robot.taps.PerceptionLog`),
    so another tree can be tried offline on the same run. Both are flushed every tick: an
    interrupted run keeps what it recorded. ``log.targets`` holds each tick's
    :class:`TargetView` (None: no target).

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
    warned: set[str] = set()
    skills_ok = bool(getattr(robot, "supports_skills", False))  # whether a skill asked for can run
    horizon_s = forecast_horizon_s(perception)  # how far ahead the tree's tracks are forecast (None: not)
    logs = [TickLog(log_path)] if log_path else []
    if replay_path:
        logs.append(PerceptionLog(replay_path))
    tapset = TapSet(taps, logs, logger, counters)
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
            frame, decision = _decide(t, odom, lidar, rgbd, skill_active, skills_ok, perception, controller,
                                      stale_odometry_s, counters, warned, logger)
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
            if tapset:
                tapset.send(MissionTick(k, t, odom, lidar, rgbd, frame, decision, command, skill_active,
                                        skill.active, started, target, perception, controller, sample))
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
        tapset.close()
    wall = time.perf_counter() - start
    if truth is not None:  # what the last tick did (contacts, energy, the fall that ended it)
        log.final_truth = truth.truth()
    result = MissionResult(len(log.t_s), robot.now_s() - t0, wall, end, log, counters)
    if end == "terminated":
        logger.warning("terminated", t=round(robot.now_s(), 4), reason="SIGTERM: stopped the robot")
        raise MissionTerminated(result)
    return result


def _decide(t, odom, lidar, rgbd, skill_active: bool, skills_ok: bool, perception, controller, stale_odometry_s: float,
            counters: dict, warned: set, logger) -> tuple[Perception | None, Decision]:
    """Tick ``t``'s perception frame and decision, with the fallbacks: stale or non-finite
    odometry holds still before perception runs (no frame); a perception failure holds still
    with an empty frame; a controller failure holds still. Each is counted in ``counters`` and
    logged once per mission (``warned``)."""
    problem = _odometry_ok(odom, t, stale_odometry_s)
    if problem:
        counters["held_odometry"] += 1
        if "odom" not in warned:
            logger.warning("holding_still", t=round(t, 4), reason=problem)
            warned.add("odom")
        return None, Decision.hold_still(t)
    try:
        frame = perception.update(t, odom, lidar, rgbd)
    except Exception as exc:  # noqa: BLE001 — a perception bug must not run the robot blind
        counters["perception_errors"] += 1
        if "perception" not in warned:
            logger.error("perception_failed", t=round(t, 4), mode=perception.name,
                         error=f"{type(exc).__name__}: {exc}")
            warned.add("perception")
        frame = Perception(t, odometry_to_state(odom), TrackSet.empty(), TrackSet.empty(), skill_active=skill_active)
        return frame, Decision.hold_still(t)
    if skill_active:  # the tree sees it as perception (the reflex starts no second skill)
        frame = replace(frame, skill_active=True)
    if not skills_ok:  # a velocity-only robot: a reflex must not wait for a skill
        frame = replace(frame, skills_available=False)
    try:
        decision = controller.step(frame)
    except Exception as exc:  # noqa: BLE001 — a decision bug holds still, as a perception one does
        counters["controller_errors"] += 1
        if "controller" not in warned:
            logger.error("controller_failed", t=round(t, 4), error=f"{type(exc).__name__}: {exc}")
            warned.add("controller")
        decision = Decision.hold_still(t)
    return frame, decision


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
