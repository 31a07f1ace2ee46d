"""Perception sources: sensor frames and odometry in, one :class:`aprebot.messages.Perception` out.

A source is built by name (``--perception MODE``) through :data:`MODES`. Every source has the
same ``update(t_s, odometry, lidar, rgbd)`` call; the mission loop calls it once per control
tick with whatever frames arrived (None when none did).
"""

from aprebot.perception.base import MODES, PerceptionSource, build_perception, odometry_to_state

__all__ = ["MODES", "PerceptionSource", "build_perception", "odometry_to_state"]
