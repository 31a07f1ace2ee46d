"""One control tick as data: what the robot consumed, what perception saw, what the tree decided.

:func:`describe_tick` turns a :class:`aprebot.robot.mission.MissionTick` into one JSON object,
the content of a recording's ``/aprebot/tick`` message (:mod:`aprebot.record.writer`; the ROS 2
message ``aprebot_msgs/msg/Tick``, :mod:`aprebot.record.tick_msg`) and the input of the live
views and the offline picture. World frame W, SI units (m, m/s, rad, s)::

    {"t": 1.24,                                   # robot clock, s (exact float)
     "stamps": {"odom": 1.24, "lidar": 1.2, "rgbd": null},   # exact stamps of the frames consumed
     "skill_before": false, "skill_after": false, "skill": null,   # skill state; skill started now
     "robot": {"p": [x, y, z], "v": [...], "yaw": 0.1} | null,
     "decision": {...Decision.to_json()...}, "command": [vx, vy, yaw_rate],
     "target": {"id", "source", "p", "v", "r", "distance_m",            # the state the tree acts on
                "p_now", "v_now", "distance_now_m",                   # as measured at the tick
                "predicted", "horizon_s"} | null,                     # p, v a forecast; how far ahead (s)
     "tracks": [{"id", "source": "lidar"|"camera", "p", "v", "r", "label", "threat", "ttc_s"}],
     "clusters": {"center": [[...]], "min": [[...]], "max": [[...]], "n_points": [...]} | null,
     "camera": [{"track_id", "xyxy", "label", "score", "mask_px"}] | null,
     "tree": {"status": "SUCCESS", "nodes": [[depth, name, type, status], ...]} | null}

``target``'s ``p``, ``v`` and ``distance_m`` are the state the tree acts on: with ``predicted``
the forecast ``horizon_s`` ahead (``prediction.latency_s``; null: unknown), stopped at the
closest approach; ``p_now``, ``v_now`` and ``distance_now_m`` the state as measured at the tick
(format 1 recordings have no ``p_now``: their target is the state the tree acted on).
``clusters`` and ``camera`` are present on the ticks that processed a LiDAR / RGB-D frame (null
otherwise); ``tree`` is the py_trees status of every node after this tick (a baseline without a
tree: null). :func:`tree_text` renders a ``tree`` entry as the indented text py_trees prints.
"""

from __future__ import annotations

import math

import numpy as np

from aprebot.core import keys

__all__ = ["describe_tick", "tree_snapshot", "tree_text", "camera_mask", "TICK_FORMAT"]

#: Version of the tick object's layout and encoding (recorded in the file's metadata; 2: the
#: target's measured state; 3: ``/aprebot/tick`` is the ROS 2 message ``aprebot_msgs/msg/Tick``
#: in CDR, :mod:`aprebot.record.tick_msg`; before, JSON).
TICK_FORMAT = 3


def _r(x, digits: int = 4):
    return [round(float(v), digits) for v in np.asarray(x).reshape(-1)]


def _f(x, digits: int = 4):
    x = float(x)
    return round(x, digits) if math.isfinite(x) else None


def tree_snapshot(root) -> dict | None:
    """The status of every node of a py_trees tree after its last tick: ``{"status", "nodes":
    [[depth, name, type, status], ...]}`` in depth-first order (status INVALID: not ticked)."""
    if root is None:
        return None
    nodes = []

    def walk(node, depth):
        nodes.append([depth, node.name, type(node).__name__, node.status.value])
        for child in getattr(node, "children", ()):
            walk(child, depth + 1)
        decorated = getattr(node, "decorated", None)
        if decorated is not None and decorated not in getattr(node, "children", ()):
            walk(decorated, depth + 1)

    walk(root, 0)
    return {"status": root.status.value, "nodes": nodes}


_MARK = {"SUCCESS": "✓", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}


def tree_text(snapshot: dict | None) -> str:
    """A tree snapshot as indented text, one node a line: ``[✓] name (Type)``."""
    if not snapshot:
        return ""
    return "\n".join(f"{'    ' * d}[{_MARK.get(st, '?')}] {name} ({typ})" for d, name, typ, st in snapshot["nodes"])


def _threats(controller) -> dict[tuple[str, int], tuple[float, float]]:
    """(source, id) → (threat, TTC s) from the controller's blackboard, when it has one."""
    read = getattr(controller, "read", None)
    if read is None:
        return {}
    try:
        table = read(keys.THREATS)
    except KeyError:
        return {}
    if table is None:
        return {}
    out = {}
    for source, ts, thr, ttc in (("lidar", table.lidar, table.lidar_threat, table.lidar_ttc_s),
                                 ("camera", table.camera, table.camera_threat, table.camera_ttc_s)):
        for i, tid in enumerate(ts.ids.tolist()):
            out[(source, int(tid))] = (float(thr[i]), float(ttc[i]))
    return out


#: The last tick described and its object, and its masks: the recorder, the live view and the
#: video each describe the same tick, and it is built once (the mission loop's thread only).
_LAST: dict = {"tick": None, "record": None, "mask": None}


def describe_tick(tick) -> dict:
    """The JSON object of one :class:`~aprebot.robot.mission.MissionTick` (see the module doc).
    Built once per tick and shared by every tap that asks: read it, never change it."""
    if _LAST["tick"] is not tick:
        _LAST.update(tick=tick, record=None, mask=None)
    if _LAST["record"] is None:
        _LAST["record"] = _describe(tick)
    return _LAST["record"]


def _measured(tgt) -> dict:
    """The target's measured state and forecast horizon (a TargetView's ``p_now``, ...); {} for
    a view without them."""
    if getattr(tgt, "p_now", None) is None:
        return {}
    return {"p_now": _r(tgt.p_now, 3), "v_now": _r(tgt.v_now, 3), "distance_now_m": round(tgt.distance_now_m, 3),
            "predicted": bool(tgt.predicted), "horizon_s": None if tgt.horizon_s is None else round(tgt.horizon_s, 4)}


def _describe(tick) -> dict:
    frame, d = tick.frame, tick.decision
    threats = _threats(tick.controller)
    tracks = []
    if frame is not None:
        for source, ts in (("lidar", frame.lidar), ("camera", frame.camera)):
            labels = ts.labels or [""] * len(ts)
            for i, tid in enumerate(ts.ids.tolist()):
                thr, ttc = threats.get((source, int(tid)), (None, None))
                tracks.append({"id": int(tid), "source": source, "p": _r(ts.p[i], 3), "v": _r(ts.v[i], 3),
                               "r": round(float(ts.r[i]), 3), "label": labels[i],
                               "threat": None if thr is None else _f(thr), "ttc_s": None if ttc is None else _f(ttc, 3)})
    seen = {}
    inspect = getattr(tick.perception, "inspect", None)
    if inspect is not None and frame is not None:
        seen = inspect()
    clusters = seen.get("clusters")
    camera = seen.get("camera")
    odom, tgt = tick.odom, tick.target
    cmd = tick.command
    return {
        "t": float(tick.t_s),
        "stamps": {"odom": None if odom is None else float(odom.t_s),
                   "lidar": None if tick.lidar is None else float(tick.lidar.t_s),
                   "rgbd": None if tick.rgbd is None else float(tick.rgbd.t_s)},
        "skill_before": bool(tick.skill_before), "skill_after": bool(tick.skill_after), "skill": tick.started,
        "robot": None if frame is None else {"p": _r(frame.robot.p), "v": _r(frame.robot.v),
                                             "yaw": round(float(frame.robot.yaw), 5)},
        "decision": d.to_json(6),
        "command": [float(cmd.vx), float(cmd.vy), float(cmd.yaw_rate)],
        "target": None if tgt is None else {"id": tgt.id, "source": tgt.source, "p": _r(tgt.p, 3),
                                            "v": _r(tgt.v, 3), "r": round(tgt.r, 3),
                                            "distance_m": round(tgt.distance_m, 3), **_measured(tgt)},
        "tracks": tracks,
        "clusters": None if clusters is None else {
            "center": np.round(clusters.center, 3).tolist(), "min": np.round(clusters.box_min, 3).tolist(),
            "max": np.round(clusters.box_max, 3).tolist(), "n_points": [int(n) for n in clusters.n_points]},
        "camera": None if camera is None else [
            {"track_id": b.track_id, "xyxy": _r(b.xyxy, 1), "label": b.label, "score": round(b.score, 3),
             "mask_px": 0 if b.u is None else int(len(b.u))} for b in camera],
        "tree": tree_snapshot(getattr(tick.controller, "root", None)),
    }


def camera_mask(tick, shape: tuple[int, int]) -> np.ndarray | None:
    """The tick's depth masks as one (H, W) uint16 label image (pixel = ByteTrack id of the
    mask, 0 = none), or None when the tick processed no RGB-D frame. Built once per tick (shared
    as :func:`describe_tick` is: read it, never change it)."""
    if _LAST["tick"] is not tick:
        _LAST.update(tick=tick, record=None, mask=None)
    if _LAST["mask"] is None or _LAST["mask"][0] != tuple(shape):
        _LAST["mask"] = (tuple(shape), _mask(tick, shape))
    return _LAST["mask"][1]


def _mask(tick, shape: tuple[int, int]) -> np.ndarray | None:
    inspect = getattr(tick.perception, "inspect", None)
    if inspect is None or tick.frame is None:
        return None
    boxes = inspect().get("camera")
    if boxes is None:
        return None
    mask = np.zeros(shape, dtype=np.uint16)
    for b in boxes:
        if b.u is not None and len(b.u):
            mask[np.asarray(b.v, dtype=np.intp), np.asarray(b.u, dtype=np.intp)] = min(b.track_id, 65535)
    return mask
