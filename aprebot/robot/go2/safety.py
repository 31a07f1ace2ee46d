"""The limits between the controller and a real Go2's legs, pure numpy (no DDS, no SDK): a speed
envelope (clip and slew), a geofence, and a latched e-stop.

The bridge (:mod:`aprebot.robot.go2.bridge`) applies them to every command it re-sends, in that
order: the envelope clips the body-frame command (vx, vy m/s, yaw rate rad/s) and limits how fast
it changes per control tick; the geofence then takes away the part of the motion that would
leave the allowed area (the odometry frame's x-y plane); the e-stop, while engaged, replaces
everything by a stop. A fence is a hard limit and comes after the slew: near the fence the
robot may brake harder than the envelope's acceleration.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from aprebot.core.log import get_logger

__all__ = ["SafetyError", "SpeedEnvelope", "Geofence", "EStop"]


class SafetyError(ValueError):
    """A safety limit is configured wrongly (names the ``go2.*`` key and value)."""


def _finite3(v) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(3)
    return np.where(np.isfinite(a), a, 0.0)  # a non-finite component is no motion, never a jump


@dataclass
class SpeedEnvelope:
    """Clip a body-frame command (vx, vy m/s, yaw rate rad/s) to the allowed speeds and limit its
    change per tick of ``dt_s`` (s) to ``max_accel_m_s2`` (on the (vx, vy) vector) and
    ``max_yaw_accel_rad_s2``. ``clipped`` counts commands the clip changed; :meth:`slew` keeps
    the last output as its state (:meth:`reset` to zero, e.g. after a stop)."""

    max_vx_forward_m_s: float
    max_vx_backward_m_s: float
    max_vy_m_s: float
    max_yaw_rate_rad_s: float
    max_accel_m_s2: float
    max_yaw_accel_rad_s2: float
    dt_s: float

    def __post_init__(self):
        for name in ("max_vx_forward_m_s", "max_vx_backward_m_s", "max_vy_m_s", "max_yaw_rate_rad_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise SafetyError(f"go2.{name} must be a number >= 0, got {v!r}")
        for name in ("max_accel_m_s2", "max_yaw_accel_rad_s2", "dt_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise SafetyError(f"go2.{name} must be a number > 0, got {v!r}")
        self.clipped = 0
        self._last = np.zeros(3)

    @classmethod
    def from_config(cls, g, dt_s: float) -> "SpeedEnvelope":
        """The envelope of the config's ``go2`` section at the control period ``dt_s`` (s)."""
        return cls(g.max_vx_forward_m_s, g.max_vx_backward_m_s, g.max_vy_m_s, g.max_yaw_rate_rad_s,
                   g.max_accel_m_s2, g.max_yaw_accel_rad_s2, dt_s)

    def clip(self, cmd) -> np.ndarray:
        """(3,) (vx, vy, yaw rate) inside the allowed speeds (non-finite components → 0)."""
        c = _finite3(cmd)
        out = np.array([np.clip(c[0], -self.max_vx_backward_m_s, self.max_vx_forward_m_s),
                        np.clip(c[1], -self.max_vy_m_s, self.max_vy_m_s),
                        np.clip(c[2], -self.max_yaw_rate_rad_s, self.max_yaw_rate_rad_s)])
        if not np.array_equal(out, c):
            self.clipped += 1
        return out

    def slew(self, target) -> np.ndarray:
        """One control tick towards ``target`` (3,): the (vx, vy) change at most max_accel·dt (its
        direction kept), the yaw rate's at most max_yaw_accel·dt; the result becomes the state."""
        t = _finite3(target)
        d = t[:2] - self._last[:2]
        step = self.max_accel_m_s2 * self.dt_s
        n = float(np.hypot(d[0], d[1]))
        if n > step:
            d = d * (step / n)
        dw = float(np.clip(t[2] - self._last[2], -self.max_yaw_accel_rad_s2 * self.dt_s,
                           self.max_yaw_accel_rad_s2 * self.dt_s))
        self._last = np.array([self._last[0] + d[0], self._last[1] + d[1], self._last[2] + dw])
        return self._last.copy()

    def reset(self, value=(0.0, 0.0, 0.0)) -> None:
        """Set the slew state (the robot stopped: the next command ramps up from rest)."""
        self._last = _finite3(value)

    @property
    def last(self) -> np.ndarray:
        """The last slewed command (3,)."""
        return self._last.copy()


class Geofence:
    """The area the robot may move in, in the odometry frame's x-y plane (m): a circle of
    ``radius_m`` around ``center_xy_m``, or a simple polygon ``polygon_xy_m`` (n ≥ 3, (n, 2)).

    :meth:`limit` takes a planar velocity in the same frame (m/s) at a position: inside, the
    velocity's component towards the nearest fence point is limited to (distance to the fence) /
    ``lookahead_s``, so the robot slows down and never crosses within one lookahead (motion
    along or away from the fence is untouched); outside (or on) the fence only motion back
    inwards is kept. ``clipped`` counts the velocities it changed."""

    def __init__(self, *, radius_m: float | None = None, center_xy_m=(0.0, 0.0), polygon_xy_m=None,
                 lookahead_s: float = 0.5):
        if not (math.isfinite(lookahead_s) and lookahead_s > 0):
            raise SafetyError(f"go2.geofence_lookahead_s must be > 0, got {lookahead_s!r}")
        self.lookahead_s = float(lookahead_s)
        self.clipped = 0
        self.polygon = None
        if polygon_xy_m is not None and len(polygon_xy_m):
            poly = np.asarray(polygon_xy_m, dtype=float)
            if poly.ndim == 1:
                if poly.size % 2:
                    raise SafetyError(f"go2.geofence_polygon_xy_m needs x, y pairs, got {poly.size} numbers")
                poly = poly.reshape(-1, 2)
            if poly.shape[0] < 3 or poly.shape[1] != 2 or not np.all(np.isfinite(poly)):
                raise SafetyError(f"go2.geofence_polygon_xy_m needs at least 3 finite (x, y) vertices, got "
                                  f"{poly.shape[0]}")
            area = 0.5 * float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
            if abs(area) < 1e-6:
                raise SafetyError("go2.geofence_polygon_xy_m encloses no area")
            self.polygon = poly
        else:
            if radius_m is None or not (math.isfinite(radius_m) and radius_m > 0):
                raise SafetyError(f"go2.geofence_radius_m must be > 0, got {radius_m!r}")
        self.radius_m = None if radius_m is None else float(radius_m)
        self.center_xy_m = np.asarray(center_xy_m, dtype=float).reshape(2)

    @classmethod
    def from_config(cls, g, center_xy_m) -> "Geofence":
        """The fence of the config's ``go2`` section; the circle is centred on ``center_xy_m``
        (the start position), a polygon is used as configured."""
        return cls(radius_m=g.geofence_radius_m, center_xy_m=center_xy_m,
                   polygon_xy_m=list(g.geofence_polygon_xy_m), lookahead_s=g.geofence_lookahead_s)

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
        """The allowed planar velocity (2,) m/s at position ``p_xy_m`` (see the class doc)."""
        v = np.asarray(v_xy_m_s, dtype=float).reshape(2)
        d, normal = self.inside_distance(p_xy_m)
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
        """:meth:`limit` for a body-frame (vx, vy) m/s at heading ``yaw_rad``: (2,) body frame."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        vb = np.asarray(v_body_m_s, dtype=float).reshape(2)
        vw = np.array([c * vb[0] - s * vb[1], s * vb[0] + c * vb[1]])
        lw = self.limit(p_xy_m, vw)
        if lw is vw:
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
