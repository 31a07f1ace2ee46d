"""Per-track history: the states a perception source reported for each track id, resampled on the
predictor's fixed step.

Tracks come and go: :meth:`TrackHistory.add` appends the reported state of every track of a frame
(W positions m, velocities m/s, at the frame's time s), forgets ids unseen for longer than
``max_gap_s``, and restarts the history of an id that comes back after such a gap.
:meth:`TrackHistory.grid` resamples the history of a batch of ids at ``t − (H−1−j)·step``
(j = 0 … H−1, newest last) by linear interpolation between the reported states; grid times before
an id's first sample are padding (``valid`` false).
"""

from __future__ import annotations

import numpy as np

from aprebot.core.messages import TrackSet

__all__ = ["TrackHistory"]


class TrackHistory:
    """Reported states per track id, at most ``keep_s`` old (s), restarted after ``max_gap_s``."""

    def __init__(self, keep_s: float, max_gap_s: float):
        if keep_s <= 0 or max_gap_s <= 0:
            raise ValueError(f"TrackHistory: keep_s and max_gap_s must be > 0, found {keep_s}, {max_gap_s}")
        self.keep_s = float(keep_s)
        self.max_gap_s = float(max_gap_s)
        self._t: dict[int, list[float]] = {}
        self._p: dict[int, list[np.ndarray]] = {}
        self._v: dict[int, list[np.ndarray]] = {}
        self.restarts = 0  # ids whose history restarted after a gap

    def __len__(self) -> int:
        return len(self._t)

    def __contains__(self, track_id: int) -> bool:
        return int(track_id) in self._t

    def ids(self) -> list[int]:
        return sorted(self._t)

    def add(self, t_s: float, tracks: TrackSet) -> None:
        """Append the tracks' states at ``t_s`` (s; later than the previous call's)."""
        t_s = float(t_s)
        for row, tid in enumerate(tracks.ids.tolist()):
            p, v = tracks.p[row], tracks.v[row]
            if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
                continue  # a non-finite state never enters a history
            ts = self._t.get(tid)
            if ts is not None and (t_s - ts[-1] > self.max_gap_s or t_s <= ts[-1]):
                if t_s - ts[-1] > self.max_gap_s:
                    self.restarts += 1
                self._drop(tid)
                ts = None
            if ts is None:
                self._t[tid], self._p[tid], self._v[tid] = [], [], []
                ts = self._t[tid]
            ts.append(t_s)
            self._p[tid].append(np.array(p, dtype=np.float64))
            self._v[tid].append(np.array(v, dtype=np.float64))
            # keep the newest sample older than the window too: it bounds the oldest grid time
            cut = 0
            while cut + 1 < len(ts) and t_s - ts[cut + 1] >= self.keep_s:
                cut += 1
            if cut:
                del ts[:cut], self._p[tid][:cut], self._v[tid][:cut]
        for tid in [i for i, ts in self._t.items() if t_s - ts[-1] > self.max_gap_s]:
            self._drop(tid)

    def _drop(self, tid: int) -> None:
        del self._t[tid], self._p[tid], self._v[tid]

    def steps(self, track_id: int, t_s: float, step_s: float) -> int:
        """How many grid steps (newest at ``t_s``) the history of ``track_id`` covers (0: none)."""
        ts = self._t.get(int(track_id))
        if not ts:
            return 0
        return int(np.floor((t_s - ts[0]) / step_s + 1e-6)) + 1

    def grid(self, ids, t_s: float, steps: int, step_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (n, steps, 3) m, velocities (n, steps, 3) m/s (W) and ``valid`` (n, steps) of
        ``ids`` at ``t_s − (steps−1−j)·step_s``; an id without a history is all invalid (zeros)."""
        ids = [int(i) for i in ids]
        n = len(ids)
        grid_t = float(t_s) - step_s * np.arange(steps - 1, -1, -1, dtype=np.float64)
        p = np.zeros((n, steps, 3))
        v = np.zeros((n, steps, 3))
        valid = np.zeros((n, steps), dtype=bool)
        for k, tid in enumerate(ids):
            ts = self._t.get(tid)
            if not ts:
                continue
            t = np.asarray(ts)
            ok = (grid_t >= t[0] - 1e-6) & (grid_t <= t[-1] + 1e-6)
            if not ok.any():
                continue
            P = np.asarray(self._p[tid])
            V = np.asarray(self._v[tid])
            g = grid_t[ok]
            if len(t) == 1:
                p[k, ok] = P[0]
                v[k, ok] = V[0]
            else:
                idx = np.clip(np.searchsorted(t, g, side="right") - 1, 0, len(t) - 2)
                w = np.clip((g - t[idx]) / np.maximum(t[idx + 1] - t[idx], 1e-9), 0.0, 1.0)[:, None]
                p[k, ok] = (1 - w) * P[idx] + w * P[idx + 1]
                v[k, ok] = (1 - w) * V[idx] + w * V[idx + 1]
            valid[k, ok] = True
        return p, v, valid
