"""Scripted obstacles: walking humans, thrown balls, poked sticks, the people who hold them
(:class:`Thrower`) and static boxes.

World frame W, z up, SI units (m, s, m/s, rad). Every obstacle is a rigid body whose pose the
world sets each physics substep: position ``state(t_s)[0]`` (its reference point, m) and
orientation ``quat(t_s)`` (w, x, y, z). Its geoms (``shape``) are given in that body frame,
whose origin is the reference point, with MuJoCo's size conventions (see :class:`Geom`).
Motion is analytic and cheap (called at 400 Hz per obstacle); nothing here imports mujoco.

Clearance for metrics: ``surface_distance_m(t_s, point)`` = ‖point − closest_point‖ −
``radius_m``, where ``closest_point`` lies on the obstacle's core (a person's vertical axis, a
stick's shaft axis, a ball's centre, a box's solid volume with ``radius_m`` = 0).
"""

from __future__ import annotations

import abc
import bisect
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from aprebot.core.physics import GRAVITY_M_S2
from aprebot.core.transforms import yaw_to_quat

__all__ = [
    "G_M_S2", "GEOM_TYPES", "KINDS", "ROLES", "Geom", "SpeedProfile",
    "Obstacle", "Human", "Ball", "Stick", "Thrower", "Static",
    "THROWER_BALL_SINK_M", "THROWER_HAND_M",
]

G_M_S2 = GRAVITY_M_S2  #: gravity, m/s² (along −z of W)
GEOM_TYPES = {"sphere": 1, "capsule": 2, "box": 3}  #: geom type -> number of size values
KINDS = ("human", "ball", "stick", "static")
ROLES = ("threat", "distractor", "clutter")

_IDENTITY = (1.0, 0.0, 0.0, 0.0)
_Z_TO_X = (math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0)  # rotates a geom's z axis onto body x
_BALL_REST_VZ_M_S = 0.05  # a bounce slower than this ends the bouncing: the ball then rolls
#: A held ball's surface sinks this far (m) into its thrower's body capsule (its centre
#: ``radius + ball radius − this`` from the thrower's axis): the two form one LiDAR cluster.
THROWER_BALL_SINK_M = 0.03
#: A stick holder's hand (the shaft's back end) lies this far (m) beyond its body's surface.
THROWER_HAND_M = 0.03


def _vec(values, n: int, name: str) -> tuple[float, ...]:
    """``values`` as a tuple of ``n`` finite floats, or ValueError naming ``name``."""
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {n} numbers, found {values!r}") from None
    if len(out) != n or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name}: expected {n} finite numbers, found {values!r}")
    return out


def _positive(value: float, name: str, allow_zero: bool = False) -> None:
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name}: expected a {'non-negative' if allow_zero else 'positive'} "
                         f"number, found {value!r}")


def _unit_xy(a: tuple[float, float], b: tuple[float, float], what: str):
    """Unit vector from ``a`` to ``b`` (xy, m) and their distance; they must differ."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    d = math.hypot(dx, dy)
    if d < 1e-9:
        raise ValueError(f"{what}: the start and the aim point coincide")
    return dx / d, dy / d, d


def _person_shape(o, what: str) -> tuple["Geom", ...]:
    """Check a standing person's capsule (``height_m``, ``radius_m``, ``pelvis_height_m``, m) and
    return its geom in the body frame, whose origin is on the axis at pelvis height."""
    _positive(o.height_m, f"{what} height_m")
    if o.height_m <= 2 * o.radius_m:
        raise ValueError(f"{what} height_m {o.height_m} must exceed twice radius_m {o.radius_m}")
    if not 0 < o.pelvis_height_m < o.height_m:
        raise ValueError(f"{what} pelvis_height_m must lie in (0, height_m), found {o.pelvis_height_m}")
    half = 0.5 * o.height_m - o.radius_m
    return (Geom("capsule", (o.radius_m, half), (0.0, 0.0, 0.5 * o.height_m - o.pelvis_height_m), rgba=o.rgba),)


def _axis_point(o, x_m: float, y_m: float, point) -> np.ndarray:
    """The point of a person's vertical axis at (x, y) m (W) nearest to ``point`` (3,) m."""
    z = min(max(float(point[2]), o.radius_m), o.height_m - o.radius_m)
    return np.array([x_m, y_m, z])


@dataclass(frozen=True)
class Geom:
    """One geom in the obstacle's body frame, with MuJoCo's size conventions.

    ``type`` "sphere": ``size`` = (radius,); "capsule": (radius, half-length of the cylindrical
    part), its axis along the geom's local z; "box": half-extents (x, y, z). ``pos`` (m) and
    ``quat`` (w, x, y, z) place the geom in the body frame; ``rgba`` in [0, 1].
    """

    type: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = _IDENTITY
    rgba: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 1.0)

    def __post_init__(self):
        if self.type not in GEOM_TYPES:
            raise ValueError(f"geom type must be one of {', '.join(GEOM_TYPES)}, found {self.type!r}")
        size = _vec(self.size, GEOM_TYPES[self.type], f"{self.type} size")
        if any(s <= 0 for s in size):
            raise ValueError(f"{self.type} size must be positive, found {size}")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "pos", _vec(self.pos, 3, "geom pos"))
        object.__setattr__(self, "quat", _vec(self.quat, 4, "geom quat"))
        object.__setattr__(self, "rgba", _vec(self.rgba, 4, "geom rgba"))


@dataclass(frozen=True)
class SpeedProfile:
    """Path speed as a sum of smooth steps: v(t) = Σ dv_i·h((t − t_i)/τ_i), m/s.

    ``steps`` holds (t_i s, dv_i m/s, τ_i s); h is a raised-cosine ramp from 0 to 1 over one τ
    (a plain step when τ = 0). ``distance`` is the exact integral of ``speed`` from −∞, m.
    """

    steps: tuple[tuple[float, float, float], ...]

    def speed(self, t_s: float) -> float:
        v = 0.0
        for t0, dv, tau in self.steps:
            if t_s <= t0:
                continue
            x = (t_s - t0) / tau if tau > 0 else 1.0
            v += dv if x >= 1.0 else dv * 0.5 * (1.0 - math.cos(math.pi * x))
        return v

    def distance(self, t_s: float) -> float:
        s = 0.0
        for t0, dv, tau in self.steps:
            if t_s <= t0:
                continue
            if tau <= 0:
                s += dv * (t_s - t0)
                continue
            x = (t_s - t0) / tau
            if x >= 1.0:
                s += dv * tau * (x - 0.5)
            else:
                s += dv * tau * (0.5 * x - math.sin(math.pi * x) / (2 * math.pi))
        return s

    def time_at(self, distance_m: float) -> float:
        """First time the travelled distance reaches ``distance_m`` (speed must stay ≥ 0), s."""
        if not self.steps:
            raise ValueError("an empty speed profile never moves")
        lo = min(t0 for t0, _, _ in self.steps)
        end = max(t0 + tau for t0, _, tau in self.steps)
        if distance_m <= 0:
            return lo
        s_end = self.distance(end)
        if s_end < distance_m:
            v_final = sum(dv for _, dv, _ in self.steps)
            if v_final <= 0:
                raise ValueError(f"the profile stops after {s_end:.3f} m, before {distance_m:.3f} m")
            return end + (distance_m - s_end) / v_final
        hi = end
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if self.distance(mid) >= distance_m:
                hi = mid
            else:
                lo = mid
        return hi


@dataclass(kw_only=True, eq=False)
class Obstacle(abc.ABC):
    """A scripted obstacle with integer ``id`` (unique in a trial, from 1) and ``role``.

    ``kind`` is "human", "ball", "stick" or "static"; ``shape`` its geoms in the body frame;
    ``radius_m`` its effective radius (m) around ``closest_point`` for metrics and threat;
    ``dynamic`` is False for obstacles that never move (build them as static bodies).
    """

    id: int
    role: str = "threat"
    radius_m: float = 0.1
    kind: str = field(init=False, default="")
    dynamic: bool = field(init=False, default=True)
    shape: tuple[Geom, ...] = field(init=False, default=(), repr=False)

    def _check_common(self) -> None:
        if isinstance(self.id, bool) or not isinstance(self.id, int) or self.id < 1:
            raise ValueError(f"obstacle id must be an integer >= 1, found {self.id!r}")
        if self.role not in ROLES:
            raise ValueError(f"obstacle {self.id}: role must be one of {', '.join(ROLES)}, "
                             f"found {self.role!r}")
        _positive(self.radius_m, f"obstacle {self.id}: radius_m", allow_zero=True)

    @abc.abstractmethod
    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference point p (3,) m and its velocity v (3,) m/s in W at time ``t_s``."""

    def quat(self, t_s: float) -> np.ndarray:
        """Body orientation (w, x, y, z) in W at time ``t_s``."""
        return np.array(_IDENTITY)

    @abc.abstractmethod
    def closest_point(self, t_s: float, point) -> np.ndarray:
        """The point of the obstacle's core (3,) m in W nearest to ``point`` (3,) m."""

    def surface_distance_m(self, t_s: float, point) -> float:
        """Distance from ``point`` (3,) m to the obstacle's surface, ‖point − core‖ − radius_m."""
        p = np.asarray(point, dtype=float)
        return float(np.linalg.norm(p - self.closest_point(t_s, p))) - self.radius_m

    def to_json(self) -> dict:
        """The obstacle's parameters as plain JSON data (geoms left out)."""
        out = {}
        for f in dataclasses.fields(self):
            if f.name == "shape":
                continue
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


@dataclass(kw_only=True, eq=False)
class Human(Obstacle):
    """A person: a vertical capsule ``height_m`` tall of radius ``radius_m``, standing on z = 0.

    Stands at ``start_xy_m`` facing the aim until ``start_s``, then walks in a straight line
    through ``aim_xy_m`` and on, reaching ``speed_m_s`` over ``ramp_s``; when ``accel_s`` is set
    it speeds up to ``speed2_m_s`` over ``accel_ramp_s`` (smooth raised-cosine ramps). The
    reference point is on its axis at ``pelvis_height_m``; the body x axis faces the walk.

    A pause (``pause_s`` > 0): it slows down over ``ramp_s`` so as to stand still exactly
    ``pause_at_m`` along its path from the start, stands there ``pause_s``, then walks on at
    ``resume_speed_m_s`` (default ``speed_m_s``; faster is a lunge) reached over
    ``resume_ramp_s`` (default ``ramp_s``). A pause excludes ``accel_s`` (the walk-on is the
    change of speed), and ``pause_at_m`` must leave room to reach full speed first
    (≥ ``speed_m_s``·``ramp_s``). :attr:`pause_window_s` is when it stands.
    """

    start_xy_m: tuple[float, float]
    aim_xy_m: tuple[float, float]
    speed_m_s: float
    start_s: float = 0.0
    accel_s: float | None = None
    speed2_m_s: float | None = None
    height_m: float = 1.7
    radius_m: float = 0.25
    pelvis_height_m: float = 0.9
    ramp_s: float = 0.4
    accel_ramp_s: float = 0.3
    pause_at_m: float | None = None
    pause_s: float = 0.0
    resume_speed_m_s: float | None = None
    resume_ramp_s: float | None = None
    rgba: tuple[float, float, float, float] = (0.25, 0.35, 0.75, 1.0)

    def __post_init__(self):
        self._check_common()
        self.kind = "human"
        self.start_xy_m = _vec(self.start_xy_m, 2, "human start_xy_m")
        self.aim_xy_m = _vec(self.aim_xy_m, 2, "human aim_xy_m")
        _positive(self.speed_m_s, "human speed_m_s")
        _positive(self.ramp_s, "human ramp_s", allow_zero=True)
        _positive(self.accel_ramp_s, "human accel_ramp_s", allow_zero=True)
        self.shape = _person_shape(self, "human")
        self._dx, self._dy, self.path_to_aim_m = _unit_xy(self.start_xy_m, self.aim_xy_m, "human")
        steps = [(float(self.start_s), float(self.speed_m_s), float(self.ramp_s))]
        if (self.accel_s is None) != (self.speed2_m_s is None):
            raise ValueError("human: accel_s and speed2_m_s go together (both or neither)")
        if self.accel_s is not None:
            _positive(self.speed2_m_s, "human speed2_m_s", allow_zero=True)
            if self.accel_s < self.start_s:
                raise ValueError(f"human accel_s {self.accel_s} is before start_s {self.start_s}")
            steps.append((float(self.accel_s), float(self.speed2_m_s - self.speed_m_s),
                          float(self.accel_ramp_s)))
        self.pause_window_s: tuple[float, float] | None = None
        steps += self._pause_steps(steps[0])
        self.profile = SpeedProfile(tuple(steps))
        self._quat = yaw_to_quat(math.atan2(self._dy, self._dx))

    def _pause_steps(self, walk: tuple[float, float, float]) -> list[tuple[float, float, float]]:
        """The speed steps of the pause (stop, walk on); none without one. Sets pause_window_s."""
        _positive(self.pause_s, "human pause_s", allow_zero=True)
        if self.pause_s == 0:
            return []
        if self.accel_s is not None:
            raise ValueError("human: a pause and accel_s exclude each other (the walk-on after the "
                             "pause takes resume_speed_m_s)")
        if self.pause_at_m is None:
            raise ValueError("human: pause_s > 0 needs pause_at_m (where along the path it stops)")
        v, tau = float(self.speed_m_s), float(self.ramp_s)
        at = float(self.pause_at_m)
        if not math.isfinite(at) or at < v * tau:
            raise ValueError(f"human pause_at_m {self.pause_at_m!r}: must be >= speed_m_s * ramp_s = "
                             f"{v * tau:.3f} m (full speed is reached before it slows down)")
        v2 = v if self.resume_speed_m_s is None else float(self.resume_speed_m_s)
        tau2 = tau if self.resume_ramp_s is None else float(self.resume_ramp_s)
        _positive(v2, "human resume_speed_m_s")
        _positive(tau2, "human resume_ramp_s", allow_zero=True)
        # a raised-cosine stop from v over tau covers v*tau/2: start slowing that far before it
        t_slow = SpeedProfile((walk,)).time_at(at - 0.5 * v * tau)
        t_stop = t_slow + tau
        t_go = t_stop + float(self.pause_s)
        self.pause_window_s = (t_stop, t_go)
        return [(t_slow, -v, tau), (t_go, v2, tau2)]

    @property
    def aim_time_s(self) -> float:
        """When the walker reaches its aim point (the path's closest point to the robot), s."""
        return self.profile.time_at(self.path_to_aim_m)

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        s, v = self.profile.distance(t_s), self.profile.speed(t_s)
        p = np.array([self.start_xy_m[0] + s * self._dx, self.start_xy_m[1] + s * self._dy,
                      self.pelvis_height_m])
        return p, np.array([v * self._dx, v * self._dy, 0.0])

    def quat(self, t_s: float) -> np.ndarray:
        return self._quat.copy()

    def closest_point(self, t_s: float, point) -> np.ndarray:
        s = self.profile.distance(t_s)
        return _axis_point(self, self.start_xy_m[0] + s * self._dx, self.start_xy_m[1] + s * self._dy, point)


@dataclass(kw_only=True, eq=False)
class Ball(Obstacle):
    """A thrown ball: a sphere of ``radius_m`` whose centre is the reference point.

    Held still at ``start_m`` (in a :class:`Thrower`'s hand) until ``start_s`` (:attr:`release_s`),
    then ballistic (g = 9.81 m/s²) with the launch velocity that carries it horizontally at
    ``speed_m_s`` through ``aim_m`` (centre position, its z the aim height). It bounces on the floor (centre at z = ``radius_m``) with vertical
    ``restitution`` and keeps its horizontal velocity (no friction); once a bounce is slower
    than 0.05 m/s it rolls on at z = ``radius_m``.
    """

    start_m: tuple[float, float, float]
    aim_m: tuple[float, float, float]
    speed_m_s: float
    start_s: float = 0.0
    radius_m: float = 0.11
    restitution: float = 0.6
    rgba: tuple[float, float, float, float] = (0.95, 0.45, 0.1, 1.0)

    def __post_init__(self):
        self._check_common()
        self.kind = "ball"
        self.start_m = _vec(self.start_m, 3, "ball start_m")
        self.aim_m = _vec(self.aim_m, 3, "ball aim_m")
        _positive(self.speed_m_s, "ball speed_m_s")
        _positive(self.radius_m, "ball radius_m")
        if not 0 <= self.restitution < 1:
            raise ValueError(f"ball restitution must lie in [0, 1), found {self.restitution}")
        r = self.radius_m
        if self.start_m[2] < r or self.aim_m[2] < r:
            raise ValueError(f"ball launch and aim heights must be >= its radius {r} m, found "
                             f"{self.start_m[2]} and {self.aim_m[2]}")
        self._dx, self._dy, d = _unit_xy(self.start_m[:2], self.aim_m[:2], "ball")
        self.flight_to_aim_s = d / self.speed_m_s
        T = self.flight_to_aim_s
        vz0 = (self.aim_m[2] - self.start_m[2] + 0.5 * G_M_S2 * T * T) / T
        self.launch_velocity_m_s = (self.speed_m_s * self._dx, self.speed_m_s * self._dy, vz0)
        # Flight segments (t_k s, z_k m, vz_k m/s) from launch and each bounce, then rolling.
        self._t, self._z, self._vz = [], [], []
        t, z, vz = float(self.start_s), self.start_m[2], vz0
        for _ in range(200):
            self._t.append(t)
            self._z.append(z)
            self._vz.append(vz)
            tau = (vz + math.sqrt(vz * vz + 2 * G_M_S2 * max(z - r, 0.0))) / G_M_S2
            t, z, vz = t + tau, r, self.restitution * (G_M_S2 * tau - vz)
            if vz < _BALL_REST_VZ_M_S:
                break
        self.roll_s = t  # from here on the ball rolls at z = radius_m
        self.shape = (Geom("sphere", (r,), rgba=self.rgba),)

    @property
    def release_s(self) -> float:
        """When the ball leaves the thrower's hand (``start_s``), s."""
        return float(self.start_s)

    @property
    def bounce_times_s(self) -> tuple[float, ...]:
        """When the ball hits the floor, s (the last one starts the rolling)."""
        return (*self._t[1:], self.roll_s)

    @property
    def aim_time_s(self) -> float:
        """When the ball's centre passes the aim point, s."""
        return self.start_s + self.flight_to_aim_s

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        if t_s <= self.start_s:
            return np.array(self.start_m), np.zeros(3)
        th = t_s - self.start_s
        vx, vy = self.speed_m_s * self._dx, self.speed_m_s * self._dy
        x, y = self.start_m[0] + vx * th, self.start_m[1] + vy * th
        if t_s >= self.roll_s:
            return np.array([x, y, self.radius_m]), np.array([vx, vy, 0.0])
        k = bisect.bisect_right(self._t, t_s) - 1
        tau = t_s - self._t[k]
        z = self._z[k] + self._vz[k] * tau - 0.5 * G_M_S2 * tau * tau
        return np.array([x, y, max(z, self.radius_m)]), np.array([vx, vy, self._vz[k] - G_M_S2 * tau])

    def closest_point(self, t_s: float, point) -> np.ndarray:
        return self.state(t_s)[0]


@dataclass(kw_only=True, eq=False)
class Stick(Obstacle):
    """A pole held horizontally and poked: a capsule shaft ``length_m`` long of ``radius_m``.

    The reference point is the tip (the front end of the shaft's axis). It waits at
    ``start_xy_m`` (z = ``height_m``, its back end in a :class:`Thrower`'s hand) until ``start_s``
    (:attr:`release_s`), then moves toward ``aim_xy_m`` at ``speed_m_s`` and stops ``stroke_m``
    past it (raised-cosine ramps of ``ramp_s`` at both ends); with ``retract`` it holds
    ``hold_s`` and pulls back to the start. The shaft trails the tip along the poke direction,
    which is the body x axis.
    """

    start_xy_m: tuple[float, float]
    aim_xy_m: tuple[float, float]
    height_m: float
    speed_m_s: float
    stroke_m: float = 0.3
    start_s: float = 0.0
    retract: bool = False
    hold_s: float = 0.5
    length_m: float = 1.2
    radius_m: float = 0.02
    ramp_s: float = 0.15
    rgba: tuple[float, float, float, float] = (0.55, 0.35, 0.15, 1.0)

    def __post_init__(self):
        self._check_common()
        self.kind = "stick"
        self.start_xy_m = _vec(self.start_xy_m, 2, "stick start_xy_m")
        self.aim_xy_m = _vec(self.aim_xy_m, 2, "stick aim_xy_m")
        _positive(self.speed_m_s, "stick speed_m_s")
        _positive(self.length_m, "stick length_m")
        _positive(self.radius_m, "stick radius_m")
        _positive(self.stroke_m, "stick stroke_m", allow_zero=True)
        _positive(self.hold_s, "stick hold_s", allow_zero=True)
        _positive(self.ramp_s, "stick ramp_s", allow_zero=True)
        if self.height_m < self.radius_m:
            raise ValueError(f"stick height_m must be >= its radius, found {self.height_m}")
        self._dx, self._dy, d = _unit_xy(self.start_xy_m, self.aim_xy_m, "stick")
        self.path_to_aim_m = d
        self.travel_m = d + self.stroke_m
        v, tau, t0 = float(self.speed_m_s), float(self.ramp_s), float(self.start_s)
        steps = [(t0, v, tau), (t0 + self.travel_m / v, -v, tau)]
        self.stop_s = t0 + self.travel_m / v + tau  # the tip rests at full stroke from here
        if self.retract:
            back = self.stop_s + self.hold_s
            steps += [(back, -v, tau), (back + self.travel_m / v, v, tau)]
        self.profile = SpeedProfile(tuple(steps))
        self._quat = yaw_to_quat(math.atan2(self._dy, self._dx))
        self.shape = (Geom("capsule", (self.radius_m, 0.5 * self.length_m),
                           (-0.5 * self.length_m, 0.0, 0.0), _Z_TO_X, self.rgba),)

    @property
    def release_s(self) -> float:
        """When the poke starts (``start_s``; the holder's hand stays where it stood), s."""
        return float(self.start_s)

    @property
    def aim_time_s(self) -> float:
        """When the tip passes the aim point, s."""
        return SpeedProfile(self.profile.steps[:2]).time_at(self.path_to_aim_m)

    def tip(self, t_s: float) -> np.ndarray:
        """The tip (the reference point) at ``t_s`` s, (3,) m in W."""
        s = self.profile.distance(t_s)
        return np.array([self.start_xy_m[0] + s * self._dx, self.start_xy_m[1] + s * self._dy,
                         self.height_m])

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        v = self.profile.speed(t_s)
        return self.tip(t_s), np.array([v * self._dx, v * self._dy, 0.0])

    def quat(self, t_s: float) -> np.ndarray:
        return self._quat.copy()

    def closest_point(self, t_s: float, point) -> np.ndarray:
        tip = self.tip(t_s)
        u = np.array([self._dx, self._dy, 0.0])
        along = float(np.dot(np.asarray(point, dtype=float) - tip, u))
        return tip + u * min(0.0, max(-self.length_m, along))


@dataclass(kw_only=True, eq=False)
class Thrower(Obstacle):
    """A person standing still for the whole trial, holding the ball or stick ``holds_id``.

    A vertical capsule ``height_m`` tall of radius ``radius_m`` standing on z = 0, like
    :class:`Human`: the reference point is on its axis at ``pelvis_height_m`` above ``xy_m``
    (m, W), the body x axis faces the throw (``yaw_rad``, W). It never moves (velocity 0) and
    is no threat, so its role is "distractor"; it is still a mocap body (``dynamic``) like the
    other people. :meth:`holding` places it behind a :class:`Ball` or :class:`Stick`.
    """

    xy_m: tuple[float, float]
    yaw_rad: float
    holds_id: int
    role: str = "distractor"
    height_m: float = 1.7
    radius_m: float = 0.25
    pelvis_height_m: float = 0.9
    rgba: tuple[float, float, float, float] = (0.25, 0.35, 0.75, 1.0)

    def __post_init__(self):
        self._check_common()
        self.kind = "human"
        self.xy_m = _vec(self.xy_m, 2, "thrower xy_m")
        self.yaw_rad = _vec((self.yaw_rad,), 1, "thrower yaw_rad")[0]
        if isinstance(self.holds_id, bool) or not isinstance(self.holds_id, int) or self.holds_id < 1:
            raise ValueError(f"thrower {self.id}: holds_id must be an obstacle id >= 1, found {self.holds_id!r}")
        if self.holds_id == self.id:
            raise ValueError(f"thrower {self.id}: cannot hold itself")
        _positive(self.radius_m, "thrower radius_m")
        self.shape = _person_shape(self, "thrower")
        self._p = np.array([self.xy_m[0], self.xy_m[1], self.pelvis_height_m])
        self._quat = yaw_to_quat(self.yaw_rad)

    @classmethod
    def holding(cls, held: "Ball | Stick", oid: int, **kw) -> "Thrower":
        """The person holding ``held`` until its release, with id ``oid`` (``kw``: other fields).

        With u the horizontal unit vector of the throw (start toward aim, W): for a ball, the axis
        stands ``radius_m + ball radius − THROWER_BALL_SINK_M`` (0.33 m for the defaults) behind
        its start along −u; for a stick, ``length_m + radius_m + THROWER_HAND_M`` (1.48 m for
        the defaults) behind the tip's start, the hand at the shaft's back end. It faces u.
        """
        r = float(kw.get("radius_m", cls.radius_m))
        if isinstance(held, Ball):
            start, aim = held.start_m[:2], held.aim_m[:2]
            back = r + held.radius_m - THROWER_BALL_SINK_M
        elif isinstance(held, Stick):
            start, aim = held.start_xy_m, held.aim_xy_m
            back = held.length_m + r + THROWER_HAND_M
        else:
            raise TypeError(f"a thrower holds a Ball or a Stick, found {type(held).__name__}")
        ux, uy, _ = _unit_xy(start, aim, f"thrower of obstacle {held.id}")
        return cls(id=oid, holds_id=held.id, xy_m=(start[0] - back * ux, start[1] - back * uy),
                   yaw_rad=math.atan2(uy, ux), **kw)

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        return self._p.copy(), np.zeros(3)

    def quat(self, t_s: float) -> np.ndarray:
        return self._quat.copy()

    def closest_point(self, t_s: float, point) -> np.ndarray:
        return _axis_point(self, self.xy_m[0], self.xy_m[1], point)


@dataclass(kw_only=True, eq=False)
class Static(Obstacle):
    """A box that never moves: centre ``center_m``, full extents ``size_m`` (x, y, z) in its own
    frame, turned by ``yaw_rad`` about z. ``closest_point`` is the nearest point of the solid
    box, so ``radius_m`` is 0."""

    center_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    yaw_rad: float = 0.0
    role: str = "clutter"
    radius_m: float = 0.0
    rgba: tuple[float, float, float, float] = (0.55, 0.55, 0.5, 1.0)

    def __post_init__(self):
        self._check_common()
        self.kind = "static"
        self.dynamic = False
        self.center_m = _vec(self.center_m, 3, "static center_m")
        self.size_m = _vec(self.size_m, 3, "static size_m")
        if any(s <= 0 for s in self.size_m):
            raise ValueError(f"static size_m must be positive, found {self.size_m}")
        self._c, self._s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        self.shape = (Geom("box", tuple(0.5 * s for s in self.size_m), rgba=self.rgba),)

    def state(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.center_m), np.zeros(3)

    def quat(self, t_s: float) -> np.ndarray:
        return yaw_to_quat(self.yaw_rad)

    def cells_xy(self, cell_m: float) -> np.ndarray:
        """(n, 2) centres (m, W) of the cells of a world-fixed grid of ``cell_m`` (cell (i, j)
        spans [i·cell, (i+1)·cell) × [j·cell, (j+1)·cell), its centre at (i + ½, j + ½)·cell,
        as the LiDAR's static map) that the box's footprint covers, sorted by x, then y.

        The footprint is sampled on a lattice of at most cell/4 (its edges included), so a cell
        it only grazes by less than that may be left out; a thin wall covers its whole length."""
        _positive(cell_m, "cells_xy cell_m")
        step = 0.25 * cell_m
        axes = [np.linspace(-0.5 * s, 0.5 * s, max(2, int(math.ceil(s / step)) + 1)) for s in self.size_m[:2]]
        lx, ly = (a.reshape(-1) for a in np.meshgrid(*axes, indexing="ij"))
        x = self.center_m[0] + self._c * lx - self._s * ly
        y = self.center_m[1] + self._s * lx + self._c * ly
        ij = np.unique(np.floor(np.column_stack([x, y]) / cell_m).astype(np.int64), axis=0)
        return (ij + 0.5) * cell_m

    def closest_point(self, t_s: float, point) -> np.ndarray:
        dx, dy, dz = (float(point[i]) - self.center_m[i] for i in range(3))
        lx, ly = self._c * dx + self._s * dy, -self._s * dx + self._c * dy
        hx, hy, hz = (0.5 * s for s in self.size_m)
        lx, ly, dz = min(max(lx, -hx), hx), min(max(ly, -hy), hy), min(max(dz, -hz), hz)
        return np.array([self.center_m[0] + self._c * lx - self._s * ly,
                         self.center_m[1] + self._s * lx + self._c * ly, self.center_m[2] + dz])
