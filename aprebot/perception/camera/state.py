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

Motion per class (:class:`TrackMotion`): a ball in the air follows the ballistic model, gravity
known (:data:`~aprebot.core.physics.GRAVITY_M_S2` along −z of W), fitted by least squares to its
measurements since it last touched the ground (:class:`BallisticFit`; a bounce, seen or predicted
by the fit crossing the floor, restarts it from the contact point); a stick's tip a constant-velocity fit
(:class:`ConstantVelocityFit`); a person smoothed differencing (:class:`VelocityEstimator`).
Each fit gives, besides the state, the factors that turn the measurement covariance into the
covariance of its position and velocity (:class:`MotionFit`), which the fusion with the LiDAR
weighs.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from aprebot.core.physics import GRAVITY_M_S2
from aprebot.perception.camera.depth_segment import Segment
from aprebot.core.frames import CameraIntrinsics
from aprebot.core.transforms import Transform

__all__ = ["surface_offsets", "Measurement", "measure", "MotionFit", "VelocityEstimator", "BallisticFit",
           "ConstantVelocityFit", "TrackMotion", "line_fit"]

_DEFAULT_OFFSET = 0.5  # k for a label with no surface_offset entry
_LAUNCH_SEED_S = 0.1  # a ball's last ground measurement at most this long (s) before its first airborne one starts its arc
_MIN_AFTER_BOUNCE = 0.25  # a predicted bounce restarts the arc once the new point is this share of the frame gap past it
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


def surface_offsets(cs) -> dict[str, float]:
    """{label: k} from ``camera_state.surface_offset`` (``cs``: that section): the centre lies k·r
    behind the mean of the seen surface; ValueError naming a malformed entry."""
    return parse_label_values(cs.surface_offset, "camera_state.surface_offset")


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
            ground_z_m: float, cs, offsets: dict[str, float]) -> Measurement | None:
    """The 3-D measurement of the mask ``seg`` of an object labelled ``label``, seen at ``t_s`` by
    the camera at pose ``world_from_camera`` (W ← optical frame), or None when too few of its
    points (fewer than ``min_pixels``) stand ``ground_clear_m`` clear of the ground at
    ``ground_z_m`` (m, W). Settings: the ``camera_state`` section ``cs``, and its surface offsets
    by label, ``offsets`` (:func:`surface_offsets`)."""
    n = len(seg)
    idx = np.linspace(0, n - 1, cs.max_points).astype(np.int64) if n > cs.max_points else slice(None)
    pw = world_from_camera.apply(intrinsics.backproject(seg.u[idx], seg.v[idx], seg.z[idx]))
    pw = pw[pw[:, 2] > ground_z_m + cs.ground_clear_m]
    if pw.shape[0] < cs.min_pixels:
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

    k = offsets.get(label, _DEFAULT_OFFSET)
    pad = cs.radius_pad_m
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
            p[2] = ground_z_m + cs.human_reference_height_m
        else:
            top = float(np.quantile(pw[:, 2], 0.99)) if pw.shape[0] >= 10 else float(pw[:, 2].max())
            p[2] = ground_z_m + cs.human_reference_fraction * (top - ground_z_m)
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
            y = p[:, 2] + 0.5 * GRAVITY_M_S2 * t * t
            v[2] = float(tc @ (y - y.mean())) / denom
        return v

    def _tc(self) -> np.ndarray:
        t = np.fromiter(self._t, dtype=float)
        return t - t.mean()

    def slope_factor(self) -> float:
        """c_vv (1/s²): the velocity's covariance over one measurement's (inf with fewer than two)."""
        if len(self._t) < 2:
            return math.inf
        s = float(self._tc() @ self._tc())
        return 1.0 / s if s > 0 else math.inf

    def newest_slope_factor(self) -> float:
        """c_pv (s): the newest measurement's covariance with the velocity over one measurement's."""
        if len(self._t) < 2:
            return 0.0
        tc = self._tc()
        s = float(tc @ tc)
        return float(tc[-1] / s) if s > 0 else 0.0

    def clear(self) -> None:
        self._t.clear()
        self._p.clear()
        self._ballistic.clear()


@dataclass(frozen=True)
class MotionFit:
    """A track's motion at ``t_s`` (its newest measurement): position ``p`` (3,) m and velocity
    ``v`` (3,) m/s in W, ``ballistic`` when it extrapolates under gravity. ``c_pp``, ``c_pv``
    (s), ``c_vv`` (1/s²) scale the covariance Σ of one measurement into those of the state:
    cov(p) = c_pp·Σ, cov(p, v) = c_pv·Σ, cov(v) = c_vv·Σ (the measurements independent, each
    of covariance Σ); ``c_vv`` is inf while the velocity is unknown (a single measurement)."""

    t_s: float
    p: np.ndarray
    v: np.ndarray
    ballistic: bool = False
    c_pp: float = 1.0
    c_pv: float = 0.0
    c_vv: float = math.inf

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Position (3,) m, velocity (3,) m/s in W at ``t_s`` and the factors of their covariance
        (c_pp, c_vv) there."""
        dt = float(t_s) - self.t_s
        p = self.p + self.v * dt
        v = self.v.copy()
        if self.ballistic:
            p[2] -= 0.5 * GRAVITY_M_S2 * dt * dt
            v[2] -= GRAVITY_M_S2 * dt
        if math.isinf(self.c_vv):
            return p, v, (self.c_pp if dt == 0 else math.inf), math.inf
        return p, v, self.c_pp + 2 * self.c_pv * dt + self.c_vv * dt * dt, self.c_vv


def line_fit(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """Least squares y ≈ a + b·(t − t[-1]) on (n,) times (s) and (n, k) values: a (k,) at the
    newest time, b (k,) per s, and the factors of their covariance, c_aa, c_ab, c_bb
    ((AᵀA)⁻¹ of the design A = [1, τ]); b = 0, c_bb = inf from a single point."""
    tau = np.asarray(t, dtype=float) - float(t[-1])
    y = np.asarray(y, dtype=float).reshape(len(tau), -1)
    n = len(tau)
    if n < 2:
        return y[-1].copy(), np.zeros(y.shape[1]), 1.0, 0.0, math.inf
    s1, s2 = float(tau.sum()), float(tau @ tau)
    det = n * s2 - s1 * s1
    if det <= 1e-18:
        return y[-1].copy(), np.zeros(y.shape[1]), 1.0, 0.0, math.inf
    sy, sty = y.sum(axis=0), tau @ y
    a = (s2 * sy - s1 * sty) / det
    b = (n * sty - s1 * sy) / det
    return a, b, s2 / det, -s1 / det, n / det


class _Window:
    """Times (s) and positions (3,) m, W, of the last ``window_s`` (at least the newest two)."""

    def __init__(self, window_s: float):
        self.window_s = float(window_s)
        self.t: deque[float] = deque()
        self.p: deque[np.ndarray] = deque()

    def __len__(self) -> int:
        return len(self.t)

    def add(self, t_s: float, p) -> bool:
        if self.t and t_s <= self.t[-1]:
            return False
        self.t.append(float(t_s))
        self.p.append(np.asarray(p, dtype=float).copy())
        while len(self.t) > 2 and self.t[0] < t_s - self.window_s - 1e-9:
            self.t.popleft()
            self.p.popleft()
        return True

    def clear(self) -> None:
        self.t.clear()
        self.p.clear()

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.fromiter(self.t, dtype=float, count=len(self.t)), np.array(self.p)


class ConstantVelocityFit:
    """A stick's tip (or a ball rolling on the ground): the least-squares slope of the last
    ``window_s`` of positions (m, W) is the velocity; the position is the newest measurement."""

    def __init__(self, window_s: float):
        self.window = _Window(window_s)

    def __len__(self) -> int:
        return len(self.window)

    def add(self, t_s: float, p) -> None:
        self.window.add(t_s, p)

    def clear(self) -> None:
        self.window.clear()

    def fit(self, vertical: bool = True) -> MotionFit | None:
        """None before the first measurement; ``vertical`` False pins v_z to 0 (on the ground)."""
        if not len(self.window):
            return None
        t, p = self.window.arrays()
        _, b, _, _, c_bb = line_fit(t, p)
        if not vertical:
            b[2] = 0.0
        tau = t - t[-1]
        tc = tau - tau.mean()
        s = float(tc @ tc)
        # the newest point's own covariance with the slope: cov(y_n, b) = (τ_n − τ̄)/Σ(τ − τ̄)² · Σ
        c_pv = float(tc[-1] / s) if len(t) > 1 and s > 0 else 0.0
        return MotionFit(float(t[-1]), p[-1].copy(), b, False, 1.0, c_pv, c_bb)


class BallisticFit:
    """A ball: in the air, the least-squares fit of p(t) = p₀ + v₀·τ − ½·g·τ²·ẑ (τ = t − t_newest,
    g known) to its measurements since its last ground contact within ``window_s``; on the
    ground, a constant-velocity fit of its rolling (v_z = 0).

    The flight restarts when a measurement is on the ground (not ``airborne``), when the fit's
    arc would have taken the ball's bottom below the floor before the new measurement (a bounce
    between frames: the new flight starts from the contact point on the old arc, a point of both
    arcs, dropped once three real measurements follow it), and when a measurement lies farther
    than ``gate_m`` from the prediction (caught, deflected, another object)."""

    def __init__(self, window_s: float, gate_m: float = 0.4, ground_window_s: float = 0.2):
        self.window_s, self.gate_m = float(window_s), float(gate_m)
        self._t: list[float] = []
        self._p: list[np.ndarray] = []
        self._pseudo: list[bool] = []  # the contact point of a predicted bounce
        self.ground = ConstantVelocityFit(ground_window_s)
        self.airborne = False
        self.events = {"bounces": 0, "landings": 0, "restarts": 0}
        self._last_v = np.zeros(3)
        self._contact: tuple[float, np.ndarray] | None = None  # where the last flight met the floor (s; m, W)

    @staticmethod
    def _contact_of(f: "MotionFit", radius_m: float, ground_z_m: float | None) -> tuple[float, np.ndarray] | None:
        """Time (s) and centre (3,) m, W, at which the arc ``f`` brings the ball's bottom down to the
        floor after its newest point (or at it, when already there); None without an arc or a floor."""
        if ground_z_m is None or math.isinf(f.c_vv) or not f.ballistic:
            return None
        z0 = float(f.p[2]) - radius_m - ground_z_m
        vz = float(f.v[2])
        tc = (vz + math.sqrt(max(vz * vz + 2 * GRAVITY_M_S2 * max(z0, 0.0), 0.0))) / GRAVITY_M_S2
        p, _, _, _ = f.at(f.t_s + tc)
        p[2] = ground_z_m + radius_m
        return f.t_s + tc, p

    def __len__(self) -> int:
        return len(self._t) if self.airborne else len(self.ground)

    def _restart(self, seed: list[tuple[float, np.ndarray, bool]]) -> None:
        self._t = [s[0] for s in seed]
        self._p = [s[1] for s in seed]
        self._pseudo = [s[2] for s in seed]

    def add(self, t_s: float, p, airborne: bool, radius_m: float = 0.0, ground_z_m: float | None = None) -> str:
        """One measurement: time (s), centre (3,) m in W, whether it is clear of the ground, its
        radius (m) and the floor's height (m, W; None: bounces only when seen on the ground).
        Returns what happened: '' (continued), 'bounce', 'landed', 'restart' or 'launch'."""
        t_s = float(t_s)
        p = np.asarray(p, dtype=float).copy()
        newest = self._t[-1] if self.airborne and self._t else (self.ground.window.t[-1] if len(self.ground) else None)
        if newest is not None and t_s <= newest:
            return ""
        if not airborne:
            event = "landed" if self.airborne else ""
            if self.airborne:
                self.events["landings"] += 1
                f = self._fit_flight()
                self._last_v = f.v
                self._contact = self._contact_of(f, radius_m, ground_z_m)
                self.ground.clear()
            self.airborne = False
            self.ground.add(t_s, p)
            return event
        if not self.airborne:  # leaves the ground (or first seen in the air)
            g = self.ground.fit(vertical=False)
            seed = [(t_s, p, False)]
            if g is not None:
                self._last_v = g.v
                c = self._contact
                if c is not None and t_s - c[0] <= _LAUNCH_SEED_S and len(self.ground) <= 2:
                    seed.insert(0, (c[0], c[1], True))  # a bounce seen on the floor: the arcs meet at the contact
                elif t_s - g.t_s <= _LAUNCH_SEED_S:  # its last moment on the ground starts the arc
                    seed.insert(0, (g.t_s, g.p.copy(), False))
            self._contact = None
            self.airborne = True
            self.ground.clear()
            self._restart(seed)
            return "launch"
        if len(self._t) >= 2:
            f = self._fit_flight()
            dt = t_s - f.t_s
            pred, _, _, _ = f.at(t_s)
            contact = self._contact_of(f, radius_m, ground_z_m)
            # the arc met the floor before t_s; when just before it, the two points of the new arc would be
            # too close to give its velocity, so this one still joins the old arc and the next one restarts
            if (contact is not None and pred[2] - radius_m < ground_z_m and float(f.p[2]) - radius_m - ground_z_m > -0.05
                    and t_s - contact[0] >= _MIN_AFTER_BOUNCE * dt):
                self._last_v = f.v
                self._restart([(contact[0], contact[1], True), (t_s, p, False)])
                self.events["bounces"] += 1
                return "bounce"
            if float(np.linalg.norm(p - pred)) > self.gate_m:
                self._last_v = f.v
                self._restart([(t_s, p, False)])
                self.events["restarts"] += 1
                return "restart"
        self._t.append(t_s)
        self._p.append(p)
        self._pseudo.append(False)
        if self._pseudo[0] and sum(not q for q in self._pseudo) >= 3:
            del self._t[0], self._p[0], self._pseudo[0]
        while len(self._t) > 2 and self._t[0] < t_s - self.window_s - 1e-9:
            del self._t[0], self._p[0], self._pseudo[0]
        return ""

    def _fit_flight(self) -> MotionFit:
        t = np.asarray(self._t)
        p = np.array(self._p)
        tau = t - t[-1]
        y = p.copy()
        y[:, 2] += 0.5 * GRAVITY_M_S2 * tau * tau  # z + g τ²/2 is linear in τ
        a, b, c_aa, c_ab, c_bb = line_fit(t, y)
        if math.isinf(c_bb):  # one measurement: the position it gives, the velocity not known
            return MotionFit(float(t[-1]), p[-1].copy(), self._last_v.copy(), True, 1.0, 0.0, math.inf)
        return MotionFit(float(t[-1]), a, b, True, c_aa, c_ab, c_bb)

    def fit(self) -> MotionFit | None:
        """The flight's fit while in the air, the rolling fit on the ground; None before any."""
        if self.airborne and self._t:
            return self._fit_flight()
        g = self.ground.fit(vertical=False)
        if g is not None and math.isinf(g.c_vv):  # just landed: keep its horizontal velocity
            v = self._last_v.copy()
            v[2] = 0.0
            return MotionFit(g.t_s, g.p, v, False, 1.0, 0.0, math.inf)
        return g


class TrackMotion:
    """All three models fed with every measurement of a camera track; :meth:`fit` answers with the
    one of its class: ball → :class:`BallisticFit`, stick → :class:`ConstantVelocityFit`, a person
    or anything else → :class:`VelocityEstimator` (v_z = 0 for a person). Settings: the
    ``camera_state`` section ``cs`` (its ``*_window_s`` and ``ballistic_gate_m``)."""

    def __init__(self, cs):
        self.ball = BallisticFit(cs.ballistic_window_s, cs.ballistic_gate_m, cs.stick_window_s)
        self.stick = ConstantVelocityFit(cs.stick_window_s)
        self.person = VelocityEstimator(cs.velocity_window_s)
        self._last: tuple[float, np.ndarray] | None = None

    def add(self, t_s: float, p, airborne: bool = False, radius_m: float = 0.0, ground_z_m: float | None = None) -> None:
        self.ball.add(t_s, p, airborne, radius_m, ground_z_m)
        self.stick.add(t_s, p)
        self.person.add(t_s, p)
        self._last = (float(t_s), np.asarray(p, dtype=float).copy())

    def fit(self, label: str) -> MotionFit | None:
        if self._last is None:
            return None
        if label == "ball":
            return self.ball.fit()
        if label == "stick":
            return self.stick.fit()
        t, p = self._last
        v = self.person.velocity()
        if label == "human":
            v[2] = 0.0
        s = self.person.slope_factor()
        return MotionFit(t, p, v, False, 1.0, self.person.newest_slope_factor(), s)
