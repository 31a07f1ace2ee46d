"""The robot interface the mission loop drives: read sensor frames and state, send a command.

The MuJoCo world (``aprebot_sim.backend.SimRobot``) implements it, and a real Go2 bridge (Livox and
RealSense drivers, a LIO odometry node, the sport-mode velocity API) implements the same
methods. The controller never sees which one it runs on. Time is the robot's own clock
(:meth:`Robot.now_s`): simulated time in the simulator, the sensor clock on a robot.

A command may carry an evasive skill (:class:`aprebot.core.frames.VelocityCommand` ``skill``):
a backend with ``supports_skills`` runs it on the joints and reports it in
:meth:`Robot.skill_state`; any other backend drops it (logged once) and sends the velocity.
"""

from __future__ import annotations

import abc
import functools
import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame, SensorRig, VelocityCommand
from aprebot.core.physics import CONTROL_PERIOD_S

__all__ = ["Robot", "RobotHealth", "RobotError", "SkillState", "NO_SKILL", "opengl_error", "CommandWatchdog",
           "TruthSample", "TruthSource"]


class RobotError(RuntimeError):
    """A robot backend cannot start or run (missing model data, no OpenGL, lost connection)."""


def opengl_error(backend: str, reason: str) -> RobotError:
    """The error for a simulator that cannot render: what failed and which packages to install."""
    return RobotError(
        f"MuJoCo could not open an OpenGL context with MUJOCO_GL={backend} ({reason}). "
        "For headless rendering install the system packages: on Debian/Ubuntu "
        "`apt install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1` and use MUJOCO_GL=egl, or "
        "`apt install libosmesa6` and use MUJOCO_GL=osmesa.")


class CommandWatchdog:
    """Stop a robot that hears nothing: no new command for ``timeout_s`` (the robot's clock, s).

    A backend calls :meth:`feed` in :meth:`Robot.send` and :meth:`expired` before it moves the
    robot on (:meth:`Robot.wait_tick`, or its own control thread on a real Go2); while it is
    expired the backend commands zero twist. It arms at the first command (a robot never sent
    one stands still anyway), and logs each trip once. ``trips`` counts them.
    """

    def __init__(self, timeout_s: float, *, name: str = "robot"):
        if not (timeout_s > 0.0 and math.isfinite(timeout_s)):
            raise ValueError(f"robot.command_timeout_s must be a positive number of seconds, got {timeout_s!r}")
        self.timeout_s = float(timeout_s)
        self.name = name
        self.last_s: float | None = None
        self.trips = 0
        self._tripped = False

    def feed(self, now_s: float) -> None:
        """A new command arrived at ``now_s``."""
        self.last_s = float(now_s)
        self._tripped = False

    def expired(self, now_s: float) -> bool:
        """Whether the last command is more than ``timeout_s`` old at ``now_s`` (False before the first)."""
        if self.last_s is None or now_s - self.last_s <= self.timeout_s + 1e-9:
            return False
        if not self._tripped:
            self._tripped = True
            self.trips += 1
            get_logger("aprebot.robot").warning(
                "command_watchdog", backend=self.name, t=round(float(now_s), 4),
                last_command_s=round(self.last_s, 4), timeout_s=self.timeout_s, action="stopping (zero twist)")
        return True


@dataclass(frozen=True)
class RobotHealth:
    """Whether the robot is still able to act: ``fallen`` (base low or tilted), with a reason."""

    fallen: bool = False
    reason: str = ""


@dataclass(frozen=True)
class SkillState:
    """Whether an evasive skill owns the robot's legs now (``active``), which (``name``, '' when
    none) and for how much longer (``remaining_s``, s; 0 when none)."""

    active: bool = False
    name: str = ""
    remaining_s: float = 0.0


#: The state of a robot running no skill.
NO_SKILL = SkillState()


class Robot(abc.ABC):
    """One robot, driven at a fixed control period by :meth:`wait_tick`.

    A backend must stop the robot (zero twist) when no command has come for
    ``robot.command_timeout_s``: a :class:`CommandWatchdog` fed by :meth:`send` does it.

    Skills. A backend that runs evasive skills (``supports_skills = True``: the simulator; a real
    Go2 whose low level runs this project's own walking policy, so a skill needs no switch out of
    a vendor mode) starts the skill a command carries, unless one is running (the running skill
    is never cut: it owns the legs until it completes, then hands back to the walking policy on
    the latest velocity), and reports it in :meth:`skill_state`. The default is a velocity-only
    backend (``supports_skills = False``, e.g. Unitree's sport-mode velocity API, the fallback
    for velocity-only operation): the skill of a command sent to it is dropped before its
    :meth:`send` sees the command (logged once per robot, counted in ``skills_ignored``), the
    velocity is sent as usual, and :meth:`skill_state` is always inactive.
    """

    #: Control period of the mission loop, s (the walking policy runs at 50 Hz).
    control_period_s: float = CONTROL_PERIOD_S
    #: Whether the backend runs the skills commands carry (else they are dropped, velocity sent).
    supports_skills: bool = False
    #: Skills dropped because this backend has none (velocity-only backends).
    skills_ignored: int = 0

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        send = cls.__dict__.get("send")
        if send is not None and not getattr(send, "_drops_skills", False) \
                and not getattr(send, "__isabstractmethod__", False):
            cls.send = _dropping_skills(send)

    @property
    @abc.abstractmethod
    def rig(self) -> SensorRig:
        """Sensor mounting and camera intrinsics."""

    @abc.abstractmethod
    def now_s(self) -> float:
        """The robot clock, s."""

    @abc.abstractmethod
    def odometry(self) -> Odometry:
        """The latest base pose and twist estimate (noisy, as a LIO node would give)."""

    @abc.abstractmethod
    def lidar(self) -> LidarFrame | None:
        """The newest complete LiDAR frame not returned before, else None."""

    @abc.abstractmethod
    def rgbd(self) -> RGBDFrame | None:
        """The newest RGB-D frame not returned before, else None."""

    @abc.abstractmethod
    def send(self, command: VelocityCommand) -> None:
        """Set the velocity command the locomotion stack tracks until the next one."""

    @abc.abstractmethod
    def wait_tick(self) -> None:
        """Advance to the next control tick (the simulator steps physics; a robot sleeps)."""

    def skill_state(self) -> SkillState:
        """The skill that owns the legs now; a backend with skills overrides this (velocity-only:
        never any)."""
        return NO_SKILL

    def health(self) -> RobotHealth:
        """Whether the robot is upright; backends that can tell override this."""
        return RobotHealth()

    def close(self) -> None:
        """Release the backend (renderers, connections)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _dropping_skills(send):
    """``send`` of a backend class, behind the velocity-only default: while the robot does not
    ``supports_skills``, a command's skill is dropped (logged once per robot) and the rest sent."""

    @functools.wraps(send)
    def guarded(self, command, *args, **kwargs):
        if getattr(command, "skill", None) is not None and not self.supports_skills:
            if not self.skills_ignored:
                get_logger("aprebot.robot").warning(
                    "skill_ignored", backend=type(self).__name__, skill=command.skill.name,
                    reason="this robot runs velocity commands only (supports_skills is False)",
                    action="velocity sent, skill dropped (logged once)")
            self.skills_ignored += 1
            command = replace(command, skill=None)
        return send(self, command, *args, **kwargs)

    guarded._drops_skills = True
    return guarded


@dataclass(frozen=True)
class TruthSample:
    """Ground truth at one tick (simulator only): robot base ``robot_p`` (3,) m, ``robot_v`` (3,)
    m/s in W and ``robot_yaw`` rad; per obstacle the point of its core nearest the robot
    ``obstacle_closest`` (M, 3) m, its centre ``obstacle_p`` (M, 3) m and velocity
    ``obstacle_v`` (M, 3) m/s; ``contact`` (M,) whether it touched the robot since the last
    sample; ``fallen``; ``energy_increment_j`` Σ|τ·q̇|·dt since the last sample (J).
    Optional (None when the source does not measure them): ``robot_quat`` (4,) the base
    orientation (w, x, y, z), body → W; ``body_clearance_m`` (M,) m per obstacle, the smallest
    distance from its surface to the robot's real-size body (0 when touching; the simulator
    measures up to 2 m, farther reads 2 m)."""

    t_s: float
    robot_p: np.ndarray
    robot_v: np.ndarray
    robot_yaw: float
    obstacle_closest: np.ndarray
    obstacle_p: np.ndarray
    obstacle_v: np.ndarray
    contact: np.ndarray
    fallen: bool
    energy_increment_j: float
    robot_quat: np.ndarray | None = None
    body_clearance_m: np.ndarray | None = None


class TruthSource(Protocol):
    """What a simulator exposes to the metrics: fixed obstacle facts and a per-tick sample."""

    obstacle_ids: np.ndarray
    obstacle_radius_m: np.ndarray
    obstacle_dynamic: np.ndarray
    obstacle_kinds: tuple[str, ...]

    def truth(self) -> TruthSample: ...
