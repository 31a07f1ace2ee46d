"""What the LiDAR-only baselines share: the raw MID-360 frame, cleaned the same way for all.

:class:`LidarBaseline` is both the perception source and the controller of a baseline (the
mission loop calls ``update`` then ``step`` each tick). ``update`` keeps the points of the last
``lidar_tracking.accumulate_s`` of LiDAR frames (0.1 s: at 20 Hz one MID-360 frame covers only
part of its elevation sweep, so two make the 10 Hz frame the baselines' papers used), each
registered to the world with the odometry pose at its stamp (no deskew: none of the three
baselines' papers deskews), with the same sanity checks every mode makes (non-finite
points dropped, the sensor's range limits, the robot's own self box, the ground: points within
``lidar_tracking.ground_cut_m`` of the floor under the odometry's base height). What the
baseline does with them is its own (:meth:`LidarBaseline.decide`).

Bad input never stops the loop: an empty, stale (older than ``lidar_tracking.max_frame_age_s``)
or malformed frame is counted and logged once per kind, and the baseline decides on the last
good cloud (a baseline with a tracker coasts). Decisions are labelled with the tree's behaviour
names so the metrics read them alike: ``scan`` while idle, ``retreat`` while evading (the
first such tick is the trigger t_trig of TNL).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame, SensorRig
from aprebot.core.log import get_logger
from aprebot.core.messages import Decision, Perception, TrackSet
from aprebot.perception.base import BadFrames, PerceptionSource, odometry_to_state
from aprebot.perception.lidar.frontend import filter_points, finite_in_range

__all__ = ["LidarBaseline", "Cloud", "Action"]


@dataclass(frozen=True)
class Cloud:
    """The cleaned points of the newest frames: ``points_w`` (N, 3) m in W, ``points_b`` (N, 3) m
    in the body frame at the newest frame's stamp ``t_s`` (s), and the robot's pose then
    (``odometry``)."""

    t_s: float
    points_w: np.ndarray
    points_b: np.ndarray
    odometry: Odometry

    @staticmethod
    def empty(t_s: float, odometry: Odometry) -> "Cloud":
        z = np.zeros((0, 3))
        return Cloud(t_s, z, z, odometry)


@dataclass(frozen=True)
class Action:
    """A baseline's output for one tick: ``v_body`` (2,) m/s (body x forward, y left),
    ``yaw_rate`` rad/s, ``evading`` (the tick counts as a reaction), and, when it evades one
    obstacle it tracks, that track's ``target_id`` and a ``threat`` in [0, 1] for the log."""

    v_body: np.ndarray
    yaw_rate: float = 0.0
    evading: bool = False
    target_id: int | None = None
    threat: float = 0.0

    @staticmethod
    def idle() -> "Action":
        return Action(np.zeros(2))


class LidarBaseline(PerceptionSource, abc.ABC):
    """Base of a LiDAR-only baseline. Subclasses set ``name`` and implement :meth:`decide`
    (and, if they track, :meth:`tracks`). ``max_speed_m_s`` clips the planar command."""

    needs_lidar = True
    needs_camera = False

    def __init__(self, config, rig: SensorRig, *, max_speed_m_s: float):
        self.config = config
        self.rig = rig
        self.max_speed_m_s = float(max_speed_m_s)
        lt = config.lidar_tracking
        self._lidar, self._lt = config.lidar, lt  # the range limits; the self box, ground cut and ROI
        self._base_height_m = float(lt.base_height_m)
        self._max_age_s = float(lt.max_frame_age_s)
        self._log = get_logger(f"aprebot.methods.{self.name}")
        self._bad = BadFrames(self._log, "lidar_frame_skipped", f"{self.name} decides on its last good cloud",
                              info_kinds=("empty",))
        self._last_stamp = -np.inf
        self._accumulate_s = float(lt.accumulate_s)
        self._recent: list[tuple[float, np.ndarray]] = []  # (stamp s, cleaned points in W)
        self.cloud: Cloud | None = None
        self.new_cloud = False
        self.frames_used = 0

    # -- perception ---------------------------------------------------------------------------

    def _problem(self, t_s: float, lidar: LidarFrame) -> str:
        n = len(lidar)
        if not np.isfinite(lidar.t_s):
            return "stamp not finite"
        if lidar.t_s <= self._last_stamp:
            return f"out of order: stamp {lidar.t_s:.3f} s after {self._last_stamp:.3f} s"
        if t_s - lidar.t_s > self._max_age_s:
            return f"stale: {t_s - lidar.t_s:.3f} s old (limit {self._max_age_s} s)"
        if lidar.points.ndim != 2 or lidar.points.shape[1:] != (3,):
            return f"malformed: points of shape {lidar.points.shape}"
        if n == 0:
            return "empty frame"
        return ""

    def clean(self, lidar: LidarFrame, odometry: Odometry) -> Cloud:
        """The frame's points, finite and in range, registered with ``odometry``'s pose, without
        the ground and the robot's own body (see the module's doc)."""
        pts = np.asarray(lidar.points, dtype=np.float64)
        _, ok = finite_in_range(pts, self._lidar)
        world_from_body = odometry.world_from_body
        world_from_lidar = world_from_body.compose(self.rig.body_from_lidar)
        pw = world_from_lidar.apply(pts[ok])
        ground = float(odometry.p[2]) - self._base_height_m
        keep = filter_points(pw, np.asarray(odometry.p, dtype=float), world_from_body, ground, self._lt)
        pw = pw[keep]
        pb = world_from_body.inverse().apply(pw) if len(pw) else np.zeros((0, 3))
        return Cloud(float(lidar.t_s), pw, pb, odometry)

    def _accumulate(self, newest: Cloud) -> Cloud:
        """``newest`` joined by the frames of the last ``accumulate_s`` before it (W points; the
        body-frame points from the newest pose)."""
        self._recent = [(t, p) for t, p in self._recent if t > newest.t_s - self._accumulate_s + 1e-6]
        self._recent.append((newest.t_s, newest.points_w))
        if len(self._recent) == 1:
            return newest
        pw = np.concatenate([p for _, p in self._recent])
        pb = newest.odometry.world_from_body.inverse().apply(pw) if len(pw) else np.zeros((0, 3))
        return Cloud(newest.t_s, pw, pb, newest.odometry)

    def update(self, t_s: float, odometry: Odometry, lidar: LidarFrame | None,
               rgbd: RGBDFrame | None) -> Perception:
        self.new_cloud = False
        if lidar is not None:
            problem = self._problem(t_s, lidar)
            if problem:
                self._bad.note(problem, t_s)
            else:
                self._last_stamp = float(lidar.t_s)
                self.cloud = self._accumulate(self.clean(lidar, odometry))
                self.new_cloud = True
                self.frames_used += 1
        return Perception(t_s, odometry_to_state(odometry), self.tracks(t_s), TrackSet.empty())

    def tracks(self, t_s: float) -> TrackSet:
        """The obstacle tracks at ``t_s`` (W), for the log; none for a baseline without a tracker."""
        return TrackSet.empty()

    def stats(self) -> dict:
        return {"lidar_frames_used": self.frames_used, "lidar_frames_skipped": self._bad.count}

    # -- control ------------------------------------------------------------------------------

    @abc.abstractmethod
    def decide(self, frame: Perception) -> Action:
        """This tick's action, from the perception frame (robot state) and :attr:`cloud`."""

    def step(self, frame: Perception) -> Decision:
        """The controller side (the mission loop's ``controller.step``)."""
        if not (np.all(np.isfinite(frame.robot.p)) and np.isfinite(frame.robot.yaw)):
            return Decision.hold_still(frame.t)
        a = self.decide(frame)
        v = np.asarray(a.v_body, dtype=float)
        if not np.all(np.isfinite(v)) or not np.isfinite(a.yaw_rate):
            self._log.error("non_finite_command", t=round(frame.t, 4), v=v.tolist(), yaw_rate=a.yaw_rate)
            return Decision.hold_still(frame.t)
        speed = float(np.hypot(v[0], v[1]))
        if speed > self.max_speed_m_s:
            v = v * (self.max_speed_m_s / speed)
        behaviour = "retreat" if a.evading else "scan"
        return Decision(frame.t, behaviour, a.target_id, a.threat, a.threat, 1.0 if a.evading else 0.0,
                        float(a.yaw_rate), v)
