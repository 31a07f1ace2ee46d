"""Watching a run: the live view (:mod:`aprebot.view.rerun_view`, the ``view`` extra) and the
drawing helpers it shares with the offline picture (:mod:`aprebot.eval.view_plot`) and the
video overlay: tracks merged by id, colours by threat, height and behaviour.

Everything here reads the per-tick JSON object of :func:`aprebot.record.tick.describe_tick`
(W frame, SI units), so a live run and a recording draw the same way.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BEHAVIOUR_RGB", "behaviour_rgb", "threat_rgb", "height_rgb", "merged_tracks", "threat_of"]

#: Colour (r, g, b) 0-255 per behaviour; the same hues as :data:`aprebot.eval.plot.BEHAVIOUR_COLOURS`.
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
