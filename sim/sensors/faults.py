"""Sensor faults injected in the simulator's sensor path (``aprebot run/eval --faults SPEC``).

A :class:`FaultSpec` is parsed from text such as
``lidar_drop=0.2,camera_drop=0.2,latency_s=0.1,noise_scale=2,odom_drift_m_s=0.02,camera_blackout_s=2``
(any subset; the empty text is no fault). :class:`FaultInjector` applies one to one trial's
:class:`aprebot_sim.backend.SimRobot`, between its sensors and what the controller reads, so the
controller (``aprebot``) never knows a fault is there:

- ``lidar_drop`` / ``camera_drop``: each LiDAR / RGB-D frame is lost with this probability.
- ``latency_s``: every LiDAR frame, RGB-D frame and odometry sample reaches the controller this
  many seconds (of sim time) after it was produced, with its original stamp (a queue released by
  sim time; what is still queued when the trial ends is never delivered). Until the first delayed
  odometry is released the controller keeps the one measured when the trial started, so its age
  grows to ``latency_s``. The odometry is then always ``latency_s`` old: above
  ``mission.stale_odometry_s`` (0.1 s by default) the mission holds the robot still throughout
  (at exactly that limit it runs: the mission's check allows for the clock's float rounding).
- ``noise_scale``: every sensor noise σ is multiplied by this: the LiDAR's range noise, the depth
  noise coefficient, the odometry's position, velocity, yaw and gyro noise. Losses (the LiDAR's
  per-return dropout, the depth holes) are not noise and stay as configured.
- ``odom_drift_m_s``: the odometry position drifts at this speed (m/s), horizontally, in a
  direction drawn once per trial: p_xy += speed · t · (cos h, sin h) at stamp t (s of trial time),
  a slow bias like a LIO's. The velocity, yaw and rates are not affected (a LIO's local velocity
  estimate stays unbiased while its position walks away).
- ``camera_blackout_s``: the camera delivers no frame for this long, once per trial, timed on the
  primary obstacle's scripted approach: from max(0, t_aim − 2·B) for B seconds, with t_aim the
  time the primary reaches its aim point (its closest pass by the robot's start), so the camera
  is blind while the obstacle closes in from 2·B to B seconds out — where the controller's
  engage and retreat decisions fall for the default tree and a few-second blackout — and sees
  again for the last B seconds. The window depends on the trial only, never on what the
  controller does, so every method meets the same blackout on the same trial. A primary with no
  aim time (a static one) gets a start drawn uniformly in [0, duration − B].

Every random draw comes from streams seeded from the trial seed, one per fault, independent of
the sensors' own noise streams: a trial with the same seed and spec sees the same faults, and
adding one fault to a spec leaves the draws of the others unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

from aprebot_sim.world.spec_text import SpecText, parse_pairs

__all__ = ["FaultSpec", "FaultSpecError", "FAULT_KEYS", "FaultInjector", "blackout_window_s", "NOISE_ATTRS", "Delay"]


class FaultSpecError(ValueError):
    """A fault spec that cannot be used: one line naming the key or value."""


#: Each key's allowed range: (low, high, high included?); low is always included.
_RANGES = {
    "lidar_drop": (0.0, 1.0, False),
    "camera_drop": (0.0, 1.0, False),
    "latency_s": (0.0, 1.0, True),
    "noise_scale": (0.0, 20.0, True),
    "odom_drift_m_s": (0.0, 1.0, True),
    "camera_blackout_s": (0.0, 60.0, True),
}


def _allowed(key: str) -> str:
    lo, hi, hi_in = _RANGES[key]
    return f"{lo:g} <= {key} {'<=' if hi_in else '<'} {hi:g}"


@dataclass(frozen=True)
class FaultSpec(SpecText):
    """The faults of a trial (defaults: none). ``lidar_drop``, ``camera_drop``: probability a
    frame is lost, [0, 1); ``latency_s``: delivery delay (s), [0, 1]; ``noise_scale``: factor on
    every sensor noise σ, [0, 20]; ``odom_drift_m_s``: odometry position drift speed (m/s),
    [0, 1]; ``camera_blackout_s``: one camera blackout (s), [0, 60]. Out-of-range or non-finite
    values raise :class:`FaultSpecError`."""

    lidar_drop: float = 0.0
    camera_drop: float = 0.0
    latency_s: float = 0.0
    noise_scale: float = 1.0
    odom_drift_m_s: float = 0.0
    camera_blackout_s: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise FaultSpecError(f"--faults: {f.name}={v!r} is not a number (allowed: {_allowed(f.name)})")
            lo, hi, hi_in = _RANGES[f.name]
            if not math.isfinite(v) or v < lo or v > hi or (v == hi and not hi_in):
                raise FaultSpecError(f"--faults: {f.name}={v:g} is out of range (allowed: {_allowed(f.name)})")
            object.__setattr__(self, f.name, float(v))

    @staticmethod
    def parse(text: str) -> "FaultSpec":
        """The spec of ``KEY=VALUE[,KEY=VALUE...]`` (blank: no faults). Unknown keys, a missing
        '=', a key given twice, a value that is not a finite number or is out of its range each
        raise :class:`FaultSpecError` with one line naming the key and value."""
        return FaultSpec(**parse_pairs(text, FAULT_KEYS, _allowed, FaultSpecError, "--faults", noun="fault"))

    def __bool__(self) -> bool:
        return bool(self.changed())


FAULT_KEYS = tuple(f.name for f in fields(FaultSpec))

#: The noise σ attributes :meth:`FaultInjector.scale_noise` multiplies, on whichever sensor has
#: them: OdometryModel (position m, velocity m/s, yaw rad, gyro rad/s), Mid360 (range m),
#: RGBDCamera (depth σ = k·z², 1/m). Each sensor reads them at every measurement.
NOISE_ATTRS = ("pos_noise_m", "vel_noise_m_s", "yaw_noise_rad", "gyro_noise_rad_s",
               "range_noise_m", "depth_noise_coeff")

_EPS_S = 1e-9  # sim time accumulates in float: a release due at t + 1e-15 is due at t
_STREAMS = ("lidar_drop", "camera_drop", "odom_drift", "blackout")
_SEED_TAG = 0xFA0175  # keeps the fault streams apart from the sensors' (seeded seed·7919 + k)


def blackout_window_s(trial, blackout_s: float, rng: np.random.Generator) -> tuple[float, float]:
    """The camera blackout ``(start, end)`` in s of trial time for ``trial``: from
    max(0, t_aim − 2·blackout_s), t_aim the primary obstacle's ``aim_time_s`` (when it reaches its
    aim point, its closest pass by the robot's start); a primary without one gets a start drawn
    from ``rng`` uniformly in [0, max(0, duration_s − blackout_s)]."""
    try:
        aim = float(trial.primary.aim_time_s)
    except (AttributeError, KeyError, TypeError, ValueError):
        aim = math.nan
    if math.isfinite(aim):
        start = max(0.0, aim - 2.0 * blackout_s)
    else:
        start = float(rng.uniform(0.0, max(0.0, float(trial.duration_s) - blackout_s)))
    return start, start + blackout_s


class Delay:
    """Items released ``delay_s`` of sim time after they were produced, oldest first (a latency
    queue: these faults' ``latency_s``, and the robot's own sensor latencies of
    :mod:`aprebot_sim.world.dynamics`)."""

    def __init__(self, delay_s: float):
        self.delay_s = delay_s
        self._queue: deque = deque()

    def __call__(self, item, t_s: float, stamp_s: float | None = None):
        """Push ``item`` (None: nothing new) produced at ``stamp_s`` (default ``t_s``, now); the
        latest item due by ``t_s`` (None if none is): several due at once leave only the newest,
        as a driver's latest-message buffer does."""
        if self.delay_s <= 0.0:
            return item
        if item is not None:
            self._queue.append(((t_s if stamp_s is None else stamp_s) + self.delay_s, item))
        out = None
        while self._queue and self._queue[0][0] <= t_s + _EPS_S:
            out = self._queue.popleft()[1]
        return out


class FaultInjector:
    """One trial's faults between a SimRobot's sensors and the controller (see the module text).

    Each control tick, the robot passes what each sensor produced at sim time ``t_s`` (a frame or
    None, the odometry sample) through :meth:`lidar`, :meth:`rgbd` and :meth:`odometry` and hands
    the controller what they return; :meth:`scale_noise` scales a sensor's noise once when it is
    built. ``spec`` None (or a spec with nothing changed) passes everything through untouched.
    :meth:`stats` counts what the faults did."""

    def __init__(self, spec, trial, *, seed: int):
        if spec is None or isinstance(spec, str):
            spec = FaultSpec.parse(spec or "")
        if not isinstance(spec, FaultSpec):
            raise TypeError(f"faults: expected a FaultSpec, its text or None, found {type(spec).__name__}")
        self.spec = spec
        children = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, _SEED_TAG]).spawn(len(_STREAMS))
        rngs = {name: np.random.default_rng(c) for name, c in zip(_STREAMS, children)}
        self._rng_lidar, self._rng_camera = rngs["lidar_drop"], rngs["camera_drop"]
        heading = float(rngs["odom_drift"].uniform(-math.pi, math.pi))
        #: The odometry drift velocity (2,) m/s in W (zero without ``odom_drift_m_s``).
        self.drift_velocity_m_s = spec.odom_drift_m_s * np.array([math.cos(heading), math.sin(heading)])
        #: The camera blackout (start, end) s of trial time, or None.
        self.blackout_s = (blackout_window_s(trial, spec.camera_blackout_s, rngs["blackout"])
                           if spec.camera_blackout_s > 0.0 else None)
        self._lidar_queue: deque = deque()  # (due s, frame) of lidar_frames
        self._rgbd_delay = Delay(spec.latency_s)
        self._odom_delay = Delay(spec.latency_s)
        self._counts = {"lidar_frames_dropped": 0, "rgbd_frames_dropped": 0, "rgbd_frames_blacked_out": 0}
        self._last_drift_m = 0.0

    def scale_noise(self, sensor):
        """Multiply the sensor's noise σ attributes (:data:`NOISE_ATTRS`) by ``noise_scale``;
        returns the sensor."""
        k = self.spec.noise_scale
        if k != 1.0:
            names = [n for n in NOISE_ATTRS if hasattr(sensor, n)]
            if not names:
                raise TypeError(f"faults: {type(sensor).__name__} has no noise σ to scale (looked for "
                                f"{', '.join(NOISE_ATTRS)})")
            for n in names:
                setattr(sensor, n, float(getattr(sensor, n)) * k)
        return sensor

    def lidar_frames(self, frames: list, t_s: float) -> list:
        """The LiDAR frames the controller receives by ``t_s`` given the sensor's new ``frames``
        (oldest first, completed by ``t_s``): each may be dropped; with latency each arrives
        ``latency_s`` after ``t_s``, and none is lost to a newer one (a point-cloud driver queues
        them; several due at once all come)."""
        kept = []
        for frame in frames:
            if self.spec.lidar_drop > 0.0 and self._rng_lidar.random() < self.spec.lidar_drop:
                self._counts["lidar_frames_dropped"] += 1
                continue
            kept.append(frame)
        if self.spec.latency_s <= 0.0:
            return kept
        queue = self._lidar_queue
        queue.extend((t_s + self.spec.latency_s, f) for f in kept)
        out = []
        while queue and queue[0][0] <= t_s + _EPS_S:
            out.append(queue.popleft()[1])
        return out

    def rgbd(self, frame, t_s: float):
        """The RGB-D frame the controller receives at ``t_s`` given the camera's new ``frame``
        (produced at ``t_s``: a frame produced inside the blackout is lost)."""
        if frame is not None:
            b = self.blackout_s
            if b is not None and b[0] - _EPS_S <= t_s < b[1] - _EPS_S:
                self._counts["rgbd_frames_blacked_out"] += 1
                frame = None
            elif self.spec.camera_drop > 0.0 and self._rng_camera.random() < self.spec.camera_drop:
                self._counts["rgbd_frames_dropped"] += 1
                frame = None
        return self._rgbd_delay(frame, t_s)

    def odometry(self, odom, t_s: float):
        """The odometry the controller receives at ``t_s`` given the sample measured then (``odom``
        None: none new) (None: none is due yet; the controller keeps the last one). The drift is
        added at the sample's own stamp."""
        if odom is not None and self.spec.odom_drift_m_s > 0.0:
            offset = float(odom.t_s) * self.drift_velocity_m_s
            p = np.array(odom.p, dtype=float)
            p[:2] += offset
            odom = dataclasses.replace(odom, p=p)
            self._last_drift_m = float(np.hypot(*offset))
        return self._odom_delay(odom, t_s)

    def stats(self) -> dict:
        """What the faults did so far: frames lost per sensor (``lidar_frames_dropped``,
        ``rgbd_frames_dropped``), camera frames lost to the blackout (``rgbd_frames_blacked_out``),
        the blackout's window (``camera_blackout_start_s``, ``camera_blackout_end_s``, s of trial
        time) and the odometry's drift at its last sample (``odom_drift_m``, m) when those faults
        are on."""
        out = dict(self._counts)
        if self.blackout_s is not None:
            out["camera_blackout_start_s"] = round(self.blackout_s[0], 3)
            out["camera_blackout_end_s"] = round(self.blackout_s[1], 3)  # > 0: kept where a 0 start is not
        if self.spec.odom_drift_m_s > 0.0:
            out["odom_drift_m"] = round(self._last_drift_m, 4)
        return out
