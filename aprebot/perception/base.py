"""The perception-source interface and the registry of modes (``--perception``); the modes
themselves register in :mod:`aprebot.perception.modes`."""

from __future__ import annotations

import abc
from typing import Callable

import numpy as np

from aprebot.core.messages import Perception, RobotState
from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame, SensorRig

__all__ = ["CameraBox", "PerceptionSource", "BadFrames", "MODES", "register_mode", "odometry_to_state", "PerceptionModeError"]


class PerceptionModeError(ValueError):
    """An unknown perception mode, or one this backend cannot provide."""


def odometry_to_state(odom: Odometry) -> RobotState:
    """The decision layer's robot state (W position, velocity, yaw) from an odometry message."""
    return RobotState(np.asarray(odom.p, dtype=float), np.asarray(odom.v, dtype=float), odom.yaw)


class CameraBox:
    """One tracked camera box of an RGB-D frame: ByteTrack ``track_id``, ``xyxy`` (4,) px, the
    detector's ``label`` and ``score``, and its depth mask's pixel columns ``u`` and rows ``v``
    (None when segmentation found none)."""

    __slots__ = ("track_id", "xyxy", "label", "score", "u", "v")

    def __init__(self, track_id: int, xyxy, label: str, score: float, u=None, v=None):
        self.track_id, self.xyxy, self.label, self.score, self.u, self.v = \
            int(track_id), np.asarray(xyxy, dtype=float), str(label), float(score), u, v


class PerceptionSource(abc.ABC):
    """Turns the frames of one control tick into the tracks the tree reads."""

    #: Name of the mode, as given to ``--perception``.
    name: str = ""
    #: Whether the source is an oracle reading ground truth (only for comparisons and tests).
    oracle: bool = False
    #: Which sensors the source needs, so a backend can skip rendering what nobody reads.
    needs_lidar: bool = False
    needs_camera: bool = False

    @abc.abstractmethod
    def update(self, t_s: float, odometry: Odometry, lidar: LidarFrame | None,
               rgbd: RGBDFrame | None) -> Perception:
        """Tracks at time ``t_s`` (s) from this tick's odometry and any new sensor frames."""

    def stats(self) -> dict:
        """Counters for the run log (frames used, dropped, ...)."""
        return {}

    def inspect(self) -> dict:
        """What the last :meth:`update` saw inside, for a recording or a live view (never for the
        controller): ``"clusters"`` (:class:`~aprebot.perception.lidar.frontend.Clusters`, W) when
        it processed a LiDAR frame, ``"camera"`` (a list of :class:`CameraBox`) when it processed
        an RGB-D frame; a key is absent when there is nothing new. References, not copies: read
        them before the next update."""
        return {}


class BadFrames:
    """Frames a mode could not use: each is counted, and the first of each kind (the problem's
    first word: 'stale', 'empty', ...) is logged as ``event`` with its reason, at info level for
    the kinds in ``info_kinds`` (normal in operation) and warning level for the rest."""

    def __init__(self, logger, event: str, note: str, info_kinds: tuple[str, ...] = ()):
        self._log, self._event, self._note, self._info = logger, event, note, set(info_kinds)
        self._seen: set[str] = set()
        self.count = 0

    def note(self, problem: str, t_s: float) -> None:
        self.count += 1
        kind = problem.split(":")[0].split(" ")[0]
        if kind not in self._seen:
            self._seen.add(kind)
            log = self._log.info if kind in self._info else self._log.warning
            log(self._event, t=round(t_s, 4), reason=problem,
                note=f"{self._note}; later frames of this kind are counted, not logged")


#: name -> (factory(config, rig, oracle) -> PerceptionSource, one-line description, whether it is
#: an oracle: only an oracle's factory is handed the backend's ground truth, the others get None).
MODES: dict[str, tuple[Callable, str, bool]] = {}


def register_mode(name: str, description: str, *, oracle: bool = False):
    """Register ``factory(config, rig, oracle)`` as mode ``name``; ``oracle=True`` for a mode
    that reads ground truth (it is then the only kind that receives it)."""
    def deco(factory):
        MODES[name] = (factory, description, bool(oracle))
        return factory
    return deco
