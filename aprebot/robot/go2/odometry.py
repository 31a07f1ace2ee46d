"""One odometry frame per run for the Go2 bridge, pure numpy: which source (the LIO node's
``nav_msgs/Odometry`` or Unitree's sport-mode state) the bridge's pose comes from, fixed at the
start, and the checks each pose passes before it is kept.

``go2.odometry_source`` 'lio' or 'sport': that source only; when it goes stale the bridge's pose
is stale and the robot stands, it never falls back to the other. 'auto': the LIO source when a
fresh LIO pose arrives within ``go2.odometry_start_window_s`` of the start, else the sport-mode
state (the first fresh one after the window). Afterwards 'auto' switches only when the active
source is stale (or discontinuous) and the other is fresh, *and* the robot stands still (the
bridge's last command and the new source's measured speed both under :data:`STILL_SPEED_M_S` and
:data:`STILL_YAW_RATE_RAD_S`, no skill running): a logged ``odometry_source_switched`` event.

The run keeps one frame: at a switch the new source's poses are mapped into the frame the run
started in by the planar transform (yaw about z, and a translation) that puts the new source's
pose at the switch instant onto the last pose of the old one (stale by at most a little more than
``go2.sensor_stale_s``, during which the robot was stopped). The geofence, the mission's map and
tracks and the recorded poses therefore stay valid, re-anchored by construction; the offset is
logged and :attr:`OdometrySelector.epoch` counts the switches, so a consumer that keeps
registration state of its own can tell (``Go2Robot.odometry_epoch``).

Each pose offered is checked (:func:`aprebot.robot.go2.gate.odometry_problem`: finite, unit
quaternion, plausible values), its raw stamp must be newer than the last one accepted from its
source (out-of-order and repeated messages are rejected), and a position or yaw step larger than a
Go2 can make in the time between the stamps (:data:`aprebot.robot.go2.gate.JUMP_SPEED_M_S`) marks
the source *discontinuous* (its frame jumped, e.g. a restarted LIO node): it is not used again
this run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from aprebot.core.frames import Odometry
from aprebot.core.log import get_logger
from aprebot.core.transforms import wrap_angle, yaw_to_quat
from aprebot.robot.go2.gate import JUMP_SLACK_M, JUMP_SPEED_M_S, odometry_problem

__all__ = ["OdometrySelector", "STILL_SPEED_M_S", "STILL_YAW_RATE_RAD_S", "SOURCES"]

SOURCES = ("lio", "sport")
#: Below these (m/s, rad/s) the robot counts as standing still for a source switch.
STILL_SPEED_M_S = 0.05
STILL_YAW_RATE_RAD_S = 0.1
#: A yaw step faster than this (rad/s, plus 0.3 rad) between two poses is a frame jump.
JUMP_YAW_RATE_RAD_S = 6.0

_log = get_logger("aprebot.robot.go2.odometry")


@dataclass(frozen=True)
class _Kept:
    odom: Odometry  # as the source reports it (its own frame), quaternion normalised
    arrival_s: float  # robot clock, s
    stamp_s: float  # the source's raw stamp, s


def _rz(yaw: float) -> np.ndarray:
    """(3, 3) rotation by ``yaw`` rad about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _qmul(a, b) -> np.ndarray:
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


class OdometrySelector:
    """The run's odometry source and frame (see the module doc). ``mode`` 'auto', 'lio' or
    'sport'; ``stale_s`` (s) a pose's age limit; ``start_window_s`` (s, robot clock from the
    start) how long 'auto' waits for LIO. Not thread-safe: the bridge calls it under its lock."""

    def __init__(self, mode: str, *, stale_s: float, start_window_s: float, name: str = "go2"):
        if mode not in ("auto", *SOURCES):
            raise ValueError(f"go2.odometry_source must be 'auto', 'lio' or 'sport', got {mode!r}")
        self.mode = mode
        self.stale_s = float(stale_s)
        self.start_window_s = float(start_window_s)
        self.name = name
        self.active: str | None = None if mode == "auto" else mode
        self.epoch = 0  # the source switches so far
        self.discontinuous: set[str] = set()
        self._anchor = (0.0, np.zeros(3))  # run ← active source: yaw rad, translation m
        self._kept: dict[str, _Kept | None] = {s: None for s in SOURCES}
        self._waiting_logged = False

    def wanted(self, source: str) -> bool:
        """Whether poses of ``source`` are of any use (a fixed mode ignores the other source)."""
        return self.mode == "auto" or source == self.mode

    # -- input --------------------------------------------------------------------------------

    def offer(self, source: str, odom: Odometry, arrival_s: float, stamp_s: float, *,
              checked: bool = False) -> str | None:
        """Keep ``odom`` of ``source`` (its own frame; received at ``arrival_s``, raw stamp
        ``stamp_s`` s) as that source's newest pose; the reason when it is rejected. ``checked``:
        the caller has already found :func:`~aprebot.robot.go2.gate.odometry_problem` None for
        this pose but for its ``t_s`` (the bridge's sport-mode handler, at ~500 Hz), so only the
        stamp is checked again."""
        if source in self.discontinuous:
            return "the source's frame jumped earlier in this run (not used again)"
        if checked:
            problem = None if math.isfinite(float(odom.t_s)) else "non-finite value"
        else:
            problem = odometry_problem(odom)
        if problem:
            return problem
        if not math.isfinite(stamp_s):
            return "non-finite stamp"
        q = np.asarray(odom.q, dtype=float)
        odom = replace(odom, p=np.asarray(odom.p, dtype=float), q=q / np.linalg.norm(q),
                       v=np.asarray(odom.v, dtype=float), omega_body=np.asarray(odom.omega_body, dtype=float))
        last = self._kept[source]
        if last is not None:
            if not stamp_s > last.stamp_s:
                return f"stamp {stamp_s:.6f} s not newer than the last accepted {last.stamp_s:.6f} s (out of order)"
            dt = stamp_s - last.stamp_s
            step = float(np.linalg.norm(odom.p - last.odom.p))
            turn = abs(wrap_angle(odom.yaw - last.odom.yaw))
            if not (step <= JUMP_SLACK_M + JUMP_SPEED_M_S * dt and turn <= 0.3 + JUMP_YAW_RATE_RAD_S * dt):
                self.discontinuous.add(source)
                _log.error("odometry_frame_jump", robot=self.name, source=source, step_m=round(step, 3),
                           turn_rad=round(turn, 3), dt_s=round(dt, 4),
                           action="source not used again this run" + (" (the robot stands)" if source == self.active
                                                                      else ""))
                return f"pose jumped {step:.2f} m / {turn:.2f} rad in {dt:.3f} s (a new frame)"
        self._kept[source] = _Kept(odom, float(arrival_s), float(stamp_s))
        return None

    # -- choosing ------------------------------------------------------------------------------

    def _fresh(self, source: str, now_s: float) -> bool:
        k = self._kept[source]
        return k is not None and source not in self.discontinuous and now_s - k.arrival_s <= self.stale_s

    def select(self, now_s: float, commanded_still: bool = True) -> dict | None:
        """Choose (auto, at the start) or switch (auto, the active source stale while the robot
        stands still) at ``now_s``; the event (``chosen`` or ``switched``) when one happened."""
        if self.mode != "auto":
            return None
        if self.active is None:
            pick = "lio" if self._fresh("lio", now_s) else (
                "sport" if now_s >= self.start_window_s and self._fresh("sport", now_s) else None)
            if pick is None:
                return None
            self.active = pick
            _log.info("odometry_source_chosen", robot=self.name, source=pick, t=round(now_s, 3),
                      reason="a fresh LIO pose" if pick == "lio" else
                      f"no fresh LIO pose within go2.odometry_start_window_s {self.start_window_s:g} s")
            return {"event": "chosen", "source": pick}
        other = "sport" if self.active == "lio" else "lio"
        if self._fresh(self.active, now_s) or not self._fresh(other, now_s):
            self._waiting_logged = False
            return None
        new = self._kept[other].odom
        still = (commanded_still and float(np.linalg.norm(new.v[:2])) <= STILL_SPEED_M_S
                 and abs(float(new.omega_body[2])) <= STILL_YAW_RATE_RAD_S)
        if not still:
            if not self._waiting_logged:
                self._waiting_logged = True
                _log.warning("odometry_switch_deferred", robot=self.name, stale=self.active, fresh=other,
                             reason="the robot is moving", action="stands until it is still, then switches")
            return None
        old = self.current()[0]  # the old source's last pose, in the run's frame
        dyaw = wrap_angle(old.yaw - new.yaw)
        t = old.p - _rz(dyaw) @ new.p
        previous = self.active
        self._anchor = (dyaw, t)
        self.active = other
        self.epoch += 1
        self._waiting_logged = False
        _log.warning("odometry_source_switched", robot=self.name, source_from=previous, source_to=other,
                     t=round(now_s, 3), epoch=self.epoch, offset_yaw_rad=round(dyaw, 4),
                     offset_xyz_m=[round(float(x), 3) for x in t],
                     note="the new source is mapped into the run's frame (fence and map stay valid)")
        return {"event": "switched", "source_from": previous, "source_to": other, "epoch": self.epoch,
                "offset_yaw_rad": dyaw, "offset_xyz_m": t}

    # -- output --------------------------------------------------------------------------------

    def current(self) -> tuple[Odometry, float] | None:
        """(the active source's newest pose in the run's frame, its arrival s), or None."""
        if self.active is None or self._kept[self.active] is None:
            return None
        k = self._kept[self.active]
        yaw, t = self._anchor
        if yaw == 0.0 and not t.any():
            return k.odom, k.arrival_s
        rz = _rz(yaw)
        o = k.odom
        q = _qmul(yaw_to_quat(yaw), o.q)
        return Odometry(o.t_s, rz @ o.p + t, q / np.linalg.norm(q), rz @ o.v, o.omega_body.copy()), k.arrival_s

    def last_stamp(self, source: str) -> float:
        """The raw stamp (s) of ``source``'s newest accepted pose (−inf before one)."""
        k = self._kept[source]
        return -math.inf if k is None else k.stamp_s

    def raw(self, source: str) -> Odometry | None:
        """``source``'s newest accepted pose in its own frame (None before one)."""
        k = self._kept[source]
        return None if k is None else k.odom

    @property
    def offset(self) -> tuple[float, np.ndarray]:
        """(yaw rad, translation (3,) m) mapping the active source into the run's frame."""
        return self._anchor[0], self._anchor[1].copy()
