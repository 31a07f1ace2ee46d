"""Cutting a person's cluster at the hand: a ball just thrown is split off its thrower's cluster.

A ball held by a standing person touches the body, and after its release it stays within DBSCAN's
``dbscan_eps_m`` of the body (and of its own older points in the sliding window) for about 0.1 s:
one cluster, person-sized, until it is far enough away. :func:`split_at_hand` cuts such a cluster
"at the hand", for each confirmed person-sized track
(:meth:`~aprebot.perception.lidar.tracker.BoxTracker.people`: its centre predicted to the frame's
time, its radius, and the newest point stamp its detections have had):
the cluster's *new* points (stamped after that) that

- stick out: farther than the person's radius + ``split_margin_m`` from its centre horizontally
  (a capsule's seen surface lies within its radius; a held ball's points 0.06–0.19 m beyond it),
- and moved: farther than ``split_move_m`` from every older point of the sliding window (a held
  ball, a part of the body, a box beside the person are seen again where they were),

grouped with everything of the cluster that sticks out (older points too) by DBSCAN's
neighbourhood, become a cluster of their own when they are ``split_min_points`` or more, span at
most ``split_max_size_m`` along every axis, and the part that sticks out with them is clear of the
ground (its lowest point above the ground-touch height). Something must have stuck out in the
sliding window before (the held ball, the hand): without it a held ball seen again after a gap
would look moved. Such a cluster starts a track even
with fewer than ``birth_min_points`` points (:attr:`Clusters.split`), born beside the person: the
fast-mover test then needs ``fast_split_detections`` of it, each with only its own moving points
(the ball's points from before the release stay with the thrower's cluster, and out of its fit).

A person's own moving surface lies within its radius of its (moving) centre; what a walker passes
(a box, a wall) is seen again where it was; a group that reaches the ground is a leg or another
person. A hand that shoots out is split off like a ball, and becomes a fast track only when its fit
says it leaves the person at ``fast_speed_m_s`` or more
(:meth:`~aprebot.perception.lidar.ballistic.TrackFits.fast`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from aprebot.perception.lidar.frontend import dbscan

__all__ = ["split_at_hand"]

_NEW_S = 1e-6  # a point this little newer than a track's newest is no new point


def split_at_hand(points: np.ndarray, times: np.ndarray, labels: np.ndarray, centres_xy: np.ndarray,
                  radii: np.ndarray, seen_s: np.ndarray, touch_z_m: float, lt) -> np.ndarray:
    """DBSCAN ``labels`` (N,) of ``points`` (N, 3) m stamped ``times`` (N,) s with, for each
    person (centres (k, 2) m, radii (k,) m, newest stamps seen (k,) s), the groups of new points
    sticking out of the cluster it stands in that moved, compact and clear of the ground (lowest
    point above ``touch_z_m``, m), relabelled as clusters of their own: labels from the input's
    largest + 1 up (a copy; the input is unchanged). Settings: ``lt``, the ``lidar_tracking``
    section (``split_at_hand``, ``split_*``, ``dbscan_eps_m``; a cluster at least
    ``fast_parent_min_height_m`` tall is person-sized)."""
    out = np.asarray(labels).copy()
    if not lt.split_at_hand or not radii.size or not out.size or not np.any(out >= 0):
        return out
    p = np.asarray(points, dtype=float)
    t = np.asarray(times, dtype=float)
    nxt = int(out.max()) + 1
    trees: dict[float, tuple] = {}
    for c, r, seen in zip(centres_xy, radii, seen_s):
        d = np.hypot(p[:, 0] - c[0], p[:, 1] - c[1])
        inner = (d <= r) & (out >= 0)
        if not inner.any():
            continue
        # the cluster the person stands in: the one holding most of its points within its radius
        lab = int(np.bincount(out[inner]).argmax())
        member = out == lab
        if float(np.ptp(p[member, 2])) < lt.fast_parent_min_height_m:
            continue  # not person-sized: nothing to cut
        new = t > seen + _NEW_S
        out_ = member & (d > r + lt.split_margin_m)
        cand = np.flatnonzero(out_ & new)
        # something stuck out before too (a hand, a held ball): the new points are judged against
        # where it was (a held ball seen again after a gap would look moved)
        if cand.size < lt.split_min_points or not np.any(out_ & ~new):
            continue
        if seen not in trees:
            old = ~new
            trees[seen] = (cKDTree(p[old]) if old.any() else None,)
        tree = trees[seen][0]
        if tree is not None:
            near, _ = tree.query(p[cand], k=1, distance_upper_bound=lt.split_move_m)
            cand = cand[~np.isfinite(near)]
        if cand.size < lt.split_min_points:
            continue
        # grouped with everything that sticks out (old points too): the part of a passer-by that
        # sticks out reaches the ground, however little of it moved
        part = np.flatnonzero(out_)
        g = np.full(p.shape[0], -1)
        g[part] = dbscan(p[part], lt.dbscan_eps_m, 1)  # one sample per core: the groups linked within eps
        for gi in np.unique(g[cand]).tolist():
            idx = cand[g[cand] == gi]
            if idx.size < lt.split_min_points or member.sum() - idx.size < lt.split_min_points:
                continue
            if float(np.max(np.ptp(p[idx], axis=0))) > lt.split_max_size_m or float(p[g == gi, 2].min()) <= touch_z_m:
                continue
            out[idx] = nxt
            member[idx] = False
            nxt += 1
    return out
