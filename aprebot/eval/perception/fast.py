"""The fast-obstacle figures of ``aprebot eval-perception``: balls and sticks scored from their release.

:func:`aprebot.eval.perception.tracks.score` puts them under ``per_kind.ball`` and ``per_kind.stick``
(:data:`FAST_KINDS`; a stick's point is its tip), per object that is a ground-truth object at
some tick (see :mod:`aprebot.eval.perception.tracks` for ground-truth objects, matches and "don't care"):

- ``release_to_track_s`` (s): from its release (its ``release_s`` or ``start_s`` param, else when
  it started moving) to the first tick it is matched (median, p90, max over objects);
  ``never_detected`` counts those never matched;
- ``vel_rmse_first_0_3s_m_s`` (m/s): the 3-D velocity RMSE of its matched ticks within
  :data:`EARLY_S` (0.3 s) of its first match (over all of them);
- ``forecast_err_at_closest_m`` (m): the median over objects of the 3-D error, at its closest
  approach (the tick after release of least 3-D distance from its true point to the true robot
  base), of the forecast :data:`FORECAST_S` (0.3 s) before: its matched track's state at the tick
  nearest that time propagated to it with the reflex planner's model
  (:func:`aprebot.decision.reflex.planner.predict_path`: ballistic for a ball, floor at the
  track's radius, restitution ``reflex.plan_bounce_restitution``, :data:`RESTITUTION` for rows
  without it; straight for a stick); objects without a matched track at that tick are counted in
  ``forecast_missing``;
- ``per_direction``: the same per start direction (:data:`DIRECTIONS`, front/left/rear/right of
  the robot's start heading); ``per_object``: each object's values.

Also here: ``false_fast_tracks`` (:func:`false_fast_tracks`: false tracks faster than
:data:`FAST_TRACK_M_S`, 2 m/s, 3-D, at some scored tick) and the throwers
(:func:`thrower_points`: a person, kind ``human``, holding a ball or stick, param ``holds_id``;
never a ground-truth object, tracks on it are "don't care"), read from a ``frames.jsonl`` row's
obstacle records.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FAST_KINDS", "FAST_TRACK_M_S", "EARLY_S", "FORECAST_S", "DIRECTIONS", "RESTITUTION",
           "fast_objects", "fast_kind", "false_fast_tracks", "thrower_points"]

#: The fast obstacles scored from their release (``per_kind.KIND``: release to track, forecast).
FAST_KINDS = ("ball", "stick")
#: A false track faster than this (m/s, 3-D) at some scored tick is a ``false_fast_tracks``.
FAST_TRACK_M_S = 2.0
#: The velocity of a fast obstacle's track is judged over this long (s) from its first match.
EARLY_S = 0.3
#: A fast obstacle's position at its closest approach is forecast from this long (s) before.
FORECAST_S = 0.3
#: Start directions of ``per_direction`` (:func:`aprebot_sim.scenarios.catalog.direction_label`).
DIRECTIONS = ("front", "left", "rear", "right")
#: Restitution of the forecast's bounce when a row does not hold ``forecast_restitution`` (the
#: default of ``reflex.plan_bounce_restitution``).
RESTITUTION = 0.6


# ---------------------------------------------------------------------- a row's obstacle records


def _obstacles(row: dict) -> dict[int, dict]:
    """The row's per-obstacle records (kind, role, params, direction) by id; {} for old rows."""
    return {int(k): v for k, v in (row.get("obstacles") or {}).items()}


def thrower_points(row: dict) -> dict[int, np.ndarray | None]:
    """Per thrower (a person holding an object: param ``holds_id``), its standing xy (m, W) from
    its params (None when they do not say), for frames whose truth lacks it."""
    out = {}
    for i, o in _obstacles(row).items():
        prm = o.get("params") or {}
        if o.get("kind") == "human" and prm.get("holds_id") is not None:
            xy = prm.get("xy_m") or prm.get("start_xy_m")
            out[i] = None if xy is None else np.asarray(xy, dtype=float)[:2]
    return out


def _release_s(row: dict, oid: int, moving: dict[int, float]) -> float | None:
    """An obstacle's release (s): its ``release_s`` or ``start_s`` param, else when it started moving."""
    prm = _obstacles(row).get(oid, {}).get("params") or {}
    for key in ("release_s", "start_s"):
        if prm.get(key) is not None:
            return float(prm[key])
    return moving.get(oid)


def _direction(row: dict, oid: int) -> str:
    """An obstacle's start direction (front/left/rear/right of the robot's start heading): as
    recorded, else from its start point and the row's ``robot_start``; '?' when neither says."""
    o = _obstacles(row).get(oid, {})
    if o.get("direction"):
        return str(o["direction"])
    prm, rs = o.get("params") or {}, row.get("robot_start")
    start = prm.get("start_m") or prm.get("start_xy_m")
    if start is None or rs is None:
        return "?"
    from aprebot_sim.scenarios.catalog import direction_label

    return direction_label(math.atan2(start[1] - rs["y_m"], start[0] - rs["x_m"]) - rs["yaw_rad"])


def _rmse(sq: list[float]) -> float | None:
    return math.sqrt(sum(sq) / len(sq)) if sq else None


# ------------------------------------------------------------------------------------ the figures


def false_fast_tracks(ts) -> int:
    """How many of a scored trial's false tracks (``ts``: its
    :class:`aprebot.eval.perception.tracks._TrialScore`) exceeded :data:`FAST_TRACK_M_S` at a scored tick."""
    return sum(1 for i in ts.false_ids if ts.hyp_speed[i] > FAST_TRACK_M_S)


def fast_objects(row: dict, ts, kinds: dict[int, str]) -> list[dict]:
    """Per ball and stick of a trial that is a ground-truth object at some tick: its release,
    first match, early velocity errors and the forecast error at its closest approach (see the
    module docstring; ``ts``: the trial's :class:`aprebot.eval.perception.tracks._TrialScore`);
    ``_vel_sq`` holds the squared velocity errors (m²/s²)."""
    from aprebot.decision.reflex.planner import predict_path

    restitution = float(row.get("forecast_restitution", RESTITUTION))
    by_frame = {(fi, oid): (gi, hi) for fi, gi, hi, oid, _ in ts.pairs}
    frames, times = ts.frames, np.array([f.t for f in ts.frames])
    out = []
    for oid in sorted(ts.first_gt):
        kind = kinds.get(oid, "?")
        if kind not in FAST_KINDS:
            continue
        release = _release_s(row, oid, ts.moving)
        if release is None:
            release = ts.first_gt[oid]
        first = ts.first_match.get(oid)
        rec = {"trial": row.get("index"), "scenario": row.get("scenario"), "id": oid, "kind": kind,
               "direction": _direction(row, oid), "release_s": release, "first_match_s": first,
               "release_to_track_s": None if first is None else first - release,
               "vel_rmse_first_0_3s_m_s": None, "t_closest_s": None, "closest_m": None, "forecast_err_m": None}
        sq = []
        if first is not None:
            for fi, gi, hi, o, _ in ts.pairs:
                if o == oid and first - 1e-9 <= frames[fi].t <= first + EARLY_S + 1e-9:
                    g, h = ts.kept[fi]
                    dv = h[2][hi] - g[2][gi]
                    sq.append(float(dv @ dv))
        rec["_vel_sq"] = sq
        rec["vel_rmse_first_0_3s_m_s"] = _rmse(sq)
        # closest approach: over the frames from its release, its true point nearest the robot base
        best = None
        for fi, f in enumerate(frames):
            if f.t < release - 1e-9:
                continue
            j = np.flatnonzero(f.g[0] == oid)
            if j.size:
                d = float(np.linalg.norm(f.g[1][int(j[0])] - f.robot))
                if best is None or d < best[0]:
                    best = (d, fi, f.g[1][int(j[0])])
        if best is not None:
            d, fi_ca, p_true = best
            rec["t_closest_s"], rec["closest_m"] = frames[fi_ca].t, d
            fi_f = int(np.argmin(np.abs(times - (frames[fi_ca].t - FORECAST_S))))
            pair = by_frame.get((fi_f, oid))
            if pair is not None:
                h = ts.kept[fi_f][1]
                hi = pair[1]
                dt = frames[fi_ca].t - frames[fi_f].t
                p_hat = predict_path(h[1][hi], h[2][hi], float(h[3][hi]), np.array([dt]), kind == "ball",
                                     restitution)[0]
                rec["forecast_err_m"] = float(np.linalg.norm(p_hat - p_true))
        out.append(rec)
    return out


def _fast_summary(objs: list[dict]) -> dict:
    """The fast-obstacle figures of some objects (:func:`fast_objects`)."""
    delays = [o["release_to_track_s"] for o in objs if o["release_to_track_s"] is not None]
    errs = [o["forecast_err_m"] for o in objs if o["forecast_err_m"] is not None]
    return {"gt_objects": len(objs),
            "release_to_track_s": {"median": float(np.median(delays)) if delays else None,
                                   "p90": float(np.percentile(delays, 90)) if delays else None,
                                   "max": max(delays) if delays else None},
            "never_detected": sum(1 for o in objs if o["first_match_s"] is None),
            "vel_rmse_first_0_3s_m_s": _rmse([x for o in objs for x in o["_vel_sq"]]),
            "forecast_err_at_closest_m": float(np.median(errs)) if errs else None,
            "forecast_missing": len(objs) - len(errs)}


def fast_kind(objs: list[dict]) -> dict:
    """A fast kind's figures: over all its objects, per start direction, and each object's."""
    dirs = list(DIRECTIONS) + sorted({o["direction"] for o in objs} - set(DIRECTIONS))
    out = {k: v for k, v in _fast_summary(objs).items() if k not in ("gt_objects", "never_detected")}
    out["per_direction"] = {d: _fast_summary([o for o in objs if o["direction"] == d]) for d in dirs}
    out["per_object"] = [{k: v for k, v in o.items() if not k.startswith("_")} for o in objs]
    return out
