"""The robot interface the mission loop drives: read sensor frames and state, send a command.

The MuJoCo world (``aprebot_sim.backend.SimRobot``) implements it, and a real Go2 bridge (Livox and
RealSense drivers, a LIO odometry node, the sport-mode velocity API) implements the same
methods. The controller never sees which one it runs on. Time is the robot's own clock
(:meth:`Robot.now_s`): simulated time in the simulator, the sensor clock on a robot.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from aprebot.core.frames import LidarFrame, Odometry, RGBDFrame, SensorRig, VelocityCommand

__all__ = ["Robot", "RobotHealth", "RobotError", "opengl_error", "TruthSample", "TruthSource"]


class RobotError(RuntimeError):
    """A robot backend cannot start or run (missing model data, no OpenGL, lost connection)."""


def opengl_error(backend: str, reason: str) -> RobotError:
    """The error for a simulator that cannot render: what failed and which packages to install."""
    return RobotError(
        f"MuJoCo could not open an OpenGL context with MUJOCO_GL={backend} ({reason}). "
        "For headless rendering install the system packages: on Debian/Ubuntu "
        "`apt install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1` and use MUJOCO_GL=egl, or "
        "`apt install libosmesa6` and use MUJOCO_GL=osmesa.")


@dataclass(frozen=True)
class RobotHealth:
    """Whether the robot is still able to act: ``fallen`` (base low or tilted), with a reason."""

    fallen: bool = False
    reason: str = ""


class Robot(abc.ABC):
    """One robot, driven at a fixed control period by :meth:`wait_tick`."""

    #: Control period of the mission loop, s (the walking policy runs at 50 Hz).
    control_period_s: float = 0.02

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


@dataclass(frozen=True)
class TruthSample:
    """Ground truth at one tick (simulator only): robot base ``robot_p`` (3,) m, ``robot_v`` (3,)
    m/s in W and ``robot_yaw`` rad; per obstacle the point of its core nearest the robot
    ``obstacle_closest`` (M, 3) m, its centre ``obstacle_p`` (M, 3) m and velocity
    ``obstacle_v`` (M, 3) m/s; ``contact`` (M,) whether it touched the robot since the last
    sample; ``fallen``; ``energy_increment_j`` Σ|τ·q̇|·dt since the last sample (J)."""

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


class TruthSource(Protocol):
    """What a simulator exposes to the metrics: fixed obstacle facts and a per-tick sample."""

    obstacle_ids: np.ndarray
    obstacle_radius_m: np.ndarray
    obstacle_dynamic: np.ndarray
    obstacle_kinds: tuple[str, ...]

    def truth(self) -> TruthSample: ...
