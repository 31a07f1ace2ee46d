"""Axis-aligned box overlap: the one numpy IoU of the project, in 2-D (image boxes, px) and 3-D
(LiDAR cluster boxes, m). Training's differentiable GIoU (torch) stays in :mod:`aprebot.train`."""

from __future__ import annotations

import numpy as np

__all__ = ["box_iou", "iou_xyxy"]


def box_iou(amin: np.ndarray, amax: np.ndarray, bmin: np.ndarray, bmax: np.ndarray) -> np.ndarray:
    """(n, m) IoU of axis-aligned boxes given by their corners: a (n, d) min and max, b (m, d),
    any dimension d (2: image px, 3: metres). A degenerate or inverted box has no volume and
    overlaps nothing (IoU 0). Computed in the inputs' own precision (float32 boxes stay float32)."""
    amin, amax, bmin, bmax = (np.asarray(x) for x in (amin, amax, bmin, bmax))
    lo = np.maximum(amin[:, None, :], bmin[None, :, :])
    hi = np.minimum(amax[:, None, :], bmax[None, :, :])
    inter = np.prod(np.clip(hi - lo, 0.0, None), axis=2)
    va = np.prod(np.clip(amax - amin, 0.0, None), axis=1)[:, None]
    vb = np.prod(np.clip(bmax - bmin, 0.0, None), axis=1)[None, :]
    union = va + vb - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def iou_xyxy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, m) IoU of image boxes a (n, 4) and b (m, 4) as (x1, y1, x2, y2) px."""
    a = np.asarray(a).reshape(-1, 4)
    b = np.asarray(b).reshape(-1, 4)
    return box_iou(a[:, :2], a[:, 2:], b[:, :2], b[:, 2:])
