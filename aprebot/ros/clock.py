"""Sensor time → host time: the offset between a sensor's clock and the controller's.

A sensor stamps its data with its own clock: a MID-360 without PTP/gPTP sync counts from power-on,
a RealSense from its hardware clock. The controller compares those stamps with odometry and its
own tick, so it needs them in host time. :class:`ClockOffset` estimates offset = host − sensor
from (sensor_stamp_s, host_receive_s) pairs by the one-way minimum-delay filter: each sample is
host_receive − sensor_stamp = offset + transport delay, and the delay is only ever positive, so
the minimum over a sliding window is the least-delayed sample and converges on offset + d_min
(the smallest latency: well under 1 ms over the MID-360's Ethernet, a few ms over the RealSense's
USB). A mean would carry the mean latency and its jitter; the window lets the estimate follow the
sensor oscillator's drift (tens of ppm: a few µs per window). A clock reset or driver restart
shows as a step in the samples: a sample below the estimate by more than ``jump_threshold_s``
(it would need a negative delay), a sensor or host stamp that runs back by more than that, or
``confirm_samples`` samples in a row above it (a lasting step up, not a latency spike) drop the
window, log a warning and re-estimate from the new samples.

The alternative is to let the driver stamp in host time: livox_ros_driver2 stamps with the host
clock (at packet arrival) whenever the LiDAR has no PTP/gPTP/GPS sync, and realsense-ros with
``global_time_enabled`` (its default) maps the camera's hardware clock onto the host clock
itself. Which to use:

- Host stamps from the driver: the simplest, already comparable with the controller's clock; they
  include the driver's receive delay and its jitter (a Livox host stamp is taken when the packet
  arrives). Use them as they are (feeding them here would only measure the delay driver →
  controller, a useful diagnostic).
- A PTP/gPTP-synced LiDAR whose master is the host (or shares the host's clock): the sensor
  stamps are host time to µs; nothing to do.
- Sensor clock stamps otherwise (PTP to another master, GPS time, ``global_time_enabled`` off, a
  recording made on another machine): map them with :class:`ClockOffset`, one per sensor stream,
  fed with the host time each message arrived.

Times in s.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from aprebot.core.log import get_logger

__all__ = ["ClockOffset"]


class ClockOffset:
    """Offset host − sensor (s) of one sensor stream, from (sensor stamp, host receive time)
    pairs: the minimum over the last ``window_s`` s of host time, re-estimated after a jump
    (see the module docstring). ``name`` labels its log events."""

    def __init__(self, window_s: float = 2.0, jump_threshold_s: float = 0.1, confirm_samples: int = 5,
                 name: str = "sensor"):
        if not (math.isfinite(window_s) and window_s > 0):
            raise ValueError(f"ClockOffset: window_s {window_s} must be > 0")
        if not (math.isfinite(jump_threshold_s) and jump_threshold_s > 0):
            raise ValueError(f"ClockOffset: jump_threshold_s {jump_threshold_s} must be > 0")
        if int(confirm_samples) < 1:
            raise ValueError(f"ClockOffset: confirm_samples {confirm_samples} must be ≥ 1")
        self.window_s = float(window_s)
        self.jump_threshold_s = float(jump_threshold_s)
        self.confirm_samples = int(confirm_samples)
        self.name = name
        self.jumps = 0          #: clock jumps detected (each re-estimated the offset)
        self.bad_samples = 0    #: non-finite pairs ignored
        self._samples: deque[tuple[float, float]] = deque()  # (host_s, host − sensor) in the window
        self._minima: deque[tuple[float, float]] = deque()   # the window's ascending minima (sliding minimum)
        self._high: list[tuple[float, float, float]] = []    # consecutive samples above the estimate + threshold
        self._last: tuple[float, float] | None = None        # the latest (sensor_s, host_s)
        self._newest: float | None = None                     # the latest host time in the window
        self._log = get_logger("aprebot.ros.clock")

    @property
    def ready(self) -> bool:
        """True once a sample has been taken."""
        return bool(self._minima)

    @property
    def offset_s(self) -> float:
        """The estimate of host − sensor (s); NaN before the first sample."""
        return self._minima[0][1] if self._minima else math.nan

    @property
    def jitter(self) -> float:
        """Standard deviation (s) of the transport delay over the window: how far a single
        host receive time strays; 0 with fewer than two samples."""
        if len(self._samples) < 2:
            return 0.0
        return float(np.std([raw for _, raw in self._samples]))

    def to_host(self, sensor_s: float) -> float:
        """A sensor stamp (s) → host time (s)."""
        if not self._minima:
            raise RuntimeError(f"ClockOffset({self.name}): no samples yet, call update() with a "
                               f"(sensor stamp, host receive time) pair first")
        return float(sensor_s) + self.offset_s

    def update(self, sensor_stamp_s: float, host_receive_s: float) -> float:
        """Take one pair (the sensor stamp of a message and the host time it arrived); returns the
        offset estimate (s). A non-finite pair is ignored (logged once)."""
        sensor, host = float(sensor_stamp_s), float(host_receive_s)
        if not (math.isfinite(sensor) and math.isfinite(host)):
            if not self.bad_samples:
                self._log.warning("clock_sample_not_finite", clock=self.name, sensor_stamp_s=sensor,
                                  host_receive_s=host, action="ignored (logged once)")
            self.bad_samples += 1
            return self.offset_s
        raw = host - sensor
        last, self._last = self._last, (sensor, host)
        if not self._minima:
            self._add(host, raw)
            return self.offset_s
        thr, offset = self.jump_threshold_s, self.offset_s
        reason = None
        if last is not None and sensor < last[0] - thr:
            reason = f"sensor time ran back {last[0] - sensor:.3f} s"
        elif last is not None and host < last[1] - thr:
            reason = f"host time ran back {last[1] - host:.3f} s"
        elif raw < offset - thr:
            reason = f"a sample {offset - raw:.3f} s below the offset (a negative delay)"
        if reason is not None:
            self._relock([(sensor, host, raw)], reason)
            return self.offset_s
        if raw > offset + thr:
            self._high.append((sensor, host, raw))
            if len(self._high) >= self.confirm_samples:
                self._relock(self._high, f"{len(self._high)} samples in a row {raw - offset:.3f} s above the offset")
                return self.offset_s
        else:
            self._high = []
        self._add(host, raw)
        return self.offset_s

    def _add(self, host: float, raw: float) -> None:
        self._samples.append((host, raw))
        while self._minima and self._minima[-1][1] >= raw:
            self._minima.pop()
        self._minima.append((host, raw))
        self._newest = host if self._newest is None else max(self._newest, host)
        newest = self._newest
        while len(self._samples) > 1 and self._samples[0][0] < newest - self.window_s:
            self._samples.popleft()
        while len(self._minima) > 1 and self._minima[0][0] < newest - self.window_s:
            self._minima.popleft()

    def _relock(self, samples, reason: str) -> None:
        old = self.offset_s
        self._samples.clear()
        self._minima.clear()
        self._high = []
        self._newest = None
        for _, host, raw in samples:
            self._add(host, raw)
        self.jumps += 1
        self._log.warning("clock_jump", clock=self.name, reason=reason, old_offset_s=round(old, 6),
                          new_offset_s=round(self.offset_s, 6), action="offset re-estimated from the new samples")
