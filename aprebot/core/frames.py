"""Sensor frames as a robot driver delivers them: MID-360 point clouds, RGB-D images, odometry.

These are what the simulator fills and what a real Go2 bridge (Livox ROS 2 driver, RealSense
aligned depth, a LIO odometry node) will fill: plain numpy arrays with their frame and units.
Frames: W world (z up); B body (x forward, y left, z up, origin at the base); L LiDAR (same
axes as B, origin at the sensor); C camera optical frame (x right, y down, z forward, OpenCV).
"""

from __future__ import annotations

import functools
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
    """Intrinsics (px) of an image ``width`` × ``height``: pinhole ``fx``, ``fy``, ``cx``, ``cy``
    and, optionally, lens distortion as ROS ``CameraInfo`` gives it: ``distortion_model``
    ``plumb_bob`` (``distortion`` k1, k2, p1, p2[, k3]), ``rational_polynomial`` (k1, k2, p1, p2,
    k3, k4, k5, k6) or ``equidistant`` (fisheye k1…k4), OpenCV's models; "" with coefficients is
    read by their count like OpenCV. With no (or all-zero) coefficients the camera is an exact
    pinhole and every method takes the plain pinhole arithmetic (the simulator's cameras)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()
    distortion_model: str = ""

    def __post_init__(self):
        d = tuple(float(c) for c in self.distortion)
        object.__setattr__(self, "distortion", d)
        sizes = _DISTORTION_SIZES.get(self.distortion_model)
        if sizes is None:
            raise ValueError(f"CameraIntrinsics: distortion_model {self.distortion_model!r} not supported "
                             f"({', '.join(m for m in _DISTORTION_SIZES if m)})")
        if d and len(d) not in sizes:
            raise ValueError(f"CameraIntrinsics: distortion has {len(d)} coefficients, "
                             f"{self.distortion_model or 'an unnamed model'} takes {' or '.join(map(str, sizes))}")
        if not all(math.isfinite(c) for c in d):
            raise ValueError(f"CameraIntrinsics: distortion {d} is not finite")

    @staticmethod
    def from_hfov(width: int, height: int, hfov_rad: float) -> "CameraIntrinsics":
        """Square pixels, principal point at the centre, horizontal field of view ``hfov_rad``."""
        f = (width / 2.0) / math.tan(hfov_rad / 2.0)
        return CameraIntrinsics(int(width), int(height), f, f, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return any(c != 0.0 for c in self.distortion)

    @property
    def vfov_rad(self) -> float:
        return 2.0 * math.atan((self.height / 2.0) / self.fy)

    @property
    def hfov_rad(self) -> float:
        return 2.0 * math.atan((self.width / 2.0) / self.fx)

    def project(self, points_c: np.ndarray) -> np.ndarray:
        """(N, 3) points in the optical frame → (N, 2) pixel (u, v), through the lens distortion;
        NaN behind the camera, and (with distortion) for rays so far off-axis that the distortion
        polynomial no longer maps them outwards (it would fold them back into the image)."""
        p = np.atleast_2d(np.asarray(points_c, dtype=float))
        z = p[:, 2]
        if not self.has_distortion:
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)
            uv[z <= 0] = np.nan
            return uv
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = p[:, 0] / z, p[:, 1] / z
            xd, yd = _distort(self.distortion_model, self.distortion, x, y)
            uv = np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], axis=1)
            uv[(z <= 0) | ~(x * x + y * y <= _max_radius(self) ** 2)] = np.nan
        return uv

    def normalized(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (u, v) → undistorted normalized coordinates (x, y) = (X/Z, Y/Z) of their rays in
        the optical frame, (N,) each; the lens distortion is inverted iteratively (OpenCV's
        ``undistortPoints`` run to convergence, not its default 5 iterations)."""
        u, v = (np.asarray(a, dtype=float).reshape(-1) for a in (u, v))
        if not self.has_distortion:
            return (u - self.cx) / self.fx, (v - self.cy) / self.fy
        x, y = np.full(u.shape, np.nan), np.full(u.shape, np.nan)
        ok = np.isfinite(u) & np.isfinite(v)
        if ok.any():
            import cv2  # only a distorted camera needs OpenCV here

            src = np.stack([u[ok], v[ok]], axis=1).reshape(-1, 1, 2)
            d = np.asarray(self.distortion, dtype=float)
            if self.distortion_model == "equidistant":
                out = cv2.fisheye.undistortPoints(src, self.K, d, criteria=_UNDISTORT_CRITERIA)
            else:
                out = cv2.undistortPoints(src, self.K, d, criteria=_UNDISTORT_CRITERIA)
            x[ok], y[ok] = out[:, 0, 0], out[:, 0, 1]
        return x, y

    def normalized_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(height, width) arrays x, y: :meth:`normalized` of every pixel, computed once per
        intrinsics (read-only; what per-pixel rays over a whole image need)."""
        return _normalized_grid(self)

    def backproject(self, u, v, depth_m) -> np.ndarray:
        """Pixels (u, v) with planar depth z (m) → (N, 3) points in the optical frame."""
        u, v, z = (np.asarray(a, dtype=float).reshape(-1) for a in (u, v, depth_m))
        if not self.has_distortion:
            return np.stack([(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z], axis=1)
        x, y = self.normalized(u, v)
        return np.stack([x * z, y * z, z], axis=1)


#: Coefficient counts each distortion model takes ("" reads them by count, like OpenCV).
_DISTORTION_SIZES = {"": (4, 5, 8), "plumb_bob": (4, 5), "rational_polynomial": (8,), "equidistant": (4,)}
#: Undistortion iterates (at most 200 times) until the reprojection error is below 1e-12 px
#: (pinhole models) or the step in θ below 1e-12 rad (fisheye): cv2.TERM_CRITERIA_COUNT | EPS.
_UNDISTORT_CRITERIA = (3, 200, 1e-12)


def _distort(model: str, d: tuple[float, ...], x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted normalized coordinates → distorted ones (OpenCV's pinhole and fisheye models)."""
    r2 = x * x + y * y
    if model == "equidistant":
        k1, k2, k3, k4 = d
        r = np.sqrt(r2)
        th = np.arctan(r)
        t2 = th * th
        thd = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(r > 1e-12, thd / r, 1.0)
        return x * s, y * s
    k1, k2, p1, p2, k3, k4, k5, k6 = (tuple(d) + (0.0,) * 8)[:8]
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xy = x * y
    return (x * radial + 2 * p1 * xy + p2 * (r2 + 2 * x * x),
            y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * xy)


@functools.lru_cache(maxsize=16)
def _max_radius(k: CameraIntrinsics) -> float:
    """The largest undistorted normalized radius that :meth:`CameraIntrinsics.project` maps:
    twice the image corners' radius, or less where the distorted radius stops growing with the
    true one (beyond, the polynomial folds rays back towards the centre)."""
    cu = np.array([0.0, k.width - 1.0, 0.0, k.width - 1.0])
    cv = np.array([0.0, 0.0, k.height - 1.0, k.height - 1.0])
    x, y = k.normalized(cu, cv)
    with np.errstate(invalid="ignore"):
        corner = float(np.nanmax(np.hypot(x, y))) if np.isfinite(x).any() else 1.0
    r = np.linspace(0.0, 2.0 * corner, 2001)[1:]
    out = float(r[-1])
    for ax, ay in ((1.0, 0.0), (0.0, 1.0), (math.sqrt(0.5), math.sqrt(0.5)), (math.sqrt(0.5), -math.sqrt(0.5))):
        xd, yd = _distort(k.distortion_model, k.distortion, r * ax, r * ay)
        stops = np.nonzero(~(np.diff(np.hypot(xd, yd)) > 0))[0]
        if stops.size:
            out = min(out, float(r[stops[0]]))
    return out


@functools.lru_cache(maxsize=4)
def _normalized_grid(k: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.arange(k.width, dtype=float), np.arange(k.height, dtype=float))
    x, y = k.normalized(u, v)
    x, y = x.reshape(k.height, k.width), y.reshape(k.height, k.width)
    x.flags.writeable = False
    y.flags.writeable = False
    return x, y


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

    @staticmethod
    def merge(frames: "list[LidarFrame]") -> "LidarFrame | None":
        """The frames (in stamp order) as one: stamped with the first one's ``t_s``, every point
        keeping its own time (its offset re-expressed from that stamp, s). A driver publishing
        faster than the control loop reads (100 Hz against 50 Hz) hands over every point this
        way; None for no frames, the frame itself for one."""
        if not frames:
            return None
        if len(frames) == 1:
            return frames[0]
        frames = sorted(frames, key=lambda f: f.t_s)
        t0 = float(frames[0].t_s)
        offsets = [(np.asarray(f.t_offset_s, dtype=np.float64) + (float(f.t_s) - t0)).astype(np.float32)
                   for f in frames]
        return LidarFrame(t0, np.concatenate([np.asarray(f.points, dtype=np.float32).reshape(-1, 3) for f in frames]),
                          np.concatenate(offsets),
                          np.concatenate([np.asarray(f.intensity, dtype=np.float32) for f in frames]),
                          frame_id=frames[0].frame_id)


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
    own duration (:attr:`aprebot.robot.skill_tables.SkillPlan.duration_s`, s), whatever later commands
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
