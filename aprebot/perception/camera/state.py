"""3-D state of a camera track (Alg. 2, lines 8–14): back-projection of a depth mask through the
intrinsics, camera → world through the extrinsics and the robot pose, a reference point and an
effective radius per class, and velocity by smoothed differencing.

The camera sees only the near surface of an object. The mean of the seen points lies in front of
the object's centre along the line of sight by k·r: k = 2/3 for a sphere and π/4 for an upright
cylinder (pixels sample the projected disc or rectangle evenly). A person's reference point is
their axis at the pelvis, placed from the top of the mask when the head is in the image, else at
the prior ``human_reference_height_m`` (a person closer than ~4 m is cut off by the image top). A stick
is reported at its tip, the seen point nearest the robot. The radius is half the mask's width
across the line of sight (a stick: half its height; a ball: both), from the spread of the points. Positions are
in the world frame W (m), velocities m/s, times s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from aprebot.perception.camera.depth_segment import Segment
from aprebot.core.frames import CameraIntrinsics
from aprebot.core.transforms import Transform

__all__ = ["StateParams", "Measurement", "measure", "VelocityEstimator", "G_M_S2"]

G_M_S2 = 9.81  #: gravity (m/s², along −z of W)
_DEFAULT_OFFSET = 0.5  # k for a label with no surface_offset entry
_SQRT3 = 3.0 ** 0.5


def parse_label_values(entries, what: str) -> dict[str, float]:
    """{label: value} from 'label:value' config entries; ValueError naming a malformed one."""
    out = {}
    for e in entries:
        label, sep, value = str(e).rpartition(":")
        try:
            out[label.strip()] = float(value)
        except ValueError:
            raise ValueError(f"{what}: entry {e!r} is not 'label:number'") from None
        if not sep or not label.strip():
            raise ValueError(f"{what}: entry {e!r} is not 'label:number'")
    return out


@dataclass(frozen=True)
class StateParams:
    ground_clear_m: float = 0.04
    max_points: int = 3000
    min_points: int = 6
    surface_offset: dict = field(default_factory=lambda: {"human": 0.785, "ball": 0.667, "stick": 0.0})
    human_reference_fraction: float = 0.53
    human_reference_height_m: float = 0.9
    radius_pad_m: float = 0.0
    velocity_window_s: float = 0.3

    @staticmethod
    def from_config(config) -> "StateParams":
        c = config.camera_state
        return StateParams(c.ground_clear_m, c.max_points, c.min_pixels,
                           parse_label_values(c.surface_offset, "camera_state.surface_offset"),
                           c.human_reference_fraction, c.human_reference_height_m, c.radius_pad_m,
                           c.velocity_window_s)


@dataclass(frozen=True)
class Measurement:
    """One frame's 3-D measurement of a camera track: reference point ``p`` (3,) m in W, radius
    ``r`` m, ``label``; ``z_measured`` False when the camera could not measure its height (the
    object is cut off by the image top: a person's is then the class prior); ``airborne`` for a ball clear of the ground; the
    number of 3-D points it came from."""

    t_s: float
    p: np.ndarray
    r: float
    label: str
    z_measured: bool
    airborne: bool
    n_points: int


def _perpendiculars(axis: np.ndarray) -> list[np.ndarray]:
    """Two unit vectors perpendicular to ``axis`` (3,) and to each other: horizontal, then the other."""
    h = np.array([-axis[1], axis[0], 0.0])
    n = float(np.linalg.norm(h))
    h = np.array([1.0, 0.0, 0.0]) if n < 1e-9 else h / n
    return [h, np.cross(axis, h)]


def tangent_fit(rel: np.ndarray, half_px_rad: float) -> tuple[np.ndarray, float] | None:
    """Centre (relative to the camera, m) and radius (m) of a sphere (``rel`` (n, 3)) or an upright
    cylinder (``rel`` (n, 2), horizontal) from its seen points relative to the camera: the
    silhouette is the cone of half-angle α around the axis through the centre (sin α = r / D),
    and the nearest seen point on the axis is at D − r, so r = ρ sin α / (1 − sin α). The axis
    bisects the extreme (0.5 and 99.5th percentile) angles of the points' rays on each side, α
    is half the larger of those spreads (plus ``half_px_rad``: pixel centres lie inside the
    silhouette), ρ the median range of the points within α/3 of the axis. Exact at any range, where the mean offset of the
    seen surface is not (it holds only far away). None when degenerate."""
    dist = np.linalg.norm(rel, axis=1)
    ok = dist > 1e-6
    if np.count_nonzero(ok) < 6:
        return None
    rel, dist = rel[ok], dist[ok]
    rays = rel / dist[:, None]
    axis = rays.mean(axis=0)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-6:
        return None
    axis /= norm
    # the axis bisects the silhouette: centre it between the extreme angles on each side
    perp = [np.array([-axis[1], axis[0]])] if rel.shape[1] == 2 else _perpendiculars(axis)
    half = []
    for e in perp:
        a = np.arctan2(rays @ e, rays @ axis)
        lo, hi = np.quantile(a, (0.005, 0.995))
        axis = axis + e * math.tan(0.5 * (lo + hi))
        half.append(0.5 * (hi - lo))
    axis /= float(np.linalg.norm(axis))
    alpha = max(half) + half_px_rad
    if not 1e-4 < alpha < 1.2:
        return None
    ang = np.arccos(np.clip(rays @ axis, -1.0, 1.0))
    near = ang <= alpha / 3
    if np.count_nonzero(near) < 3:
        near = ang <= alpha / 2
    rho = float(np.median(dist[near]))
    sa = math.sin(alpha)
    r = rho * sa / (1.0 - sa)
    return axis * (rho + r), r


def measure(seg: Segment, label: str, t_s: float, intrinsics: CameraIntrinsics, world_from_camera: Transform,
            ground_z_m: float, params: StateParams) -> Measurement | None:
    """The 3-D measurement of the mask ``seg`` of an object labelled ``label``, seen at ``t_s`` by
    the camera at pose ``world_from_camera`` (W ← optical frame), or None when too few of its
    points stand clear of the ground at ``ground_z_m`` (m, W)."""
    n = len(seg)
    idx = np.linspace(0, n - 1, params.max_points).astype(np.int64) if n > params.max_points else slice(None)
    pw = world_from_camera.apply(intrinsics.backproject(seg.u[idx], seg.v[idx], seg.z[idx]))
    pw = pw[pw[:, 2] > ground_z_m + params.ground_clear_m]
    if pw.shape[0] < params.min_points:
        return None
    cam = world_from_camera.t
    centroid = pw.mean(axis=0)
    ray = centroid - cam
    los_xy = ray[:2] / max(float(np.linalg.norm(ray[:2])), 1e-6)

    # Fallback radii (no tangent fit, or a stick) from the spread of the points, robust to edge
    # noise unlike their extent: across the line of sight an upright cylinder's silhouette is
    # uniform (σ = r/√3), a sphere's a disc (σ = r/2)
    def var_lat() -> float:
        return float(np.var((pw[:, :2] - centroid[:2]) @ np.array([-los_xy[1], los_xy[0]])))

    def var_z() -> float:
        return float(np.var(pw[:, 2]))

    k = params.surface_offset.get(label, _DEFAULT_OFFSET)
    pad = params.radius_pad_m
    half_px = 0.5 / intrinsics.fx
    z_measured, airborne = True, False
    if label == "stick":
        r = max(_SQRT3 * np.sqrt(var_z()), 0.01) + pad  # a horizontal shaft: uniform in height
        reach = np.linalg.norm(pw[:, :2] - cam[:2], axis=1)
        tip = pw[reach <= np.quantile(reach, 0.05) + 0.02]
        p = tip.mean(axis=0)
    elif label == "ball":
        fit = tangent_fit(pw - cam, half_px)
        if fit is None:
            r = 2.0 * np.sqrt(0.5 * (var_lat() + var_z())) + pad
            p = centroid + ray / max(float(np.linalg.norm(ray)), 1e-6) * (k * r)
        else:
            p, r = cam + fit[0], fit[1] + pad
        airborne = bool(p[2] - r > ground_z_m + 0.05)
    else:  # a person, or anything upright
        p = centroid.copy()
        fit = tangent_fit(pw[:, :2] - cam[:2], half_px)
        if fit is None:
            r = _SQRT3 * np.sqrt(var_lat()) + pad
            p[:2] += los_xy * (k * r)
        else:
            p[:2], r = cam[:2] + fit[0], fit[1] + pad
        if seg.touches[1]:  # the head is above the image: the height is the class's prior
            z_measured = False
            p[2] = ground_z_m + params.human_reference_height_m
        else:
            top = float(np.quantile(pw[:, 2], 0.99)) if pw.shape[0] >= 10 else float(pw[:, 2].max())
            p[2] = ground_z_m + params.human_reference_fraction * (top - ground_z_m)
    return Measurement(float(t_s), p, float(r), label, z_measured, airborne, int(pw.shape[0]))


class VelocityEstimator:
    """Velocity by smoothed differencing: the least-squares slope of the last ``window_s`` of
    positions (W, m) at their times (s); vertically, for a ball in flight, the slope of
    z + g·t²/2 (the fit of a parabola under known gravity), so the velocity does not lag by g·T/2."""

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self._t: deque[float] = deque()
        self._p: deque[np.ndarray] = deque()
        self._ballistic: deque[bool] = deque()

    def __len__(self) -> int:
        return len(self._t)

    def add(self, t_s: float, p: np.ndarray, ballistic: bool = False) -> None:
        if self._t and t_s <= self._t[-1]:
            return
        self._t.append(float(t_s))
        self._p.append(np.asarray(p, dtype=float).copy())
        self._ballistic.append(bool(ballistic))
        while self._t and self._t[0] < t_s - self.window_s - 1e-9:
            self._t.popleft()
            self._p.popleft()
            self._ballistic.popleft()

    def velocity(self) -> np.ndarray:
        """(3,) m/s at the newest sample (0 with fewer than two)."""
        if len(self._t) < 2:
            return np.zeros(3)
        t = np.fromiter(self._t, dtype=float)
        t = t - t[-1]
        p = np.array(self._p)
        tc = t - t.mean()
        denom = float(tc @ tc)
        if denom <= 0.0:
            return np.zeros(3)
        v = (tc @ (p - p.mean(axis=0))) / denom
        if all(self._ballistic):  # z + g t²/2 is linear in t: its slope is v_z at t = 0 (the newest)
            y = p[:, 2] + 0.5 * G_M_S2 * t * t
            v[2] = float(tc @ (y - y.mean())) / denom
        return v

    def clear(self) -> None:
        self._t.clear()
        self._p.clear()
        self._ballistic.clear()
