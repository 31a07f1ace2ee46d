"""The turn-direction latch: a target straight behind the robot is turned to one way, not dithered at.

The short way round to a bearing error e = wrap(φ − ψ) ∈ (−π, π] flips sign when e crosses ±π,
so track noise on a target straight behind (+179°, −179°, ...) would command +max, −max, ...
yaw rate in turn. Once a turn has taken a direction, :class:`TurnLatch` keeps it while the error
is within ``latch_rad`` of ±π on the other side: it returns the error measured the latched way
round (|e| up to π + ``latch_rad``). An error clearly on the other side (|e| ≤ π − ``latch_rad``)
turns the short way again. The latch forgets its direction when the target changes or is lost.
"""

from __future__ import annotations

import math

from aprebot.config.params import Param

__all__ = ["TurnLatch", "TURN_LATCH"]

_TWO_PI = 2.0 * math.pi


class TurnLatch:
    """Hysteresis on the sign of a bearing error (rad) near ±π; ``latch_rad`` 0 turns it off."""

    def __init__(self, latch_rad: float):
        if not 0.0 <= latch_rad < math.pi:
            raise ValueError(f"turn latch must be in [0, π) rad, got {latch_rad}")
        self.latch_rad = float(latch_rad)
        self.reset()

    def reset(self) -> None:
        """Forget the turn direction (no target, or a new activation)."""
        self.target_id: int | None = None
        self.sign = 0  # +1 CCW, -1 CW, 0 none yet

    def error(self, target_id: int, err_rad: float) -> float:
        """The bearing error to turn by, rad: ``err_rad`` (wrapped to (−π, π]) or, within the
        latch band on the side opposite the direction taken, the same bearing the latched way."""
        if target_id != self.target_id:
            self.target_id, self.sign = target_id, 0
        if self.sign * err_rad < 0.0 and abs(err_rad) > math.pi - self.latch_rad:
            err_rad += self.sign * _TWO_PI
        if err_rad > 0.0:
            self.sign = 1
        elif err_rad < 0.0:
            self.sign = -1
        return err_rad


#: The ``turn_latch_rad`` parameter of the heading leaves (Reorient, Track).
TURN_LATCH = Param("turn_latch_rad", float, unit="rad", lo=0.0, hi=1.5, config="reorient.turn_latch_rad",
                   description="turn-direction latch near ±π: keep the direction taken while the bearing "
                               "error is within this of ±π on the other side (0: off)")
