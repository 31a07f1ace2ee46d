"""Sensor frames as a robot driver delivers them: MID-360 point clouds, RGB-D images, odometry.

These are what the simulator fills and what a real Go2 bridge (Livox ROS 2 driver, RealSense
aligned depth, a LIO odometry node) will fill: plain numpy arrays with their frame and units.
Frames: W world (z up); B body (x forward, y left, z up, origin at the base); L LiDAR (same
axes as B, origin at the sensor); C camera optical frame (x right, y down, z forward, OpenCV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aprebot.core.skills import SkillCommand
from aprebot.core.transforms import Transform, yaw_of_quat

__all__ = [
    "CameraIntrinsics",
    "LidarFrame",
    "RGBDFrame",
    "Odometry",
    "VelocityCommand",
    "SensorRig",
    "rig_from_config",
]

@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (px) of an image ``width`` × ``height``; no distortion (aligned depth)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @staticmethod
    def from_hfov(width: int, height: int, hfov_rad: float) -> "CameraIntrinsics":
        """Square pixels, principal point at the centre, horizontal field of view ``hfov_rad``."""
        f = (width / 2.0) / math.tan(hfov_rad / 2.0)
        return CameraIntrinsics(int(width), int(height), f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan((self.height / 2.0) / self.fy)

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan((self.width / 2.0) / self.fx)

    def project(self, points_c: np.ndarray) -> np.ndarray:
        """(N, 3) points in the optical frame → (N, 2) pixel (u, v); NaN behind the camera."""
        p = np.atleast_2d(np.asarray(points_c, dtype=float))
        z = p[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)
        uv[z <= 0] = np.nan
        return uv

    def backproject(self, u, v, depth_m) -> np.ndarray:
        """Pixels (u, v) with planar depth z (m) → (N, 3) points in the optical frame."""
        u, v, z = (np.asarray(a, dtype=float).reshape(-1) for a in (u, v, depth_m))
        return np.stack([(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z], axis=1)


@dataclass(frozen=True)
class LidarFrame:
    """One MID-360 frame: ``points`` (N, 3) float32 m in the LiDAR frame L at the instant each
    was measured, ``t_offset_s`` (N,) float32 s after the frame stamp ``t_s`` (for deskew),
    ``intensity`` (N,) float32 (reflectivity 0–255)."""

    t_s: float
    points: np.ndarray
    t_offset_s: np.ndarray
    intensity: np.ndarray
    frame_id: str = "lidar"

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @staticmethod
    def empty(t_s: float) -> "LidarFrame":
        z = np.zeros(0, dtype=np.float32)
        return LidarFrame(float(t_s), np.zeros((0, 3), dtype=np.float32), z, z)


@dataclass(frozen=True)
class RGBDFrame:
    """One aligned RGB-D frame at ``t_s``: ``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W) float32
    planar z-depth in m with 0 where the sensor has no depth (a hole), ``intrinsics`` of both."""

    t_s: float
    rgb: np.ndarray
    depth_m: np.ndarray
    intrinsics: CameraIntrinsics
    frame_id: str = "camera"


@dataclass(frozen=True)
class Odometry:
    """Base pose and twist at ``t_s``: ``p`` (3,) m and ``v`` (3,) m/s in W, ``q`` (w, x, y, z)
    world ← body, ``omega_body`` (3,) rad/s in the body frame."""

    t_s: float
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    omega_body: np.ndarray

    @property
    def yaw(self) -> float:
        return yaw_of_quat(self.q)

    @property
    def world_from_body(self) -> Transform:
        return Transform.from_pose(self.p, self.q)


@dataclass(frozen=True)
class VelocityCommand:
    """What goes to the locomotion stack: ``vx``, ``vy`` m/s in the body frame B, ``yaw_rate``
    rad/s (counter-clockwise), tracked by the walking policy until the next command; and
    ``skill``, an evasive skill to start now (:class:`aprebot.core.skills.SkillCommand`, body
    frame: a hop's ``direction`` +1 is +y, left), or None. A started skill owns the legs for its
    own duration (:attr:`aprebot.core.skills.SkillPlan.duration_s`, s), whatever later commands
    say, then hands back to the walking policy on the latest (vx, vy, yaw_rate); a robot without
    skills (:attr:`aprebot.robot.interface.Robot.supports_skills`) ignores it."""

    vx: float = 0.0
    vy: float = 0.0
    yaw_rate: float = 0.0
    skill: SkillCommand | None = None

    def as_array(self) -> np.ndarray:
        return np.array([self.vx, self.vy, self.yaw_rate], dtype=float)


@dataclass(frozen=True)
class SensorRig:
    """Where the sensors sit on the body: ``body_from_lidar``, ``body_from_camera`` (optical
    frame) and the camera ``intrinsics``."""

    body_from_lidar: Transform
    body_from_camera: Transform
    intrinsics: CameraIntrinsics


def rig_from_config(config) -> SensorRig:
    """The sensor rig from the ``robot`` and ``camera`` config sections: body ← LiDAR
    (R = Rz(yaw)·Ry(pitch, + looks down)·Rx(roll)), body ← camera optical frame, and square-pixel
    intrinsics from the image size and horizontal field of view."""
    r, c = config.robot, config.camera
    lx, ly, lz = r.lidar_mount_xyz_m
    roll, pitch, yaw = r.lidar_mount_rpy_rad
    lidar = Transform.mount(lx, ly, lz, pitch, yaw)
    if roll:
        cr, sr = math.cos(roll), math.sin(roll)
        lidar = Transform(lidar.R @ np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]]), lidar.t)
    cx, cy, cz = r.camera_mount_xyz_m
    camera = Transform.mount(cx, cy, cz, r.camera_pitch_rad, optical=True)
    intr = CameraIntrinsics.from_hfov(c.width_px, c.height_px, math.radians(c.hfov_deg))
    return SensorRig(lidar, camera, intr)
