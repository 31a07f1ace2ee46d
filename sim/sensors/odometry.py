"""Simulated base odometry (what a LIO node on the Go2 reports): the simulator's true base
state with white noise and optional drift that grows with distance travelled and yaw turned."""

from __future__ import annotations

import math

import numpy as np

from aprebot.core.frames import Odometry

from aprebot.core.transforms import wrap_angle, yaw_of_quat

__all__ = ["OdometryModel"]

#: How fast the direction of the xy drift wanders: a random walk of this many rad per √m travelled.
DRIFT_HEADING_WANDER_RAD_PER_SQRT_M = 0.3


class OdometryModel:
    """Noisy, drifting odometry from the true base state.

    Each :meth:`measure` adds independent Gaussian noise: ``pos_noise_m`` per axis to p (m),
    ``vel_noise_m_s`` per axis to v (m/s, world frame), ``yaw_noise_rad`` to the heading and
    ``gyro_noise_rad_s`` per axis to ω (rad/s, body frame). Drift accumulates over calls:
    the xy position error grows by ``drift_m_per_m`` m per metre travelled, in a direction that
    wanders slowly (so it reaches about ``drift_m_per_m`` × distance, as a LIO's does), and the
    yaw error grows by ``yaw_drift_rad_per_rad`` rad per rad turned (either way), with a sign
    drawn once. The heading error rotates q about the world z axis. With every parameter 0 the
    measurement is exactly the truth. Deterministic given ``seed``.
    """

    def __init__(self, *, pos_noise_m: float = 0.005, vel_noise_m_s: float = 0.02,
                 yaw_noise_rad: float = 0.002, gyro_noise_rad_s: float = 0.01,
                 drift_m_per_m: float = 0.0, yaw_drift_rad_per_rad: float = 0.0, seed: int = 0):
        values = dict(pos_noise_m=pos_noise_m, vel_noise_m_s=vel_noise_m_s,
                      yaw_noise_rad=yaw_noise_rad, gyro_noise_rad_s=gyro_noise_rad_s,
                      drift_m_per_m=drift_m_per_m, yaw_drift_rad_per_rad=yaw_drift_rad_per_rad)
        for name, value in values.items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, found {value}")
        self.pos_noise_m = float(pos_noise_m)
        self.vel_noise_m_s = float(vel_noise_m_s)
        self.yaw_noise_rad = float(yaw_noise_rad)
        self.gyro_noise_rad_s = float(gyro_noise_rad_s)
        self.drift_m_per_m = float(drift_m_per_m)
        self.yaw_drift_rad_per_rad = float(yaw_drift_rad_per_rad)
        self._seed = seed
        self.reset()

    def reset(self) -> None:
        """Zero the accumulated drift and restart the random stream from the seed."""
        self._rng = np.random.default_rng(self._seed)
        self._drift_xy = np.zeros(2)
        self._drift_heading = float(self._rng.uniform(-math.pi, math.pi))
        self._yaw_drift_sign = 1.0 if self._rng.random() < 0.5 else -1.0
        self._yaw_drift = 0.0
        self._prev_xy: np.ndarray | None = None
        self._prev_yaw = 0.0

    @property
    def drift_xy_m(self) -> np.ndarray:
        """The accumulated xy position drift (m, world frame)."""
        return self._drift_xy.copy()

    @property
    def yaw_drift_rad(self) -> float:
        """The accumulated heading drift (rad)."""
        return self._yaw_drift

    def measure(self, t_s: float, p, q, v_world, omega_body) -> Odometry:
        """The odometry at ``t_s`` (s) of a base at ``p`` (m, W), ``q`` (w, x, y, z, W ← B),
        moving at ``v_world`` (m/s, W) and turning at ``omega_body`` (rad/s, B)."""
        p = np.array(p, dtype=float).reshape(3)
        q = np.array(q, dtype=float).reshape(4)
        v = np.array(v_world, dtype=float).reshape(3)
        w = np.array(omega_body, dtype=float).reshape(3)
        yaw = yaw_of_quat(q)
        if self._prev_xy is not None:
            self._accumulate_drift(p[:2], yaw)
        self._prev_xy, self._prev_yaw = p[:2].copy(), yaw

        rng = self._rng
        if self.drift_m_per_m > 0.0:
            p[:2] += self._drift_xy
        if self.pos_noise_m > 0.0:
            p += rng.normal(0.0, self.pos_noise_m, 3)
        if self.vel_noise_m_s > 0.0:
            v += rng.normal(0.0, self.vel_noise_m_s, 3)
        if self.gyro_noise_rad_s > 0.0:
            w += rng.normal(0.0, self.gyro_noise_rad_s, 3)
        yaw_err = self._yaw_drift
        if self.yaw_noise_rad > 0.0:
            yaw_err += float(rng.normal(0.0, self.yaw_noise_rad))
        if yaw_err != 0.0:
            q = _rotate_about_world_z(q, yaw_err)
        return Odometry(float(t_s), p, q, v, w)

    def _accumulate_drift(self, xy: np.ndarray, yaw: float) -> None:
        step_m = float(np.hypot(*(xy - self._prev_xy)))
        if self.drift_m_per_m > 0.0 and step_m > 0.0:
            self._drift_heading += float(self._rng.normal(
                0.0, DRIFT_HEADING_WANDER_RAD_PER_SQRT_M * math.sqrt(step_m)))
            h = self._drift_heading
            self._drift_xy += self.drift_m_per_m * step_m * np.array([math.cos(h), math.sin(h)])
        if self.yaw_drift_rad_per_rad > 0.0:
            turned = abs(wrap_angle(yaw - self._prev_yaw))
            self._yaw_drift += self._yaw_drift_sign * self.yaw_drift_rad_per_rad * turned


def _rotate_about_world_z(q: np.ndarray, angle_rad: float) -> np.ndarray:
    """(w, x, y, z) quaternion of Rz(angle) ∘ q, normalised."""
    c, s = math.cos(0.5 * angle_rad), math.sin(0.5 * angle_rad)
    w, x, y, z = q
    out = np.array([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])
    return out / np.linalg.norm(out)
