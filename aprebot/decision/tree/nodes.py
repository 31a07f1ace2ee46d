"""The built-in node types: importing this module registers every one of them in
:data:`aprebot.decision.tree.registry.REGISTRY` (composites, the leaves, the decorators)."""

from __future__ import annotations

import aprebot.decision.tree.behaviours  # noqa: F401  (the perception adapter, assessment, β schedules, five behaviours)
import aprebot.decision.tree.composites  # noqa: F401  (Sequence, Selector, Parallel, Inverter)
import aprebot.decision.tree.decorators  # noqa: F401  (hysteresis, yaw saturation, yielding, β blending)
from aprebot.decision.tree.registry import REGISTRY

__all__ = ["REGISTRY"]
