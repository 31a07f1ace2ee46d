"""Closing the Unitree SDK's DDS channels (``unitree_sdk2py.core.channel`` ChannelSubscriber and
ChannelPublisher) without a deadlock.

The SDK's ``Close()`` drops its reference to the cyclonedds entity and leaves the deletion to
Python's reference counting. When a message is being delivered at that moment, the listener
callback (running on the DDS thread that delivers it, the writer's own for a local writer) holds
the last reference, and the entity is deleted from inside its own callback: ``dds_delete`` waits
for that callback to finish, which never happens. The delivering thread then hangs, holding the
participant's locks, and the next DDS call of the process hangs behind it (a stress test opening
and closing a subscriber under a 2 kHz writer hung within 50 closes).

:func:`close_channel` first detaches the entity's listener (``set_listener(None)`` returns once
no callback of it runs; ctypes releases the GIL meanwhile, so a callback waiting for it can end),
then closes, so the deletion runs here, in the closing thread."""

from __future__ import annotations

from aprebot.core.log import get_logger

__all__ = ["close_channel"]

_log = get_logger("aprebot.robot.go2")

#: Where the SDK (unitree_sdk2py 1.0.3, pinned) keeps the cyclonedds entity of each end: its
#: private attributes, name-mangled (class → channel → reader/writer → entity).
_ENTITY_PATH = {
    "ChannelSubscriber": ("_ChannelSubscriber__channel", "_Channel__reader", "_Reader__reader"),
    "ChannelPublisher": ("_ChannelPublisher__channel", "_Channel__writer", "_Writer__writer"),
}


def _entity(end):
    """(the cyclonedds entity behind an SDK channel end or None, its state: "open", "idle" (never
    opened), "closed" or "unknown" (not the SDK layout known))."""
    path = _ENTITY_PATH.get(type(end).__name__)
    if path is None or not hasattr(end, path[0]):
        return None, "unknown"
    obj = getattr(getattr(end, path[0]), path[1], None)
    if obj is None:
        return None, "unknown"
    if not hasattr(obj, path[2]):  # the SDK's Close() deletes the attribute
        return None, "closed"
    entity = getattr(obj, path[2])
    return entity, ("idle" if entity is None else "open")


def close_channel(end, name: str = "") -> None:
    """Close ``end`` (an SDK ChannelSubscriber or ChannelPublisher; None is ignored) so that its
    DDS entity is deleted in this thread, never inside its own listener callback. Closing twice
    does nothing; errors on the way out are logged, not raised: the rest of a close still runs."""
    if end is None:
        return
    entity, state = _entity(end)
    if state == "closed":
        return
    if state == "unknown":
        _log.warning("dds_close_unguarded", channel=name or type(end).__name__,
                     reason="not the SDK channel layout known (unitree_sdk2py 1.0.3); closed without "
                            "detaching its listener first")
    try:
        if entity is not None:
            entity.set_listener(None)  # returns once no callback of it runs
        del entity
        end.Close()
    except Exception as exc:  # noqa: BLE001 — closing on the way out
        _log.warning("dds_close_failed", channel=name or type(end).__name__, error=f"{type(exc).__name__}: {exc}")
