"""The limits between the controller and a real Go2's legs, pure numpy (no DDS, no SDK): the speed
envelope (re-exported from :mod:`aprebot.robot.envelope`), a geofence, and a latched e-stop.

The bridge (:mod:`aprebot.robot.go2.bridge`) applies them to every command it re-sends, in that
order: the envelope clips the body-frame command (vx, vy m/s, yaw rate rad/s) and limits how fast
it changes per control tick; the geofence then takes away the part of the motion that would
leave the allowed area (the odometry frame's x-y plane); the e-stop, while engaged, replaces
everything by a stop. A fence is a hard limit and comes after the slew: near the fence the
robot may brake harder than the envelope's acceleration. What comes out still passes the last
gate (:mod:`aprebot.robot.go2.gate`) before it is written.

The fence's polygon is validated when the config loads (:func:`polygon_problem`, the
``go2.geofence_polygon_xy_m`` declaration's validator), so a bad shape is a located config error.
"""
from __future__ import annotations

import math
import threading

import numpy as np

from aprebot.core.log import get_logger
from aprebot.robot.envelope import SpeedEnvelope  # re-exported: the envelope is shared with the simulator

__all__ = ["SafetyError", "SpeedEnvelope", "Geofence", "EStop", "polygon_problem"]


class SafetyError(ValueError):
    """A safety limit is configured wrongly (names the ``go2.*`` key and value)."""


def _cross(o, a, b) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def _segments_touch(p1, p2, q1, q2, eps: float) -> bool:
    """Whether the closed segments p1-p2 and q1-q2 share a point (crossing, touching, overlapping)."""
    d1, d2 = _cross(q1, q2, p1), _cross(q1, q2, p2)
    d3, d4 = _cross(p1, p2, q1), _cross(p1, p2, q2)
    if ((d1 > eps and d2 < -eps) or (d1 < -eps and d2 > eps)) and ((d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps)):
        return True

    def on(a, b, c, d) -> bool:  # c on segment a-b (collinear within eps)
        return abs(d) <= eps and min(a[0], b[0]) - 1e-12 <= c[0] <= max(a[0], b[0]) + 1e-12 \
            and min(a[1], b[1]) - 1e-12 <= c[1] <= max(a[1], b[1]) + 1e-12

    return on(q1, q2, p1, d1) or on(q1, q2, p2, d2) or on(p1, p2, q1, d3) or on(p1, p2, q2, d4)


def polygon_problem(values) -> str | None:
    """Why the flat vertex list ``values`` (x0, y0, x1, y1, ... m) is not a usable geofence, or
    None: an empty list is fine (the circle is used); otherwise it needs an even count of finite
    numbers, at least 3 vertices, a simple polygon (no edge crosses or touches a non-adjacent one,
    no repeated vertex, no edge folding back) and an area above 1e-6 m²."""
    if values is None or len(values) == 0:
        return None
    a = np.asarray(list(values), dtype=float).reshape(-1)
    if a.size % 2:
        return f"needs x, y pairs (an even count of numbers), found {a.size} numbers"
    if not np.all(np.isfinite(a)):
        return "needs finite coordinates"
    poly = a.reshape(-1, 2)
    n = len(poly)
    if n < 3:
        return f"needs at least 3 (x, y) vertices, found {n}"
    scale = max(1.0, float(np.max(np.abs(poly))))
    eps = 1e-12 * scale * scale
    for i in range(n):
        if np.allclose(poly[i], poly[(i + 1) % n], rtol=0.0, atol=1e-9 * scale):
            return f"vertices {i} and {(i + 1) % n} coincide (not a simple polygon)"
    for i in range(n):  # an edge folding back on the previous one (a spike)
        a0, a1, a2 = poly[i - 1], poly[i], poly[(i + 1) % n]
        if abs(_cross(a0, a1, a2)) <= eps and float(np.dot(a1 - a0, a2 - a1)) < 0:
            return f"the edges at vertex {i} fold back on each other (not a simple polygon)"
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # adjacent edges share a vertex
            if _segments_touch(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n], eps):
                return f"edges {i} and {j} cross or touch (not a simple polygon, e.g. a bow-tie)"
    area = 0.5 * float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
    if abs(area) < 1e-6:
        return f"encloses no area ({abs(area):.3g} m²)"
    return None


class Geofence:
    """The area the robot may move in, in the odometry frame's x-y plane (m): a circle of
    ``radius_m`` around ``center_xy_m``, or a simple polygon ``polygon_xy_m`` (n ≥ 3, (n, 2)).

    :meth:`limit` takes a planar velocity in the same frame (m/s) at a position: inside, the
    velocity's component towards the nearest fence point is limited to (distance to the fence) /
    ``lookahead_s``, so the robot slows down and never crosses within one lookahead (motion
    along or away from the fence is untouched); outside (or on) the fence only motion back
    inwards is kept. ``clipped`` counts the velocities it changed."""

    def __init__(self, *, radius_m: float | None = None, center_xy_m=(0.0, 0.0), polygon_xy_m=None,
                 lookahead_s: float):
        if not (math.isfinite(lookahead_s) and lookahead_s > 0):
            raise SafetyError(f"go2.geofence_lookahead_s must be > 0, got {lookahead_s!r}")
        self.lookahead_s = float(lookahead_s)
        self.clipped = 0
        self.polygon = None
        if polygon_xy_m is not None and len(polygon_xy_m):
            poly = np.asarray(polygon_xy_m, dtype=float)
            flat = poly.reshape(-1) if poly.ndim == 1 or (poly.ndim == 2 and poly.shape[1] == 2) else None
            problem = "needs (x, y) vertices" if flat is None else polygon_problem(flat)
            if problem:
                raise SafetyError(f"go2.geofence_polygon_xy_m {problem}")
            self.polygon = flat.reshape(-1, 2)
        else:
            if radius_m is None or not (math.isfinite(radius_m) and radius_m > 0):
                raise SafetyError(f"go2.geofence_radius_m must be > 0, got {radius_m!r}")
        self.radius_m = None if radius_m is None else float(radius_m)
        self.center_xy_m = np.asarray(center_xy_m, dtype=float).reshape(2)
        if not np.all(np.isfinite(self.center_xy_m)):
            raise SafetyError(f"geofence centre {self.center_xy_m.tolist()} is not finite (a pose without a position?)")

    def inside_distance(self, p_xy_m) -> tuple[float, np.ndarray]:
        """(signed distance to the fence, m: positive inside; outward unit normal (2,) at the
        nearest fence point)."""
        p = np.asarray(p_xy_m, dtype=float).reshape(2)
        if self.polygon is None:
            r = p - self.center_xy_m
            n = float(np.hypot(r[0], r[1]))
            normal = r / n if n > 1e-9 else np.array([1.0, 0.0])
            return self.radius_m - n, normal
        a = self.polygon
        b = np.roll(a, -1, axis=0)
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
        near = a + t[:, None] * ab
        dist = np.hypot(*(p - near).T)
        k = int(np.argmin(dist))
        inside = self._contains(p)
        d = float(dist[k])
        if d < 1e-9:  # on the edge: its outward normal
            e = ab[k] / np.linalg.norm(ab[k])
            normal = np.array([e[1], -e[0]])
            if self._contains(p - 1e-6 * normal) is False:
                normal = -normal
            return 0.0, normal
        normal = (near[k] - p) / d if inside else (p - near[k]) / d
        return (d if inside else -d), normal

    def _contains(self, p) -> bool:
        a = self.polygon
        b = np.roll(a, -1, axis=0)
        cross = (a[:, 1] > p[1]) != (b[:, 1] > p[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            x = a[:, 0] + (p[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        return bool(np.count_nonzero(cross & (p[0] < x)) % 2)

    def limit(self, p_xy_m, v_xy_m_s) -> np.ndarray:
        """The allowed planar velocity (2,) m/s at position ``p_xy_m`` (see the class doc); a
        non-finite position or velocity allows no motion at all (zeros)."""
        v = np.asarray(v_xy_m_s, dtype=float).reshape(2)
        p = np.asarray(p_xy_m, dtype=float).reshape(2)
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(p))):
            self.clipped += 1
            return np.zeros(2)
        d, normal = self.inside_distance(p)
        out_speed = float(v @ normal)
        if d > 0:
            allowed = d / self.lookahead_s
            if out_speed <= allowed:
                return v
            self.clipped += 1
            return v - (out_speed - allowed) * normal
        inward = min(out_speed, 0.0) * normal  # outside: only the part back inwards
        if np.allclose(inward, v, atol=1e-12):
            return v
        self.clipped += 1
        return inward

    def limit_body(self, p_xy_m, yaw_rad: float, v_body_m_s) -> np.ndarray:
        """:meth:`limit` for a body-frame (vx, vy) m/s at heading ``yaw_rad``: (2,) body frame; a
        non-finite heading allows no motion (zeros: the direction of "outwards" is unknown)."""
        if not math.isfinite(yaw_rad):
            self.clipped += 1
            return np.zeros(2)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        vb = np.asarray(v_body_m_s, dtype=float).reshape(2)
        vw = np.array([c * vb[0] - s * vb[1], s * vb[0] + c * vb[1]])
        lw = self.limit(p_xy_m, vw)
        if np.array_equal(lw, vw):  # untouched by the fence: no rotation round trip (its last bits would read as a clip)
            return vb
        return np.array([c * lw[0] + s * lw[1], -s * lw[0] + c * lw[1]])


class EStop:
    """A latched emergency stop: :meth:`engage` (a key on the bridge's stdin, a message on the
    e-stop topic, or code) holds the robot until :meth:`release` is called explicitly; engaging
    again while engaged changes nothing. Thread-safe (listeners and the control thread share it).
    ``engagements`` counts the transitions to engaged; ``reason`` says what engaged it last."""

    def __init__(self, name: str = "go2"):
        self._lock = threading.Lock()
        self._engaged = False
        self.reason = ""
        self.engagements = 0
        self.name = name

    @property
    def engaged(self) -> bool:
        return self._engaged

    def engage(self, reason: str) -> bool:
        """Engage (latched); True when this call engaged it (it was released)."""
        with self._lock:
            if self._engaged:
                return False
            self._engaged = True
            self.reason = reason
            self.engagements += 1
        get_logger("aprebot.robot.go2").warning("estop_engaged", robot=self.name, reason=reason,
                                                action="stopping and holding until released")
        return True

    def release(self, reason: str = "released by the operator") -> bool:
        """Release; True when it was engaged."""
        with self._lock:
            if not self._engaged:
                return False
            self._engaged = False
        get_logger("aprebot.robot.go2").warning("estop_released", robot=self.name, reason=reason)
        return True
