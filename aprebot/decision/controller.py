"""The decision core: a tree file and a config, ticked on perception frames into decisions.

``Controller.step(frame)`` writes the frame to the tree's blackboard (through the tree's
``ReadPerception`` adapter), ticks the tree once and returns a :class:`Decision`: the
saturated yaw rate and blended body-frame velocity for the locomotion stack, the evasive skill
to start (if the reflex asks for one), and the name of the dominant behaviour. Time comes from
the frames, never from the wall clock.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import py_trees

from aprebot.core import keys
from aprebot.core.log import get_logger
from aprebot.core.messages import BEHAVIOURS, Decision, Perception, TrackSet
from aprebot.decision.reflex import REFLEX_POLICIES
from aprebot.decision.tree.loader import LoadedTree, load_tree
from aprebot.decision.tree.registry import BuildContext

__all__ = ["Controller"]

_namespaces = itertools.count()
_PRIORITY = {name: i for i, name in enumerate(BEHAVIOURS)}
_NO_CELLS = np.zeros((0, 2))
_NO_CELLS.flags.writeable = False


def _defaults() -> dict:
    """The value every key holds at the start of a tick, before any node writes it.

    Resetting every key each tick means a branch that did not run leaves no stale state or
    command behind: commands default to a safe zero.
    """
    empty = TrackSet.empty()
    zero = np.zeros(2)
    zero.flags.writeable = False  # shared between ticks: nodes replace it, never write into it
    return {
        keys.TIME: 0.0,
        keys.ROBOT: None,
        keys.LIDAR_TRACKS: empty,
        keys.CAMERA_TRACKS: empty,
        keys.STATIC_XY: _NO_CELLS,
        keys.SKILL_ACTIVE: False,
        keys.SKILLS_AVAILABLE: True,
        keys.THREATS: None,
        keys.TARGET_CANDIDATE: None,
        keys.TARGET_ID: None,
        keys.TARGET: None,
        keys.YAW_REQUEST: 0.0,
        keys.YAW_RATE: 0.0,
        keys.BETA: 0.0,
        keys.NAV_CMD: zero,
        keys.REFLEX_CMD: zero,
        keys.V_CMD: zero,
        keys.REFLEX_SKILL: None,
        keys.REFLEX_PLAN: None,
    }


class Controller:
    """Run one behaviour tree over perception frames.

    ``tree`` is a tree file path (or an already :class:`LoadedTree` built with this
    controller's context via :meth:`context`); ``config`` a validated
    :class:`aprebot.config.Config`. Each controller has its own blackboard namespace.
    """

    def __init__(self, tree: str | Path, config, reflex_policies=None, namespace: str | None = None):
        self.config = config
        self.namespace = namespace or f"/aprebot/c{next(_namespaces)}"
        self._frame: Perception | None = None
        self.ctx = BuildContext(
            config=config,
            reflex_policies=dict(reflex_policies or REFLEX_POLICIES),
            perception=lambda: self._frame,
            namespace=self.namespace,
        )
        self.tree: LoadedTree = load_tree(tree, self.ctx)
        self.root = self.tree.root
        self._labelled = [n for n in self.root.iterate() if getattr(n, "LABEL", None)]
        self._storage = py_trees.blackboard.Blackboard.storage
        defaults = _defaults()
        self._abs = {k: f"{self.namespace}/{k}" for k in defaults}
        self._defaults = [(self._abs[k], v) for k, v in defaults.items()]
        self._reset()
        self._last_decision: tuple | None = None
        self._holding = False
        self._tree_name = Path(self.tree.path).name

    def _reset(self) -> None:
        # defaults are shared, never mutated: nodes replace values, they do not write into them
        storage = self._storage
        for k, v in self._defaults:
            storage[k] = v
        for node in self._labelled:
            node.engaged = False

    def read(self, key: str):
        """The current value of a blackboard key (for tests and tools)."""
        return self._storage[self._abs[key]]

    def step(self, frame: Perception) -> Decision:
        """Tick the tree once on ``frame``; return the decision (zero command if it cannot decide)."""
        self._frame = frame
        self._reset()
        self.root.tick_once()
        robot = self.read(keys.ROBOT)
        if robot is None:
            if not self._holding:
                get_logger("aprebot.decision").warning(
                    "holding_still", tree=self._tree_name, t=frame.t, reason="no valid robot state this tick"
                )
            self._holding = True
            return self._decide(Decision.hold_still(frame.t))
        self._holding = False
        table, target = self.read(keys.THREATS), self.read(keys.TARGET)
        behaviour = "scan"
        for node in self._labelled:
            if node.engaged and _PRIORITY[node.LABEL] > _PRIORITY[behaviour]:
                behaviour = node.LABEL
        return self._decide(Decision(
            frame.t,
            behaviour,
            None if target is None else target.id,
            0.0 if table is None else table.lidar_max,
            0.0 if target is None else target.threat,
            float(self.read(keys.BETA)),
            float(self.read(keys.YAW_RATE)),
            np.array(self.read(keys.V_CMD), dtype=float),
            self.read(keys.REFLEX_SKILL),
            self.read(keys.REFLEX_PLAN),
        ))

    def _decide(self, d: Decision) -> Decision:
        """``d``, logged when the behaviour or the target changes."""
        if (d.behaviour, d.target_id) != self._last_decision:
            get_logger("aprebot.decision").info(
                "decision", tree=self._tree_name, t=round(d.t, 4), behaviour=d.behaviour, target=d.target_id,
                threat=round(d.threat, 4), beta=round(d.beta, 4),
                previous=None if self._last_decision is None else self._last_decision[0],
            )
            self._last_decision = (d.behaviour, d.target_id)
        return d
