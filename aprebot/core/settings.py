"""Config section of the core: the structured decision log (:mod:`aprebot.core.log`)."""

from __future__ import annotations

from aprebot.config.params import Param
from aprebot.config.schema import register_section

register_section(
    "logging",
    "structured decision log (structlog)",
    [
        Param("level", str, "warning", "-", "lowest level written to the decision log",
              choices=("debug", "info", "warning", "error")),
        Param("json", bool, False, "-", "JSON lines instead of key=value text"),
    ],
)

# The robot, sensor, simulator and mission sections register themselves on import.
