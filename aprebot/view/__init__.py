"""Watching a run: the live view (:mod:`aprebot.view.rerun_view`, the ``view`` extra), the live
Foxglove server (:mod:`aprebot.view.foxglove_live`, the ``foxglove`` extra: a recording's channels
over the Foxglove WebSocket protocol) and the drawing helpers the rerun view shares with the
offline picture (:mod:`aprebot.eval.missions.view_plot`) and the video overlay: tracks merged by id,
colours by threat, height and behaviour.

Everything here reads the per-tick JSON object of :attr:`aprebot.robot.tick.MissionTick.record`
(W frame, SI units), so a live run and a recording draw the same way.

The target is drawn twice (:func:`target_layers`): as measured at the tick (``p_now``, ``v_now``:
where the ball is) and as the forecast the tree acts on (``p``, ``v``: the state predicted
``prediction.latency_s`` ahead, stopped at the closest approach). A recording without the
measured state (made before the record carried it) draws one ``target`` and claims neither.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BEHAVIOUR_RGB", "TARGET_RGB", "FORECAST_RGB", "behaviour_rgb", "threat_rgb", "height_rgb", "merged_tracks",
           "threat_of", "target_dict", "tick_target", "target_layers", "horizon_of", "forecast_label"]

#: Colour (r, g, b) 0-255 per behaviour; the same hues as :data:`aprebot.eval.missions.plot.BEHAVIOUR_COLOURS`.
BEHAVIOUR_RGB = {
    "scan": (127, 127, 127),
    "track": (31, 119, 180),
    "reorient": (255, 127, 14),
    "retreat": (44, 160, 44),
    "reflex": (148, 103, 189),
}
_EXTRA_RGB = ((140, 86, 75), (227, 119, 194), (188, 189, 34), (23, 190, 207))
#: A track whose threat is unknown (no threat table: a baseline without a tree).
UNKNOWN_RGB = (160, 160, 160)
#: The engaged target as measured (and a recording's target without the measured state).
TARGET_RGB = (255, 0, 255)
#: The target's forecast, the state the tree acts on.
FORECAST_RGB = (0, 190, 255)


def behaviour_rgb(name: str) -> tuple[int, int, int]:
    """The behaviour's colour; an unknown name gets a stable one of the extra hues."""
    if name in BEHAVIOUR_RGB:
        return BEHAVIOUR_RGB[name]
    return _EXTRA_RGB[sum(map(ord, str(name))) % len(_EXTRA_RGB)]


def threat_rgb(threat) -> tuple[int, int, int]:
    """Green (T = 0) → yellow (0.5) → red (T ≥ 1) for a threat T; grey when it is unknown (None)."""
    if threat is None or not np.isfinite(threat):
        return UNKNOWN_RGB
    x = float(np.clip(threat, 0.0, 1.0))
    if x < 0.5:
        return (int(round(40 + 430 * x)), 200, 40)
    return (230, int(round(200 - 340 * (x - 0.5))), 40)


_HEIGHT_STOPS = np.array([[48, 18, 59], [40, 120, 230], [30, 200, 140], [230, 210, 40], [220, 50, 30]], dtype=float)


def height_rgb(z_m: np.ndarray, lo_m: float = -0.2, hi_m: float = 2.0) -> np.ndarray:
    """(N,) heights (m, W) → (N, 3) uint8 colours, dark blue at ``lo_m`` through green and
    yellow to red at ``hi_m`` (the floor, a person's legs and a ball in the air stand apart)."""
    z = np.asarray(z_m, dtype=float).reshape(-1)
    x = np.clip((z - lo_m) / max(hi_m - lo_m, 1e-6), 0.0, 1.0) * (len(_HEIGHT_STOPS) - 1)
    i = np.minimum(x.astype(int), len(_HEIGHT_STOPS) - 2)
    f = (x - i)[:, None]
    return ((1 - f) * _HEIGHT_STOPS[i] + f * _HEIGHT_STOPS[i + 1]).astype(np.uint8)


def merged_tracks(record: dict) -> list[dict]:
    """The tick's tracks, one per id: a camera track (it refines the LiDAR track of its id, and
    its T^C is the one the tree uses) replaces the LiDAR one; sorted by id. Each is the
    record's track dict (``id``, ``source``, ``p``, ``v``, ``r``, ``label``, ``threat``, ``ttc_s``)."""
    by_id: dict[int, dict] = {}
    for tr in record.get("tracks") or ():
        tid = int(tr["id"])
        if tid not in by_id or tr.get("source") == "camera":
            by_id[tid] = tr
    return [by_id[i] for i in sorted(by_id)]


def threat_of(record: dict) -> tuple[float, float, float]:
    """(T^L, T, β) of the tick's decision (0 where a field is missing)."""
    d = record.get("decision") or {}
    return (float(d.get("threat_lidar") or 0.0), float(d.get("threat") or 0.0), float(d.get("beta") or 0.0))


def _vec(x, digits: int = 3) -> list[float]:
    return [round(float(c), digits) for c in np.asarray(x, dtype=float).reshape(-1)]


def horizon_of(perception) -> float | None:
    """How far ahead (s) ``perception`` forecasts the tracks the tree reads: a
    :class:`~aprebot.perception.predict.source.PredictingSource`'s ``latency_s``
    (``prediction.latency_s``, or ``prediction.oracle_latency_s`` over an oracle); None for a
    source that does not forecast."""
    h = getattr(perception, "latency_s", None) if perception is not None else None
    return float(h) if isinstance(h, (int, float)) and np.isfinite(h) else None


def target_dict(target, frame=None, horizon_s: float | None = None) -> dict | None:
    """A :class:`~aprebot.robot.mission.TargetView` as the tick record's ``target`` object (W, m,
    m/s): ``id``, ``source``, ``r``; ``p``, ``v``, ``distance_m``: the state the tree acts on (the
    forecast when the source forecasts); ``p_now``, ``v_now``, ``distance_now_m``: the state as
    measured at the tick (= ``p``, ``v`` when not forecast); ``predicted``: whether ``p``, ``v``
    are a forecast; ``horizon_s``: how far ahead (s; None: not forecast, or unknown). The
    measured state is the view's own when it has one, else that of the target's track in
    ``frame`` (:class:`~aprebot.core.messages.Perception`: ``TrackSet.p_now``)."""
    if target is None:
        return None
    p, v = np.asarray(target.p, dtype=float), np.asarray(target.v, dtype=float)
    p_now, v_now = getattr(target, "p_now", None), getattr(target, "v_now", None)
    predicted = bool(getattr(target, "predicted", p_now is not None))
    if p_now is None and frame is not None:
        tracks = frame.camera if target.source == "camera" else frame.lidar
        row = tracks.index_of(target.id)
        if row is not None and tracks.p_now is not None:
            p_now, v_now, predicted = tracks.p_now[row], tracks.v_now[row], True
    if p_now is None:
        p_now, v_now = p, v
    p_now, v_now = np.asarray(p_now, dtype=float), np.asarray(v_now, dtype=float)
    h = getattr(target, "horizon_s", None)
    h = horizon_s if h is None else h
    robot_xy = None if frame is None else np.asarray(frame.robot.p[:2], dtype=float)
    d_now = getattr(target, "distance_now_m", None)
    if d_now is None:  # the horizontal distance the view's distance_m is: the robot's base to the centre
        d_now = float(target.distance_m) if not predicted else (
            float(np.hypot(*(p_now[:2] - robot_xy))) if robot_xy is not None else float("nan"))
    return {"id": int(target.id), "source": target.source, "p": _vec(p), "v": _vec(v), "r": round(float(target.r), 3),
            "distance_m": round(float(target.distance_m), 3), "p_now": _vec(p_now), "v_now": _vec(v_now),
            "distance_now_m": round(float(d_now), 3) if np.isfinite(d_now) else None, "predicted": predicted,
            "horizon_s": None if not predicted or h is None else round(float(h), 4)}


def tick_target(tick, record: dict | None = None) -> dict | None:
    """The target of a :class:`~aprebot.robot.mission.MissionTick` as :func:`target_dict` gives
    it: ``record``'s (the tick's record) when that holds the measured state, else built from the
    tick (its perception frame and the source's forecast horizon)."""
    tgt = None if record is None else record.get("target")
    if tgt is not None and "p_now" in tgt:
        if tgt.get("predicted") and tgt.get("horizon_s") is None and horizon_of(tick.perception) is not None:
            return {**tgt, "horizon_s": round(horizon_of(tick.perception), 4)}  # the record is shared: a copy
        return tgt
    return target_dict(tick.target, tick.frame, horizon_of(tick.perception))


def forecast_label(horizon_s: float | None) -> str:
    """``forecast +0.37 s`` (the horizon, s), or ``forecast`` when it is unknown."""
    return "forecast" if horizon_s is None else f"forecast +{float(horizon_s):.2f} s"


def target_layers(target: dict | None) -> list[dict]:
    """What to draw of a record's ``target`` (:func:`target_dict`'s layout), in drawing order:
    each ``{"kind", "label", "p", "v", "r", "distance_m", "rgb"}``. Kind ``measured`` (label
    ``target measured (camera|lidar)``, the state at the tick), then ``forecast`` (label
    ``forecast +0.37 s``, the state the tree acts on) when the source forecasts; a target with no
    measured state (an older recording) is one ``target`` (label ``target (lidar)``)."""
    if not target:
        return []
    src, r = target.get("source", "?"), float(target.get("r", 0.0))
    if "p_now" not in target:
        return [{"kind": "target", "label": f"target ({src})", "p": target["p"], "v": target["v"], "r": r,
                 "distance_m": target.get("distance_m"), "rgb": TARGET_RGB}]
    out = [{"kind": "measured", "label": f"target measured ({src})", "p": target["p_now"],
            "v": target.get("v_now") or target["v"], "r": r, "distance_m": target.get("distance_now_m"),
            "rgb": TARGET_RGB}]
    if target.get("predicted"):
        out.append({"kind": "forecast", "label": forecast_label(target.get("horizon_s")), "p": target["p"],
                    "v": target["v"], "r": r, "distance_m": target.get("distance_m"), "rgb": FORECAST_RGB})
    return out
