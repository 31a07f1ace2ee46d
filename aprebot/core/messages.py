"""Plain data passed between perception, the decision tree and the robot.

All positions and velocities are in the world frame W (z up, m and m/s) unless a name says
``body``. Yaw is in rad, counter-clockwise positive. These are what a simulator or a real
Go2 driver fills; nothing here depends on either.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from aprebot.core.skills import SkillCommand

__all__ = ["RobotState", "TrackSet", "Perception", "ThreatTable", "Target", "Decision", "BEHAVIOURS", "DIRECTIONS",
           ]

#: The five behaviours, in the priority used to name the dominant one of a tick (last wins):
#: the reflex once it is triggered; else turning toward a target the camera cannot see yet
#: (a retreat may run meanwhile on the LiDAR's estimate); else retreat; else camera tracking.
BEHAVIOURS = ("scan", "track", "retreat", "reorient", "reflex")

#: Approach directions of an obstacle relative to the robot's start heading, in report order.
DIRECTIONS = ("front", "left", "right", "rear")


@dataclass(frozen=True)
class RobotState:
    """Robot base state: position ``p`` (3,) m and velocity ``v`` (3,) m/s in W, yaw in rad."""

    p: np.ndarray
    v: np.ndarray
    yaw: float

    @staticmethod
    def at_rest(x: float = 0.0, y: float = 0.0, yaw: float = 0.0, z: float = 0.3) -> "RobotState":
        return RobotState(np.array([x, y, z]), np.zeros(3), float(yaw))


@dataclass(frozen=True)
class TrackSet:
    """Obstacle tracks as arrays: ``ids`` (n,), ``p`` (n, 3) m, ``v`` (n, 3) m/s in W, ``r`` (n,) m.

    ``labels`` holds an optional class name per track ('' when unknown). ``p_now``, ``v_now``
    (n, 3), when set, are the states as perceived at this tick where ``p``, ``v`` were predicted
    forward (:class:`aprebot.perception.predict.source.PredictingSource`); None: ``p``, ``v`` are
    the perceived states.
    """

    ids: np.ndarray
    p: np.ndarray
    v: np.ndarray
    r: np.ndarray
    labels: tuple[str, ...] = ()
    p_now: np.ndarray | None = None
    v_now: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @staticmethod
    def empty() -> "TrackSet":
        return TrackSet(np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))

    @staticmethod
    def from_arrays(ids, p, v, r, labels=()) -> "TrackSet":
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        n = ids.shape[0]
        return TrackSet(
            ids,
            np.asarray(p, dtype=float).reshape(n, 3),
            np.asarray(v, dtype=float).reshape(n, 3),
            np.asarray(r, dtype=float).reshape(n),
            tuple(labels) if labels else ("",) * n,
        )

    @cached_property
    def _rows(self) -> dict[int, int]:
        """{track id: row}, built once per (immutable) TrackSet."""
        return {i: k for k, i in enumerate(self.ids.tolist())}

    def index_of(self, track_id: int | None) -> int | None:
        """Row of ``track_id``, or None when absent."""
        return None if track_id is None else self._rows.get(track_id)

    def select(self, mask: np.ndarray) -> "TrackSet":
        """The tracks where ``mask`` is true."""
        labels = tuple(lb for lb, keep in zip(self.labels, mask) if keep) if self.labels else ()
        now = (None, None) if self.p_now is None else (self.p_now[mask], self.v_now[mask])
        return TrackSet(self.ids[mask], self.p[mask], self.v[mask], self.r[mask], labels, *now)


@dataclass(frozen=True)
class Perception:
    """Everything the decision layer sees at one tick (time ``t`` in s).

    ``static_xy`` (m, 2) m in W: centres of the cells the LiDAR's static map holds as background
    (walls, furniture) near the robot — the occupancy picture an escape direction must keep clear
    of; empty when the source has none. ``skill_active``: an evasive skill owns the robot's legs
    at this tick (the robot's :meth:`~aprebot.robot.interface.Robot.skill_state`, put in by the
    mission loop; False from a source that does not know). ``skills_available``: the robot plays
    skills at all (put in by the mission loop from ``Robot.supports_skills``).
    """

    t: float
    robot: RobotState
    lidar: TrackSet = field(default_factory=TrackSet.empty)
    camera: TrackSet = field(default_factory=TrackSet.empty)
    static_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    skill_active: bool = False
    #: The robot can play evasive skills (``Robot.supports_skills``: the simulator, a Go2 in
    #: low-level mode); False on a velocity-only robot, where a reflex must not count on one.
    skills_available: bool = True


@dataclass(frozen=True)
class ThreatTable:
    """Threat (Eq. 1) and TTC (s) of every LiDAR and camera track, row-aligned with the TrackSets.

    A camera track carries the id of the LiDAR track it refines; one whose id is in no LiDAR
    track is camera-only (:attr:`camera_only`) and is ranked by its T^C."""

    lidar: TrackSet
    lidar_threat: np.ndarray
    lidar_ttc_s: np.ndarray
    camera: TrackSet
    camera_threat: np.ndarray
    camera_ttc_s: np.ndarray

    @property
    def lidar_ids(self) -> np.ndarray:
        return self.lidar.ids

    @property
    def camera_ids(self) -> np.ndarray:
        return self.camera.ids

    @cached_property
    def camera_only(self) -> np.ndarray:
        """(n_camera,) bool: the camera tracks whose id is in no LiDAR track (camera-only tracks:
        objects the LiDAR misses; their threat is T^C)."""
        if not len(self.camera):
            return np.zeros(0, dtype=bool)
        if not len(self.lidar):
            return np.ones(len(self.camera), dtype=bool)
        rows = self.lidar._rows  # {id: row}: a dict lookup per camera track beats np.isin at these sizes
        return np.array([i not in rows for i in self.camera.ids.tolist()], dtype=bool)

    @cached_property
    def lidar_max(self) -> float:
        """T^L_max: the highest LiDAR threat (0 with no tracks)."""
        return float(self.lidar_threat.max()) if self.lidar_threat.size else 0.0

    def lidar_threat_of(self, track_id: int | None) -> float | None:
        return _value(self.lidar, self.lidar_threat, track_id)

    def camera_threat_of(self, track_id: int | None) -> float | None:
        return _value(self.camera, self.camera_threat, track_id)

    def threat_of(self, track_id: int | None) -> float:
        """T^L of the track, else its T^C, else 0."""
        t = self.lidar_threat_of(track_id)
        if t is None:
            t = self.camera_threat_of(track_id)
        return 0.0 if t is None else t

    def ttc_of(self, track_id: int | None) -> float | None:
        """TTC (s) of the track from the LiDAR, else from the camera, else None."""
        t = _value(self.lidar, self.lidar_ttc_s, track_id)
        return _value(self.camera, self.camera_ttc_s, track_id) if t is None else t

    def alive(self, track_id: int | None) -> bool:
        """Whether the LiDAR or the camera still reports the track."""
        return self.lidar.index_of(track_id) is not None or self.camera.index_of(track_id) is not None


def _value(tracks: TrackSet, values: np.ndarray, track_id: int | None) -> float | None:
    row = tracks.index_of(track_id)
    return None if row is None else float(values[row])


@dataclass(frozen=True)
class Target:
    """The engaged target: fused state (camera's while it has the target, else LiDAR's).

    ``threat`` is the fused T (T^C while ``in_camera``, else T^L; a camera-only target — an id in
    no LiDAR track — is always ``in_camera``, with ``threat_lidar`` 0); ``bearing_rad`` is the world
    bearing φ of the target seen from the robot; ``ttc_s`` its time to contact.
    """

    id: int
    p: np.ndarray
    v: np.ndarray
    r: float
    label: str
    in_camera: bool
    threat: float
    threat_lidar: float
    threat_camera: float
    ttc_s: float
    bearing_rad: float
    distance_m: float
    #: The state as perceived at this tick (W, m, m/s) where ``p``, ``v`` are predicted forward
    #: (``prediction.latency_s``); None: ``p``, ``v`` are the perceived state.
    p_now: np.ndarray | None = None
    v_now: np.ndarray | None = None


@dataclass(frozen=True)
class Decision:
    """What the controller decided at one tick.

    ``yaw_rate`` rad/s (+ CCW) and ``v_cmd`` (vx, vy) m/s in the body frame go to the
    locomotion stack, with ``skill``, the evasive skill to start this tick (body frame) or None.
    ``threat_lidar`` is T^L_max, ``threat`` the fused T of the target.
    """

    t: float
    behaviour: str
    target_id: int | None
    threat_lidar: float
    threat: float
    beta: float
    yaw_rate: float
    v_cmd: np.ndarray
    skill: SkillCommand | None = None
    #: The planning reflex's view this tick (mode, choice, candidates' clearances m), or None.
    reflex_plan: dict | None = None

    @classmethod
    def hold_still(cls, t: float) -> "Decision":
        """The decision to hold still at time ``t`` s: scanning, no target, zero command (what the
        controller and the mission loop send when they cannot decide: no valid robot state,
        stale odometry, a perception failure)."""
        return cls(t, "scan", None, 0.0, 0.0, 0.0, 0.0, np.zeros(2))

    def to_json(self, digits: int = 6) -> dict:
        """The decision as JSON; ``"skill": {"name", "direction", "intensity"}`` only when it asks
        for one."""
        out = {
            "t": round(float(self.t), digits),
            "behaviour": self.behaviour,
            "target_id": None if self.target_id is None else int(self.target_id),
            "threat_lidar": round(float(self.threat_lidar), digits),
            "threat": round(float(self.threat), digits),
            "beta": round(float(self.beta), digits),
            "yaw_rate": round(float(self.yaw_rate), digits),
            "v_cmd": [round(float(x), digits) for x in self.v_cmd],
        }
        if self.skill is not None:
            s = self.skill
            out["skill"] = {"name": s.name, "direction": round(float(s.direction), digits),
                            "intensity": round(float(s.intensity), digits)}
        if self.reflex_plan:
            out["reflex_plan"] = self.reflex_plan
        return out
