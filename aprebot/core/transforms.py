"""Rigid transforms, quaternions and angles (W world z-up; B body x forward, y left, z up;
C camera optical x right, y down, z forward). Quaternions are (w, x, y, z); angles in rad,
counter-clockwise positive."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Transform", "quat_to_matrix", "yaw_of_quat", "yaw_to_quat", "wrap_angle", "world_to_body",
           "R_BODY_FROM_OPTICAL"]

#: Rotation taking camera optical axes (x right, y down, z forward) into body axes (x fwd, y left, z up).
R_BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``q`` = (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def yaw_to_quat(yaw_rad: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw_rad`` about world z."""
    return np.array([math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)])


def wrap_angle(a: float) -> float:
    """Map an angle (rad) to (−π, π]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def yaw_of_quat(q) -> float:
    """Yaw (rad, about world z) of a quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass(frozen=True)
class Transform:
    """A rigid transform ``parent ← child``: x_parent = R @ x_child + t (m)."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 3) points (or one (3,) point) from the child frame into the parent frame."""
        return np.asarray(points) @ self.R.T + self.t

    def inverse(self) -> "Transform":
        return Transform(self.R.T, -self.R.T @ self.t)

    def compose(self, other: "Transform") -> "Transform":
        """``self ∘ other``: parent ← child ← grandchild."""
        return Transform(self.R @ other.R, self.R @ other.t + self.t)

    @staticmethod
    def from_pose(p, q) -> "Transform":
        """World ← body from position ``p`` (m) and quaternion ``q`` (w, x, y, z)."""
        return Transform(quat_to_matrix(q), np.asarray(p, dtype=float))

    @staticmethod
    def mount(x_m: float, y_m: float, z_m: float, pitch_rad: float = 0.0, yaw_rad: float = 0.0,
              optical: bool = False) -> "Transform":
        """Body ← sensor for a sensor at (x, y, z) m in the body frame, pitched down by
        ``pitch_rad`` (positive looks down) and yawed by ``yaw_rad``; ``optical`` for cameras."""
        cp, sp, cy, sy = math.cos(pitch_rad), math.sin(pitch_rad), math.cos(yaw_rad), math.sin(yaw_rad)
        Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])  # +pitch tilts x down
        Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        R = Rz @ Ry
        if optical:
            R = R @ R_BODY_FROM_OPTICAL
        return Transform(R, np.array([x_m, y_m, z_m], dtype=float))


def world_to_body(v_xy_world, yaw: float) -> np.ndarray:
    """Rotate a planar world-frame vector into the body frame of a robot at ``yaw`` (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    x, y = float(v_xy_world[0]), float(v_xy_world[1])
    return np.array([c * x + s * y, -s * x + c * y])
