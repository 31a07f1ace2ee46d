"""Threat level (paper Eq. 1), time to contact and the β schedule g(T), vectorised over tracks.

Conventions (docs/design.md §2): Δp = p_O − p_R points from the robot to the obstacle (W, m),
v_rel = v_O − v_R (W, m/s) and d̂ = Δp/‖Δp‖. An approaching obstacle has v_rel·d̂ < 0, so the
closing speed is c = max(0, −v_rel·d̂) (m/s) and

    T   = α·c/(‖Δp‖ + ε) + (1 − α)·(r_safe/(‖Δp‖ + ε))^γ        (1/s and dimensionless mixed,
    TTC = ‖Δp‖/(c + ε_c)                                         as in the paper)

The same functions serve both sources: LiDAR tracks give T^L, camera tracks T^C.
"""

from __future__ import annotations

import numpy as np

from aprebot.core.messages import RobotState, ThreatTable, TrackSet

__all__ = ["closing_speed", "threat_level", "time_to_contact", "beta_schedule", "assess"]


def closing_speed(dp: np.ndarray, v_rel: np.ndarray, dist: np.ndarray | None = None) -> np.ndarray:
    """c = max(0, −v_rel·d̂) in m/s, for Δp (…, 3) robot→obstacle and v_rel (…, 3)."""
    if dist is None:
        dist = np.sqrt(np.einsum("...i,...i->...", dp, dp))
    radial = np.einsum("...i,...i->...", v_rel, dp)
    return np.maximum(-radial, 0.0) / np.maximum(dist, 1e-9)


def threat_level(
    dist: np.ndarray, closing: np.ndarray, alpha: float, gamma: float, r_safe_m: float, epsilon_m: float
) -> np.ndarray:
    """Eq. 1 from distance ‖Δp‖ (m) and closing speed c (m/s)."""
    inv = 1.0 / (dist + epsilon_m)
    prior = r_safe_m * inv
    prior = prior * prior if gamma == 2.0 else prior**gamma
    return (alpha * inv) * closing + (1.0 - alpha) * prior


def time_to_contact(dist: np.ndarray, closing: np.ndarray, epsilon_m_s: float) -> np.ndarray:
    """TTC = ‖Δp‖/(c + ε) in s (large, not infinite, for a receding or static obstacle)."""
    return dist / (closing + epsilon_m_s)


def beta_schedule(threat, low: float, high: float, shape: str = "smoothstep"):
    """β = g(T): 0 below ``low``, 1 above ``high``, monotone between (smoothstep or linear).

    A float in gives a float out (the per-tick path, without numpy); an array gives an array.
    """
    if shape not in ("smoothstep", "linear"):
        raise ValueError(f"unknown beta schedule {shape!r} (expected 'smoothstep' or 'linear')")
    if isinstance(threat, (float, int)):
        x = min(max((float(threat) - low) / (high - low), 0.0), 1.0)
        return x * x * (3.0 - 2.0 * x) if shape == "smoothstep" else x
    s = np.clip((np.asarray(threat, dtype=float) - low) / (high - low), 0.0, 1.0)
    if shape == "smoothstep":
        s = s * s * (3.0 - 2.0 * s)
    return float(s) if s.ndim == 0 else s


def assess(robot: RobotState, lidar: TrackSet, camera: TrackSet, threat_cfg) -> ThreatTable:
    """Threat and TTC of every LiDAR and camera track; ``threat_cfg`` is the config's ``threat``.

    Both sources go through one vectorised pass (this runs every tick).
    """
    n = len(lidar)
    if n and len(camera):
        p, v = np.concatenate((lidar.p, camera.p)), np.concatenate((lidar.v, camera.v))
    elif n:
        p, v = lidar.p, lidar.v
    elif len(camera):
        p, v = camera.p, camera.v
    else:
        z = np.zeros(0)
        return ThreatTable(lidar, z, z, camera, z, z)
    dp = p - robot.p
    v_rel = v - robot.v
    dist = np.sqrt(np.einsum("ij,ij->i", dp, dp))
    c = closing_speed(dp, v_rel, dist)
    t = threat_level(dist, c, threat_cfg.alpha, threat_cfg.gamma, threat_cfg.r_safe_m, threat_cfg.epsilon_m)
    ttc = time_to_contact(dist, c, threat_cfg.ttc_epsilon_m_s)
    return ThreatTable(lidar, t[:n], ttc[:n], camera, t[n:], ttc[n:])
