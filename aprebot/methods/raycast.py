"""The Raycast baseline of Table I (``--method raycast``): Pantic et al., ICRA 2023, "Obstacle
avoidance using raycasting and Riemannian Motion Policies at kHz rates for MAVs" (code:
ethz-asl/reactive_avoidance, its LiDAR-ray policy), on the Go2 as a planar point with a
velocity state. Raw MID-360 points, no detection, no tracking: every hit is a ray.

Per ray, with d (m) the distance from the robot to the hit and u the unit vector toward it, the
obstacle policy of the RMP paper as their code writes it:

- repulsor ``f_rep = -alpha_rep(d)·u``, ``alpha_rep = eta_rep·exp(-d/nu_rep)`` (m/s²);
- damper ``f_damp = -alpha_damp(d)·max(0, u·v)²·u``, ``alpha_damp = eta_damp/(d/nu_damp +
  epsilon_damp)``: it opposes only the velocity component toward the hit, ``v`` the robot's own
  velocity (odometry): the policy knows nothing of how the obstacle moves;
- metric ``A = w(d)·s·sᵀ`` with ``s = f/(|f| + c·log(1 + exp(-2c|f|)))`` (the softnorm, their
  "softmax" c) and ``w(d) = (1 - d/r)²`` for d < r, 0 beyond: a rank-one metric along the
  force, weighted down with distance;
- combined by RMP algebra, ``a = (Σ A_i)⁺ Σ A_i f_i``.

Adaptations to a legged robot on the floor, none of which changes a formula above:

- **Rays.** The cloud is the newest cleaned frame (:class:`~aprebot.methods.base.LidarBaseline`:
  ground and self box removed), re-expressed every tick in the robot's current *planar frame*
  (B's yaw, gravity-aligned, origin at the base) from its W points, so the rays follow the robot
  between the 20 Hz frames. The hits within r are binned by azimuth into ``raycast.rays`` bins and
  the nearest hit of each bin is one ray (10k points a frame become at most 360 rays): ray
  weights then count directions, not the MID-360's uneven point density, and each ray's metric is
  divided by the bin count, as their ray-casting policy divides by its ray count. d and u are 3-D
  (a hit above the robot is farther than its horizontal distance).
- **Planar robot.** Each 3-D ray policy is pulled back to the plane through x₃ = (x, y, z₀)
  (J = [I₂; 0]): the xy block of A and the xy part of A·f. Vertical pushes are dropped, and a hit
  straight above weighs nothing in the plane.
- **No goal.** Their planner adds a goal policy; the evaluation's robot stands and obstacles come
  at it, so a return-to-rest policy takes that place: ``f_rest = -v_cmd/rest_time_s`` with metric
  ``rest_metric·I``. It makes the sum always invertible (their code returns no command when
  Σ A ≈ 0, below 0.001, the default ``rest_metric``), fades the rays in smoothly as a hit enters r,
  and brings the command back to zero when nothing is near.
- **Velocity command.** The walking policy tracks velocity, so the resolved acceleration is
  integrated, ``v_cmd ← clip(v_cmd + a·dt, max_speed_m_s)``, dt the time since the last tick
  (50 Hz). Their node re-bases its integrator on the odometry each step; this keeps the command
  as the state (the damper still reads the odometry) so the command decays to exactly zero
  (snapped below 1 mm/s) however the walking policy tracks it.
- **Yaw rate 0**: their policy is translational only.

Cost: each new cloud is cropped once to the points within r + 0.5 m; a tick then bins and
weighs only those, ~0.3-0.6 ms on one core of the 2-core development machine (numpy's per-call
overhead dominates; a person near gives ~15 rays).

A tick whose command is at least ``evade_speed_m_s`` fast is evading (behaviour ``retreat``; the
metrics read the first one as the trigger t_trig); otherwise ``scan``. No cloud yet, an empty
cloud or only far hits give a zero command (and the rest policy's decay of an earlier one).
"""

from __future__ import annotations

import math
import numpy as np

from aprebot.core.frames import SensorRig
from aprebot.core.physics import CONTROL_PERIOD_S
from aprebot.core.messages import Perception
from aprebot.core.transforms import world_to_body
from aprebot.methods import register_method
from aprebot.methods.base import Action, LidarBaseline

__all__ = ["RaycastBaseline", "nearest_rays", "ray_rmp", "resolve"]

#: Step (s) the first tick integrates, before two tick times give it: the control period.
FIRST_TICK_S = CONTROL_PERIOD_S
#: Longest step (s) one tick integrates: after a gap in ticks the command moves by at most this
#: much of the acceleration.
MAX_TICK_S = 0.1
#: A command slower than this (m/s) with no ray in range is snapped to zero (the decay's end).
REST_SNAP_M_S = 1e-3
#: Hits closer than this (m) to the base origin have no direction (cannot occur after the self
#: box is removed; guarded anyway).
MIN_RAY_M = 1e-3
#: On a new cloud, the points within ``radius_m`` + this (m) of the robot are kept for the ticks
#: until the next one (re-cropped if the robot moves farther than this from where it was).
CROP_MARGIN_M = 0.5


def nearest_rays(points_w: np.ndarray, robot_p_w: np.ndarray, yaw_rad: float, radius_m: float,
                 bins: int) -> np.ndarray:
    """(n, 3) m: the nearest hit of each occupied azimuth bin (``bins`` around the robot) among
    ``points_w`` (W) within ``radius_m`` (3-D) of the base ``robot_p_w``, in the planar frame of
    the robot (yaw ``yaw_rad``, z up, origin at the base)."""
    p = np.asarray(points_w, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] == 0:
        return np.zeros((0, 3))
    rel = p - np.asarray(robot_p_w, dtype=np.float64)[:3]
    d2 = np.einsum("ij,ij->i", rel, rel)  # the distance does not depend on the yaw: select first
    r2 = radius_m * radius_m
    with np.errstate(invalid="ignore"):
        idx = np.flatnonzero((d2 < r2) & (d2 > MIN_RAY_M * MIN_RAY_M))  # NaN compares False
    if idx.size == 0:
        return np.zeros((0, 3))
    rel, d2 = rel.take(idx, axis=0), d2.take(idx)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    q = np.empty_like(rel)
    q[:, 0] = c * rel[:, 0] + s * rel[:, 1]
    q[:, 1] = c * rel[:, 1] - s * rel[:, 0]
    q[:, 2] = rel[:, 2]
    k = np.floor((np.arctan2(q[:, 1], q[:, 0]) + math.pi) * (bins / (2 * math.pi)))
    np.minimum(k, bins - 1, out=k)  # azimuth +π lands in the last bin
    order = np.argsort(k + d2 / r2, kind="stable")  # by bin, nearest first within it (d2/r2 < 1)
    ks = k[order]
    first = np.empty(ks.shape[0], dtype=bool)
    first[0] = True
    np.not_equal(ks[1:], ks[:-1], out=first[1:])
    return q.take(order[first], axis=0)


def ray_rmp(rays: np.ndarray, v_xy: np.ndarray, p) -> tuple[np.ndarray, np.ndarray]:
    """``(M, b)``: the rays' RMPs pulled back to the plane and summed, ``M = Σ A_i`` (2, 2) and
    ``b = Σ A_i f_i`` (2,) m/s² (metric units), for rays (n, 3) m in the planar frame and the
    robot's planar velocity ``v_xy`` (2,) m/s in that frame, ``p`` the ``raycast`` settings
    (``config.raycast``; module doc for the formulas)."""
    if rays.shape[0] == 0:
        return np.zeros((2, 2)), np.zeros(2)
    d = np.sqrt(np.einsum("ij,ij->i", rays, rays))
    u_xy = rays[:, :2] / d[:, None]
    toward = np.maximum(u_xy @ v_xy, 0.0)  # m/s, the speed toward the hit (v_z = 0: planar)
    g = p.eta_rep * np.exp(-d / p.nu_rep_m) + p.eta_damp / (d / p.nu_damp_m + p.epsilon_damp) * toward ** 2
    # f_i = -g_i·u_i (both terms push straight away): softnorm |s_i| = g / (g + c·log(1 + e^(-2cg)))
    s = g / (g + p.c_softmax * np.log1p(np.exp(-2.0 * p.c_softmax * g)))
    w = np.square(np.clip(1.0 - d / p.radius_m, 0.0, 1.0))
    k = w * s * s / p.rays  # A_i = k_i·u_i u_iᵀ; A_i f_i = -k_i g_i u_i
    m = np.einsum("i,ij,ik->jk", k, u_xy, u_xy)
    b = -(k * g) @ u_xy
    return m, b


def resolve(m: np.ndarray, b: np.ndarray, v_cmd: np.ndarray, p) -> np.ndarray:
    """(2,) m/s²: the rays' summed RMP ``(m, b)`` combined with the return-to-rest policy
    (``f = -v_cmd/rest_time_s``, metric ``rest_metric·I``; ``p`` the ``raycast`` settings) by RMP
    algebra, ``(ΣA)⁻¹ Σ A f``."""
    a_tot = m + p.rest_metric * np.eye(2)
    b_tot = b - (p.rest_metric / p.rest_time_s) * v_cmd
    return np.linalg.solve(a_tot, b_tot)  # positive definite: rest_metric > 0


class RaycastBaseline(LidarBaseline):
    """Raw LiDAR rays → RMP repulsor + damper → planar velocity (module doc). Keeps the command
    ``v_cmd`` (2,) m/s in B as its state between ticks."""

    name = "raycast"

    def __init__(self, config, rig: SensorRig):
        self.params = config.raycast
        super().__init__(config, rig, max_speed_m_s=self.params.max_speed_m_s)
        self.v_cmd = np.zeros(2)
        self.n_rays = 0
        self._last_t = None
        self._crop_of = None            # the Cloud the crop was taken from
        self._crop_at = np.zeros(3)      # m, W: the robot's position then
        self._crop = np.zeros((0, 3))    # m, W: its points within radius_m + CROP_MARGIN_M

    def _near_points(self, robot_p: np.ndarray) -> np.ndarray:
        """(n, 3) m in W: the newest cloud's points that can be within ``radius_m`` of the robot
        at ``robot_p`` (a crop per cloud keeps the per-tick work to the points near the robot)."""
        cloud = self.cloud
        if cloud is None:
            return np.zeros((0, 3))
        p = np.asarray(robot_p, dtype=np.float64)[:3]
        if cloud is not self._crop_of or np.sum((p - self._crop_at) ** 2) > CROP_MARGIN_M ** 2:
            pts = np.asarray(cloud.points_w, dtype=np.float64).reshape(-1, 3)
            reach = self.params.radius_m + CROP_MARGIN_M
            with np.errstate(invalid="ignore"):
                keep = np.einsum("ij,ij->i", pts - p, pts - p) < reach * reach
            self._crop_of, self._crop_at, self._crop = cloud, p.copy(), pts[keep]
        return self._crop

    def _dt(self, t: float) -> float:
        last, self._last_t = self._last_t, t
        if last is None:
            return FIRST_TICK_S
        return float(min(max(t - last, 0.0), MAX_TICK_S))

    def decide(self, frame: Perception) -> Action:
        dt = self._dt(float(frame.t))
        yaw = float(frame.robot.yaw)
        p_w = np.asarray(frame.robot.p, dtype=np.float64)
        rays = nearest_rays(self._near_points(p_w), p_w, yaw, self.params.radius_m, self.params.rays)
        self.n_rays = int(rays.shape[0])
        v_w = np.asarray(frame.robot.v, dtype=np.float64)[:2]
        if not np.all(np.isfinite(v_w)):
            v_w = np.zeros(2)
        v_b = world_to_body(v_w, yaw)
        m, b = ray_rmp(rays, v_b, self.params)
        a = resolve(m, b, self.v_cmd, self.params)
        v = self.v_cmd + a * dt
        speed = float(np.hypot(v[0], v[1]))
        if not np.isfinite(speed):
            self._log.error("raycast_non_finite", t=round(float(frame.t), 4), a=a.tolist())
            v, speed = np.zeros(2), 0.0
        if speed > self.params.max_speed_m_s:
            v = v * (self.params.max_speed_m_s / speed)
            speed = self.params.max_speed_m_s
        if self.n_rays == 0 and speed < REST_SNAP_M_S:
            v, speed = np.zeros(2), 0.0
        self.v_cmd = v
        return Action(v.copy(), 0.0, evading=speed >= self.params.evade_speed_m_s)


@register_method("raycast", "Raycast (Pantic et al., ICRA 2023): raw MID-360 rays within 2.4 m as RMP repulsors "
                 "and dampers, resolved by RMP algebra into a planar velocity; no detection or tracking")
def _factory(config, rig: SensorRig) -> RaycastBaseline:
    return RaycastBaseline(config, rig)
