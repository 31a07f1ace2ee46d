"""Where a retreat goes: out of the obstacle's predicted path, clear of static obstacles.

The paper's retreat is radial, straight away from the obstacle (docs/design.md §2). That walks ahead
of a person whose path runs along that line, and into walls it does not know about. The escape
direction here is built in the horizontal plane of W in three steps:

1. **Preferred direction.** With ``away`` = (p_R − p_O)_xy/‖·‖ and the obstacle's planar velocity
   v_O (W, relative to the ground: the robot's own velocity is what this choice sets, so it is
   left out of the obstacle's path), the *side* is the unit normal from the obstacle's velocity
   line to the robot — the side that needs the least motion to leave the path (left of the
   path when the robot stands on it). ``pref = normalise((1 − w)·away + w·side)``, where the
   weight w rises from 0 at ``still_speed_m_s`` to 1 at ``moving_speed_m_s`` (smoothstep): a
   still obstacle is walked away from, a fast one stepped aside from. The *far* side
   (``(1 − w)·away − w·side``) is the alternative when the near one is blocked.
2. **Candidates** around both: deviations 0, ±step, ±2·step, … up to ``max_deviation_rad``.
3. **Static clearance.** Each candidate is the straight segment of length
   L = ``horizon_s``·speed from the robot. It is *free* when no occupied cell (``static_xy``,
   (m, 2) m in W) comes nearer the segment than ``robot_radius_m + clearance_m`` — or, for a
   cell already nearer than that, when the segment does not bring the robot closer to it. The
   free candidate of least cost wins (cost: deviation in rad, plus, on the far side, up to π/2
   as the robot's offset from the path grows, since crossing the path costs that much more
   motion); with none free, the one least far inside the clearance (``blocked`` is then set).

Everything is numpy on small arrays (a few dozen candidates × the cells within reach): this
runs once per tick of an engaged retreat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

__all__ = ["EscapeSettings", "Escape", "escape_direction", "radial_direction"]


@dataclass(frozen=True)
class EscapeSettings:
    """Parameters of :func:`escape_direction`: ``NavigateRetreat``'s (by default the config's
    ``retreat`` keys and ``robot.radius_m``)."""

    horizon_s: float  # s: how far ahead (at the retreat speed) a direction is checked
    robot_radius_m: float  # m: the robot's footprint radius
    clearance_m: float  # m: kept between the footprint and an occupied cell
    still_speed_m_s: float  # m/s: slower obstacles are walked straight away from
    moving_speed_m_s: float  # m/s: faster obstacles are stepped aside from (no "away" share)
    step_rad: float  # rad: spacing of the candidate directions
    max_deviation_rad: float  # rad: farthest a candidate turns from its base


@dataclass(frozen=True)
class Escape:
    """The chosen direction ``u`` (2,) unit vector in W; ``preferred`` (2,) before the static
    check; ``deviation_rad`` between the two; ``far_side`` when it crosses the obstacle's path;
    ``blocked`` when no candidate was free (``intrusion_m``: how far the chosen one gets inside
    the clearance, 0 when free)."""

    u: np.ndarray
    preferred: np.ndarray
    deviation_rad: float
    far_side: bool
    blocked: bool
    intrusion_m: float


def radial_direction(robot_xy, obstacle_xy, yaw: float) -> np.ndarray:
    """(p_R − p_O)_xy/‖·‖ in W (the paper's retreat); straight back along the heading ``yaw``
    (rad) when the two coincide."""
    return np.array(_away(float(robot_xy[0]) - float(obstacle_xy[0]), float(robot_xy[1]) - float(obstacle_xy[1]), yaw))


def _away(dx: float, dy: float, yaw: float) -> tuple[float, float]:
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n >= 1e-6 else (-math.cos(yaw), -math.sin(yaw))


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


@lru_cache(maxsize=8)
def _fan(step_rad: float, max_deviation_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deviations 0, +s, −s, +2s, … (rad) of the candidates, with their cos and sin."""
    k = max(int(math.floor(max_deviation_rad / step_rad + 1e-9)), 0)
    steps = np.arange(1, k + 1) * step_rad
    angles = np.concatenate(([0.0], np.ravel(np.column_stack((steps, -steps)))))
    return angles, np.cos(angles), np.sin(angles)


def escape_direction(robot_xy, yaw: float, obstacle_xy, obstacle_v_xy, obstacle_r_m: float,
                     static_xy: np.ndarray, speed_m_s: float, params: EscapeSettings) -> Escape:
    """The escape direction (W) for a robot at ``robot_xy`` (m, W, heading ``yaw`` rad) from an
    obstacle at ``obstacle_xy`` moving at ``obstacle_v_xy`` (m/s, W; radius ``obstacle_r_m``),
    retreating at ``speed_m_s`` among the occupied cells ``static_xy`` (m, 2) m, W. See the
    module docstring for the rule."""
    # planar geometry on floats (this runs every tick of an engaged retreat)
    rx, ry = float(robot_xy[0]), float(robot_xy[1])
    dx, dy = rx - float(obstacle_xy[0]), ry - float(obstacle_xy[1])  # obstacle -> robot
    ax, ay = _away(dx, dy, yaw)
    vx, vy = float(obstacle_v_xy[0]), float(obstacle_v_xy[1])
    speed_o = math.hypot(vx, vy)
    span = params.moving_speed_m_s - params.still_speed_m_s
    w = _smoothstep((speed_o - params.still_speed_m_s) / span) if span > 0 else float(speed_o >= params.moving_speed_m_s)
    offset = 0.0
    near = far = (ax, ay)
    if w > 0.0:
        px, py = vx / speed_o, vy / speed_o  # the obstacle's path direction
        along = dx * px + dy * py
        nx, ny = dx - along * px, dy - along * py  # from the obstacle's velocity line to the robot
        offset = math.hypot(nx, ny)
        sx, sy = (nx / offset, ny / offset) if offset > 1e-3 else (-py, px)  # on the line: left of it
        near = _unit((1.0 - w) * ax + w * sx, (1.0 - w) * ay + w * sy, (ax, ay))
        far = _unit((1.0 - w) * ax - w * sx, (1.0 - w) * ay - w * sy, (ax, ay))
    need = params.robot_radius_m + params.clearance_m
    reach = max(speed_m_s, 0.0) * params.horizon_s
    cells = _within(static_xy, rx, ry, reach + need) if reach > 0.0 else None
    if cells is None or _intrusion(np.array([near]), reach, need, cells)[0] <= 1e-9:
        return Escape(np.array(near), np.array(near), 0.0, False, False, 0.0)  # the preferred one is free
    angles, cos, sin = _fan(params.step_rad, params.max_deviation_rad)
    bases = [near]
    cost = [np.abs(angles)]
    if near[0] * far[0] + near[1] * far[1] < 1.0 - 1e-9:
        lane = max(obstacle_r_m + need, 1e-3)
        bases.append(far)
        cost.append(np.abs(angles) + 0.5 * math.pi * min(offset / lane, 1.0))
    cand = np.concatenate([np.column_stack((cos * bx - sin * by, sin * bx + cos * by)) for bx, by in bases])
    cost = np.concatenate(cost)
    intrusion = _intrusion(cand, reach, need, cells)
    free = intrusion <= 1e-9
    if free.any():
        # first of the least cost (candidates are ordered near before far, small turns first)
        i = int(np.flatnonzero(free)[np.argmin(cost[free])])
    else:
        i = int(np.lexsort((cost, intrusion))[0])
    n = len(angles)
    return Escape(cand[i], np.array(near), float(abs(angles[i % n])), i >= n, not bool(free.any()),
                  float(intrusion[i]))


def _unit(x: float, y: float, fallback: tuple[float, float]) -> tuple[float, float]:
    n = math.hypot(x, y)
    return (x / n, y / n) if n > 1e-9 else fallback


def _within(static_xy, rx: float, ry: float, radius_m: float) -> np.ndarray | None:
    """The cells (k, 2), relative to the robot (m), nearer than ``radius_m``; None when there are none."""
    if static_xy is None or len(static_xy) == 0:
        return None
    rel = np.asarray(static_xy, dtype=float)[:, :2] - (rx, ry)
    keep = np.einsum("ij,ij->i", rel, rel) < radius_m * radius_m
    return rel[keep] if keep.any() else None


def _intrusion(dirs: np.ndarray, length_m: float, need_m: float, rel: np.ndarray) -> np.ndarray:
    """Per direction (k, 2): how far (m) the segment from the robot along dir·length comes inside
    ``need_m`` of an occupied cell (``rel``: (m, 2) relative to the robot) — measured against
    min(need, the cell's distance now), so a cell already too close only counts when the segment
    goes nearer to it."""
    d0 = np.sqrt(np.einsum("ij,ij->i", rel, rel))
    s = np.clip(dirs @ rel.T, 0.0, length_m)  # (k, m): along-segment position of the closest point
    dx = rel[None, :, 0] - s * dirs[:, 0:1]
    dy = rel[None, :, 1] - s * dirs[:, 1:2]
    d_seg = np.sqrt(dx * dx + dy * dy)
    limit = np.minimum(need_m, d0)[None, :]
    return np.maximum(limit - d_seg, 0.0).max(axis=1)
