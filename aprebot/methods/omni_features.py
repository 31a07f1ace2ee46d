"""The Omni baseline's observation: PD-RiskNet's two point sets over a short history (numpy).

Omni-Perception (Wang et al., CoRL 2025) feeds its policy the raw spatio-temporal LiDAR cloud
through PD-RiskNet: *proximal* points (near the robot, where geometry matters in detail) chosen
by farthest-point sampling, and *distal* points (far, where only the coarse layout matters)
chosen by sorting them by range and subsampling, each set through its own encoder with a history.
This module builds that input the same way for training (:mod:`aprebot.train.omni`) and for the
runtime baseline (:mod:`aprebot.methods.omni`):

- every LiDAR frame's cleaned points (W, ground and the robot's own body removed) go into a
  :class:`CloudHistory` with their stamp;
- the observation takes the newest frame and the frames nearest ``HISTORY_LAGS_S`` before it,
  each expressed in the body frame B *now* (so the robot's own motion is compensated and an
  obstacle's motion shows as a shift between the frames);
- per frame, points within ``MAX_RANGE_M`` (horizontal) are split at ``PROX_RADIUS_M``: up to
  ``K_PROX`` proximal points by farthest-point sampling (starting from the nearest point) and
  up to ``K_DIST`` distal points evenly spaced in range order; each point is (x, y, z) / ``SCALE_M``
  and a valid flag (padding rows are zero with flag 0);
- then the proprioception: the base velocity in B (m/s) and the previous action.

The layout is versioned (``FEATURES_VERSION``): a model made for another layout is refused.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["FEATURES_VERSION", "K_PROX", "K_DIST", "HISTORY_LAGS_S", "PROX_RADIUS_M", "MAX_RANGE_M", "SCALE_M",
           "N_POINT_ROWS", "N_PROPRIO", "N_OBS", "N_ACTIONS", "CloudHistory", "farthest_point_sample",
           "sorted_subsample", "point_sets", "omni_observation"]

FEATURES_VERSION = 1
K_PROX = 32  # proximal points per frame
K_DIST = 16  # distal points per frame
HISTORY_LAGS_S = (0.0, 0.1, 0.2)  # s before the newest frame
PROX_RADIUS_M = 2.5  # m (horizontal): proximal inside, distal outside
MAX_RANGE_M = 10.0  # m (horizontal): farther points are dropped
SCALE_M = 5.0  # m: point coordinates are divided by this
N_POINT_ROWS = len(HISTORY_LAGS_S) * (K_PROX + K_DIST)
N_PROPRIO = 4  # base velocity in B (vx, vy) m/s, previous action (2)
N_OBS = N_POINT_ROWS * 4 + N_PROPRIO
N_ACTIONS = 2  # planar body velocity (vx, vy) / max speed, in [-1, 1]


class CloudHistory:
    """The last ``horizon_s`` of cleaned frames: (stamp s, points (N, 3) m in W)."""

    def __init__(self, horizon_s: float = 0.5):
        self.horizon_s = float(horizon_s)
        self._frames: deque = deque()

    def __len__(self) -> int:
        return len(self._frames)

    def clear(self) -> None:
        self._frames.clear()

    def add(self, t_s: float, points_w: np.ndarray) -> None:
        self._frames.append((float(t_s), np.asarray(points_w, dtype=np.float64).reshape(-1, 3)))
        while self._frames and self._frames[0][0] < t_s - self.horizon_s:
            self._frames.popleft()

    def frames(self, lags_s=HISTORY_LAGS_S) -> list[np.ndarray | None]:
        """Per lag, the points of the frame stamped nearest (newest stamp − lag); None when the
        history is empty."""
        if not self._frames:
            return [None] * len(lags_s)
        stamps = np.array([f[0] for f in self._frames])
        newest = stamps[-1]
        return [self._frames[int(np.argmin(np.abs(stamps - (newest - lag))))][1] for lag in lags_s]


def farthest_point_sample(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of up to ``k`` points by farthest-point sampling, starting at the point nearest the
    origin (deterministic)."""
    n = len(points)
    if n <= k:
        return np.arange(n)
    first = int(np.argmin(np.einsum("ij,ij->i", points, points)))
    chosen = [first]
    d2 = np.einsum("ij,ij->i", points - points[first], points - points[first])
    for _ in range(k - 1):
        nxt = int(np.argmax(d2))
        chosen.append(nxt)
        diff = points - points[nxt]
        d2 = np.minimum(d2, np.einsum("ij,ij->i", diff, diff))
    return np.array(chosen)


def sorted_subsample(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of up to ``k`` points evenly spaced in the order of horizontal range."""
    n = len(points)
    order = np.argsort(np.hypot(points[:, 0], points[:, 1]), kind="stable")
    if n <= k:
        return order
    return order[np.linspace(0, n - 1, k).round().astype(int)]


def _rows(points_b: np.ndarray, idx: np.ndarray, k: int) -> np.ndarray:
    out = np.zeros((k, 4), dtype=np.float32)
    m = len(idx)
    if m:
        out[:m, :3] = points_b[idx] / SCALE_M
        out[:m, 3] = 1.0
    return out


def point_sets(points_b: np.ndarray) -> np.ndarray:
    """(K_PROX + K_DIST, 4) rows of one frame (points in B, m): proximal then distal."""
    p = np.asarray(points_b, dtype=np.float64).reshape(-1, 3)
    if len(p):
        p = p[np.all(np.isfinite(p), axis=1)]
    rng = np.hypot(p[:, 0], p[:, 1]) if len(p) else np.zeros(0)
    near, far = p[rng < PROX_RADIUS_M], p[(rng >= PROX_RADIUS_M) & (rng < MAX_RANGE_M)]
    return np.concatenate([_rows(near, farthest_point_sample(near, K_PROX), K_PROX),
                           _rows(far, sorted_subsample(far, K_DIST), K_DIST)])


def omni_observation(history: CloudHistory, body_p_w: np.ndarray, yaw_rad: float, v_body_m_s,
                     last_action) -> np.ndarray:
    """The policy's (N_OBS,) float32 input: the history's frames in the body frame at
    ``body_p_w`` (m, W) heading ``yaw_rad`` (a yaw-only frame: B's x forward, z up), then the
    base velocity in B (m/s) and the previous action."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    rot_bw = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # B ← W
    rows = []
    for pts in history.frames():
        pb = np.zeros((0, 3)) if pts is None else (pts - np.asarray(body_p_w, dtype=float)) @ rot_bw.T
        rows.append(point_sets(pb))
    proprio = np.r_[np.asarray(v_body_m_s, dtype=float)[:2], np.asarray(last_action, dtype=float)[:2]]
    obs = np.concatenate([np.concatenate(rows).reshape(-1), proprio]).astype(np.float32)
    return np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
