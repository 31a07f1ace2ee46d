"""Physical constants and the control period, declared once for the runtime and every wing."""

from __future__ import annotations

__all__ = ["GRAVITY_M_S2", "CONTROL_PERIOD_S"]

#: Standard gravity (m/s², along −z of W).
GRAVITY_M_S2 = 9.81
#: The control period (s): the mission loop, the walking policy and the skill tables run at 50 Hz.
CONTROL_PERIOD_S = 0.02
