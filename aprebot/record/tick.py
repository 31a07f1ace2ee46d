"""One control tick as a recording holds it: the tick record's description and its version.

A recording's ``/aprebot/tick`` message (:mod:`aprebot.record.writer`; the ROS 2 message
``aprebot_msgs/msg/Tick``, :mod:`aprebot.record.tick_msg`) is the ``record`` of the mission's
:class:`~aprebot.robot.tick.MissionTick`: :func:`describe_tick`'s JSON object (its layout is in
:mod:`aprebot.robot.tick`), built once per tick by the mission loop and read by the recorder and
the live views as it is. :data:`TICK_FORMAT` is the version of that layout a recording carries;
:func:`tree_text` renders a record's ``tree`` entry as the indented text py_trees prints.
"""

from __future__ import annotations

from aprebot.robot.tick import describe_tick, tree_snapshot

__all__ = ["describe_tick", "tree_snapshot", "tree_text", "TICK_FORMAT"]

#: Version of the tick object's layout and encoding (recorded in the file's metadata; 2: the
#: target's measured state; 3: ``/aprebot/tick`` is the ROS 2 message ``aprebot_msgs/msg/Tick``
#: in CDR, :mod:`aprebot.record.tick_msg`; before, JSON).
TICK_FORMAT = 3

_MARK = {"SUCCESS": "✓", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}


def tree_text(snapshot: dict | None) -> str:
    """A tree snapshot as indented text, one node a line: ``[✓] name (Type)``."""
    if not snapshot:
        return ""
    return "\n".join(f"{'    ' * d}[{_MARK.get(st, '?')}] {name} ({typ})" for d, name, typ, st in snapshot["nodes"])
