"""The speed envelope: the body-frame velocity commands the robot is allowed, declared once
(config section ``envelope``) for every backend, pure numpy.

The simulated Go2 (:mod:`aprebot_sim.world.locomotion`, through :func:`aprebot_sim.backend.locomotion_settings`)
and the real Go2's bridge (:mod:`aprebot.robot.go2.bridge`) both clip a command (vx, vy m/s,
yaw rate rad/s, body frame) to these speeds and limit its change per control tick with these
accelerations, so a result measured in simulation is what the robot is allowed to do.

The values are what this project's walking policy is shown to track in the simulator
(``aprebot bench locomotion``; ``aprebot_sim.world.locomotion``'s doc: vx −1.3…1.5 m/s, vy saturating near
1.05 m/s, ω_z 2.5 rad/s, falls beyond) with the slew the Go2's sport-mode driver applies (2.5 and
2.0 m/s², 5 rad/s²). A tighter envelope for a first bring-up on a real robot is an overlay
(``config/bringup.yaml``); the simulator then runs under the same limits, so
``aprebot eval --config config/bringup.yaml`` says what the robot can do with them.

The slew is per axis (vx, vy, yaw rate), as the simulator's locomotion stack has always applied
it: each component moves towards its target by at most ``max_accel·dt`` per tick.
"""

from __future__ import annotations

import math
import numpy as np

__all__ = ["EnvelopeError", "SpeedEnvelope"]


class EnvelopeError(ValueError):
    """An envelope limit is configured wrongly (names the ``envelope.*`` key and value)."""


def _finite3(v) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(3)
    return np.where(np.isfinite(a), a, 0.0)  # a non-finite component is no motion, never a jump


class SpeedEnvelope:
    """Clip a body-frame command (vx, vy m/s, yaw rate rad/s) to the allowed speeds of ``limits``
    (the ``envelope`` settings, ``config.envelope``) and limit the change of each component per
    tick of ``dt_s`` (s) to ``max_accel_x_m_s2``, ``max_accel_y_m_s2`` and
    ``max_yaw_accel_rad_s2`` times ``dt_s``. ``clipped`` counts commands the clip changed;
    :meth:`slew` keeps the last output as its state (:meth:`reset` to zero, e.g. after a stop)."""

    def __init__(self, limits, dt_s: float):
        for name in ("max_vx_forward_m_s", "max_vx_backward_m_s", "max_vy_m_s", "max_yaw_rate_rad_s"):
            v = getattr(limits, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise EnvelopeError(f"envelope.{name} must be a number >= 0, got {v!r}")
        for name, v in [(k, getattr(limits, k)) for k in ("max_accel_x_m_s2", "max_accel_y_m_s2",
                                                            "max_yaw_accel_rad_s2")] + [("dt_s", dt_s)]:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise EnvelopeError(f"envelope.{name} must be a number > 0, got {v!r}")
        self.limits = limits
        self.dt_s = dt_s
        self.clipped = 0
        self._last = np.zeros(3)

    @property
    def command_min(self) -> tuple[float, float, float]:
        """The most negative allowed (vx, vy, yaw rate)."""
        e = self.limits
        return (-float(e.max_vx_backward_m_s), -float(e.max_vy_m_s), -float(e.max_yaw_rate_rad_s))

    @property
    def command_max(self) -> tuple[float, float, float]:
        """The largest allowed (vx, vy, yaw rate)."""
        e = self.limits
        return (float(e.max_vx_forward_m_s), float(e.max_vy_m_s), float(e.max_yaw_rate_rad_s))

    @property
    def slew_per_tick(self) -> tuple[float, float, float]:
        """The most each of (vx m/s, vy m/s, yaw rate rad/s) changes in one tick of ``dt_s``."""
        e = self.limits
        return (e.max_accel_x_m_s2 * self.dt_s, e.max_accel_y_m_s2 * self.dt_s, e.max_yaw_accel_rad_s2 * self.dt_s)

    def contains(self, cmd, tol: float = 1e-9) -> bool:
        """Whether ``cmd`` (3,) is finite and inside the allowed speeds (within ``tol``)."""
        c = np.asarray(cmd, dtype=float).reshape(3)
        lo, hi = self.command_min, self.command_max
        return bool(np.all(np.isfinite(c)) and all(lo[i] - tol <= c[i] <= hi[i] + tol for i in range(3)))

    def clip(self, cmd) -> np.ndarray:
        """(3,) (vx, vy, yaw rate) inside the allowed speeds (non-finite components → 0)."""
        c = _finite3(cmd)
        lo, hi = self.command_min, self.command_max
        out = np.array([min(max(float(c[i]), lo[i]), hi[i]) for i in range(3)])
        if not np.array_equal(out, c):
            self.clipped += 1
        return out

    def slew(self, target) -> np.ndarray:
        """One control tick towards ``target`` (3,): each component changes by at most its
        ``slew_per_tick``; the result becomes the state."""
        t = _finite3(target)
        steps = self.slew_per_tick
        out = [0.0, 0.0, 0.0]
        for i in range(3):
            prev = float(self._last[i])
            out[i] = prev + min(max(float(t[i]) - prev, -steps[i]), steps[i])
        self._last = np.array(out)
        return self._last.copy()

    def reset(self, value=(0.0, 0.0, 0.0)) -> None:
        """Set the slew state (the robot stopped: the next command ramps up from rest)."""
        self._last = _finite3(value)

    @property
    def last(self) -> np.ndarray:
        """The last slewed command (3,)."""
        return self._last.copy()
