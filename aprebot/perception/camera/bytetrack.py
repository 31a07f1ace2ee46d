"""ByteTrack: 2-D multi-object tracking of detector boxes (Zhang et al. 2022).

Written from the paper's algorithm; boxes are (x1, y1, x2, y2) in image px, time in frames.

- **Motion.** A constant-velocity Kalman filter per track on (cx, cy, a, h) and their velocities
  (a = w / h), noise scaled with the box height (position 1/20, velocity ``velocity_noise`` of h
  per frame: ByteTrack's 1/160 by default; the config gives it per √s, ``velocity_diffusion``, and
  raises it for balls).
- **Association** (class agnostic, cost 1 − IoU, ``scipy.optimize.linear_sum_assignment``). With
  ``buffer_scale`` > 0 the IoU is that of both boxes grown by that share of their size on each
  side (the buffered IoU of C-BIoU, Yang et al. 2023), so that a small fast object whose boxes do
  not overlap from one frame to the next is still associated:
  1. confirmed tracked + lost tracks vs high boxes (score >= ``high_score``), IoU >= ``match_iou``;
  2. still-unmatched *tracked* tracks vs low boxes ([``low_score``, ``high_score``)),
     IoU >= ``low_match_iou``; tracked tracks left unmatched become lost;
  3. unconfirmed tracks (started last frame) vs the high boxes left, IoU >=
     ``unconfirmed_match_iou``; a match confirms, no match removes the track.
- **Birth/death.** A high box left over scoring >= ``new_track_score`` starts an unconfirmed track
  (confirmed at once on the tracker's first frame). A lost track is kept while at most
  ``buffer_frames`` frames have passed since its last match, and keeps its id when re-found.
  Ids start at 1 and are never reused (not even after :meth:`ByteTracker.reset`).
- **Bad input** never raises: non-finite or inverted rows are dropped (``counts["boxes_bad"]``),
  boxes under ``min_box_px`` wide or high are ignored (``counts["boxes_small"]``). Arrays of
  mismatched lengths or shapes raise ``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from aprebot.core.geometry import iou_xyxy

__all__ = ["BoxTrack", "ByteTracker"]

_STD_POS = 1.0 / 20.0   # position noise per px of box height
_STD_VEL = 1.0 / 160.0  # ByteTrack's velocity noise per px of box height, per frame
_FORBIDDEN = 1e6
_F = np.eye(8)
_F[:4, 4:] = np.eye(4)  # one frame of constant velocity
_H = np.eye(4, 8)


@dataclass(frozen=True)
class BoxTrack:
    """One reported track in one frame; ``xyxy`` (4,) px is the Kalman-filtered box."""

    id: int
    xyxy: np.ndarray
    score: float
    class_id: int
    det_index: int
    hits: int
    age_frames: int  # frames since the track started (0 on its first frame)


def _to_cxcyah(xyxy: np.ndarray) -> np.ndarray:
    w, h = xyxy[:, 2] - xyxy[:, 0], xyxy[:, 3] - xyxy[:, 1]
    return np.stack([xyxy[:, 0] + w / 2, xyxy[:, 1] + h / 2, w / h, h], axis=1)


def _to_xyxy(state: np.ndarray) -> np.ndarray:
    """(n, 4) xyxy px from (n, >=4) states (cx, cy, a, h, ...)."""
    cx, cy, a, h = state[:, 0], state[:, 1], state[:, 2], state[:, 3]
    w = a * h
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)


def _h_scale(mean: np.ndarray) -> np.ndarray:
    """Box height (px) that scales the noise, floored at 1 px so a shrinking box stays well posed."""
    return np.maximum(np.abs(mean[:, 3]), 1.0)


def kf_initiate(z: np.ndarray, std_vel: float = _STD_VEL) -> tuple[np.ndarray, np.ndarray]:
    """Mean (n, 8) and covariance (n, 8, 8) from measurements z (n, 4) = (cx, cy, a, h)."""
    h = np.maximum(z[:, 3], 1.0)
    mean = np.concatenate([z, np.zeros_like(z)], axis=1)
    p, v = 2 * _STD_POS * h, 10 * std_vel * h
    std = np.stack([p, p, np.full_like(h, 1e-2), p, v, v, np.full_like(h, 1e-5), v], axis=1)
    return mean, np.einsum("ni,ij->nij", std ** 2, np.eye(8))


def kf_predict(mean: np.ndarray, cov: np.ndarray, std_vel: float = _STD_VEL) -> tuple[np.ndarray, np.ndarray]:
    """One frame ahead for all n tracks at once; ``std_vel``: velocity noise per px of box height."""
    h = _h_scale(mean)
    p, v = _STD_POS * h, std_vel * h
    q = np.stack([p, p, np.full_like(h, 1e-2), p, v, v, np.full_like(h, 1e-5), v], axis=1) ** 2
    mean = mean @ _F.T
    cov = _F @ cov @ _F.T + np.einsum("ni,ij->nij", q, np.eye(8))
    return mean, cov


def kf_update(mean: np.ndarray, cov: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Correct n predicted states with measurements z (n, 4) = (cx, cy, a, h)."""
    p = _STD_POS * _h_scale(mean)
    r = np.stack([p, p, np.full_like(p, 1e-1), p], axis=1) ** 2
    s = _H @ cov @ _H.T + np.einsum("ni,ij->nij", r, np.eye(4))
    pht = cov @ _H.T                                     # (n, 8, 4)
    gain = np.linalg.solve(s, pht.transpose(0, 2, 1)).transpose(0, 2, 1)
    innov = z - mean[:, :4]
    mean = mean + np.einsum("nij,nj->ni", gain, innov)
    cov = cov - gain @ s @ gain.transpose(0, 2, 1)
    return mean, 0.5 * (cov + cov.transpose(0, 2, 1))


class _Track:
    __slots__ = ("id", "mean", "cov", "score", "class_scores", "det_index", "hits",
                 "start_frame", "last_frame", "lost", "confirmed")

    def __init__(self, tid: int, mean, cov, frame: int, confirmed: bool):
        self.id, self.mean, self.cov = tid, mean, cov
        self.score, self.class_scores, self.det_index, self.hits = 0.0, {}, -1, 0
        self.start_frame = self.last_frame = frame
        self.lost, self.confirmed = False, confirmed

    def record(self, score: float, cls: int, row: int, frame: int) -> None:
        self.score, self.det_index, self.last_frame = score, row, frame
        self.class_scores[cls] = self.class_scores.get(cls, 0.0) + score
        self.hits += 1
        self.lost = False

    def class_id(self) -> int:
        return max(self.class_scores.items(), key=lambda kv: (kv[1], -kv[0]))[0]


def _buffered(xyxy: np.ndarray, scale: float) -> np.ndarray:
    """Boxes grown by ``scale`` of their width and height on each side (buffered IoU)."""
    if scale <= 0:
        return xyxy
    w, h = xyxy[:, 2] - xyxy[:, 0], xyxy[:, 3] - xyxy[:, 1]
    grow = np.stack([-w, -h, w, h], axis=1) * scale
    return xyxy + grow


def _match(tracks: list[_Track], boxes: np.ndarray, min_iou: float, buffer: float = 0.0):
    """Pairs (track index, box index) by min-cost (1 − IoU) assignment with IoU >= min_iou; the
    IoU of the predicted and the detected boxes each grown by ``buffer`` of their size per side."""
    if not tracks or len(boxes) == 0:
        return [], list(range(len(tracks))), list(range(len(boxes)))
    iou = iou_xyxy(_buffered(_to_xyxy(np.stack([t.mean for t in tracks])), buffer), _buffered(boxes, buffer))
    ok = iou >= min_iou
    rows, cols = linear_sum_assignment(np.where(ok, 1.0 - iou, _FORBIDDEN))
    pairs = [(int(r), int(c)) for r, c in zip(rows, cols) if ok[r, c]]
    mt, md = {r for r, _ in pairs}, {c for _, c in pairs}
    return (pairs, [i for i in range(len(tracks)) if i not in mt],
            [j for j in range(len(boxes)) if j not in md])


class ByteTracker:
    """ByteTrack over a stream of frames of detector boxes (px); one :meth:`update` per frame.
    Settings: the ``camera_tracking`` section ``ct`` at ``rate_hz`` (Hz, ``camera.rate_hz``), which
    makes ``buffer_s`` (s) :attr:`buffer_frames` and ``velocity_diffusion`` (1/s^1.5, a random
    walk's σ over 1 s) the per-frame velocity noise :attr:`velocity_noise`, diffusion·rate^-1.5."""

    def __init__(self, ct, rate_hz: float):
        self.ct = ct
        rate = float(rate_hz)
        self.buffer_frames = max(1, round(ct.buffer_s * rate))  # a lost track is kept this many frames
        self.velocity_noise = float(ct.velocity_diffusion) * rate ** -1.5  # per px of box height, per frame
        self._next_id = 1
        self.reset()

    def reset(self) -> None:
        """Drop all tracks and counts; the next frame is a first frame. Ids keep increasing."""
        self._tracks: list[_Track] = []
        self._frame = 0
        self._counts = {"frames": 0, "boxes_bad": 0, "boxes_small": 0,
                        "tracks_started": 0, "tracks_removed": 0}

    @property
    def counts(self) -> dict:
        """Totals since the last reset: frames, boxes_bad, boxes_small, tracks_started, tracks_removed."""
        return dict(self._counts)

    def _clean(self, xyxy, scores, class_ids):
        """Valid rows: boxes (k, 4), scores (k,), classes (k,), original row indices (k,)."""
        b = np.asarray(xyxy, dtype=float)
        s = np.asarray(scores, dtype=float).reshape(-1)
        c = np.asarray(class_ids, dtype=float).reshape(-1)
        if b.size == 0 and b.ndim <= 2 and (b.ndim < 2 or b.shape[-1] in (0, 4)):
            b = b.reshape(0, 4)
        if b.ndim != 2 or b.shape[1] != 4:
            raise ValueError(f"ByteTracker.update: xyxy must be (n, 4), got shape {b.shape}")
        if not (len(b) == len(s) == len(c)):
            raise ValueError(f"ByteTracker.update: lengths differ: xyxy {len(b)}, scores {len(s)}, "
                             f"class_ids {len(c)}")
        with np.errstate(invalid="ignore"):
            finite = np.isfinite(b).all(axis=1) & np.isfinite(s) & np.isfinite(c)
            w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
            good = finite & (w > 0) & (h > 0)
            small = good & ((w < self.ct.min_box_px) | (h < self.ct.min_box_px))
        self._counts["boxes_bad"] += int((~good).sum())
        self._counts["boxes_small"] += int(small.sum())
        keep = np.flatnonzero(good & ~small & (s >= self.ct.low_score))
        return b[keep], s[keep], c[keep].astype(int), keep

    def update(self, xyxy, scores, class_ids) -> list[BoxTrack]:
        """One frame: xyxy (n, 4) px, scores (n,), class_ids (n,) int (n may be 0).

        Returns the confirmed tracks matched in this frame, sorted by id.
        """
        p = self.ct
        boxes, sc, cls, rows = self._clean(xyxy, scores, class_ids)
        self._frame += 1
        self._counts["frames"] += 1
        frame = self._frame

        if self._tracks:
            mean = np.stack([t.mean for t in self._tracks])
            for i, t in enumerate(self._tracks):
                if t.lost:
                    mean[i, 7] = 0.0  # a lost box keeps its size, as in ByteTrack
            mean, cov = kf_predict(mean, np.stack([t.cov for t in self._tracks]), self.velocity_noise)
            for i, t in enumerate(self._tracks):
                t.mean, t.cov = mean[i], cov[i]

        high = np.flatnonzero(sc >= p.high_score)
        low = np.flatnonzero(sc < p.high_score)
        matches: list[tuple[_Track, int]] = []  # (track, index into boxes)

        # Stage 1: confirmed tracked + lost tracks vs high boxes.
        pool = [t for t in self._tracks if t.confirmed]
        pairs, un_t, un_h = _match(pool, boxes[high], p.match_iou, p.buffer_scale)
        matches += [(pool[i], int(high[j])) for i, j in pairs]
        high_left = high[un_h]
        # Stage 2: tracked tracks still unmatched vs low boxes; the rest become lost.
        rest = [pool[i] for i in un_t if not pool[i].lost]
        pairs, un_t, _ = _match(rest, boxes[low], p.low_match_iou, p.buffer_scale)
        matches += [(rest[i], int(low[j])) for i, j in pairs]
        for i in un_t:
            rest[i].lost = True
        # Stage 3: unconfirmed tracks vs the high boxes left; unmatched ones are removed.
        unconf = [t for t in self._tracks if not t.confirmed]
        pairs, un_t, un_h = _match(unconf, boxes[high_left], p.unconfirmed_match_iou, p.buffer_scale)
        matches += [(unconf[i], int(high_left[j])) for i, j in pairs]
        for i, _ in pairs:
            unconf[i].confirmed = True
        dead = {id(unconf[i]) for i in un_t}
        high_left = high_left[un_h]

        if matches:
            tr = [t for t, _ in matches]
            idx = np.array([j for _, j in matches])
            mean, cov = kf_update(np.stack([t.mean for t in tr]), np.stack([t.cov for t in tr]),
                                  _to_cxcyah(boxes[idx]))
            for k, (t, j) in enumerate(matches):
                t.mean, t.cov = mean[k], cov[k]
                t.record(float(sc[j]), int(cls[j]), int(rows[j]), frame)

        dead |= {id(t) for t in self._tracks if t.lost and frame - t.last_frame > self.buffer_frames}
        self._counts["tracks_removed"] += len(dead)
        self._tracks = [t for t in self._tracks if id(t) not in dead]

        born = high_left[sc[high_left] >= p.new_track_score]
        if len(born):
            mean, cov = kf_initiate(_to_cxcyah(boxes[born]), self.velocity_noise)
            for k, j in enumerate(born):
                t = _Track(self._next_id, mean[k], cov[k], frame, confirmed=frame == 1)
                t.record(float(sc[j]), int(cls[j]), int(rows[j]), frame)
                self._next_id += 1
                self._tracks.append(t)
            self._counts["tracks_started"] += len(born)

        out = [BoxTrack(id=t.id, xyxy=_to_xyxy(t.mean[None])[0], score=t.score,
                        class_id=t.class_id(), det_index=t.det_index, hits=t.hits,
                        age_frames=frame - t.start_frame)
               for t in self._tracks if t.confirmed and t.last_frame == frame]
        return sorted(out, key=lambda bt: bt.id)

    def predicted(self) -> list[tuple[int, np.ndarray]]:
        """(id, xyxy px) of every live track (tracked, unconfirmed, lost) predicted to the next frame."""
        out = []
        for t in sorted(self._tracks, key=lambda t: t.id):
            m = t.mean.copy()
            if t.lost:
                m[7] = 0.0
            out.append((t.id, _to_xyxy((_F @ m)[None])[0]))
        return out
