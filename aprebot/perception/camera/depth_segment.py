"""Depth BFS instance segmentation (Alg. 2, lines 4–7): a mask of depth-consistent pixels grown
from the centre of a detection box on the aligned depth image.

The growth is ``cv2.floodFill`` with a floating range (a pixel joins when its depth differs from
its already-filled neighbour's by less than τ_depth, 4-connectivity), restricted to the box grown
by ``roi_grow`` of its size on each side (a detector's box is often a little tight).
Depth holes (0 or non-finite) never join: they are walls in the fill's mask, and so are the
pixels that see the floor (:class:`Floor`, from the camera pose and the ground height). When the centre
pixel is a hole, or lies clearly behind the object (the gap between a person's arm and body, a
diagonal stick), the seed falls back to the valid pixel nearest the centre among the nearest
quarter of depths in a central window. Depths are planar z (m) in the camera optical frame;
pixel coordinates are (u right, v down) of the full image.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from aprebot.core.frames import CameraIntrinsics

__all__ = ["Segment", "Floor", "valid_depth", "choose_seed", "segment_box"]


@dataclass(frozen=True)
class Segment:
    """A mask: pixel columns ``u`` and rows ``v`` (full image), their depths ``z`` (m), the seed
    pixel, whether the centre was replaced by a fallback seed, and whether the mask reaches each
    edge of the region it could grow in (the grown box clipped to the image) or the box reaches
    that edge of the image (``touches`` = (left, top, right, bottom): the object may go on
    beyond)."""

    u: np.ndarray
    v: np.ndarray
    z: np.ndarray
    seed: tuple[int, int]
    fallback_seed: bool
    touches: tuple[bool, bool, bool, bool]

    def __len__(self) -> int:
        return int(self.u.shape[0])


@dataclass(frozen=True)
class Floor:
    """Which pixels see the floor: those whose depth puts them lower than ``min_z_m`` (W) for the
    camera at pose W ← optical (rotation ``R``, position ``t``) with intrinsics ``K``: a
    :class:`CameraIntrinsics` (its lens distortion bends the per-pixel rays) or a pinhole
    (fx, fy, cx, cy). They are walls of the fill, like holes: a person's mask would otherwise
    spread from their feet over the floor."""

    R: np.ndarray
    t: np.ndarray
    K: CameraIntrinsics | tuple[float, float, float, float]
    min_z_m: float

    def mask(self, x0: int, y0: int, depth_roi: np.ndarray) -> np.ndarray:
        """(h, w) bool: the floor pixels of the ROI whose top-left pixel is (x0, y0)."""
        h, w = depth_roi.shape
        k = self.K
        if isinstance(k, CameraIntrinsics) and k.has_distortion:
            if x0 >= 0 and y0 >= 0 and x0 + w <= k.width and y0 + h <= k.height:
                gx, gy = k.normalized_grid()
                x, y = gx[y0:y0 + h, x0:x0 + w], gy[y0:y0 + h, x0:x0 + w]
            else:  # an ROI beyond the calibrated image (a size mismatch): its own rays
                u, v = np.meshgrid(np.arange(x0, x0 + w, dtype=float), np.arange(y0, y0 + h, dtype=float))
                x, y = (c.reshape(h, w) for c in k.normalized(u, v))
            with np.errstate(invalid="ignore"):
                return depth_roi * (self.R[2, 0] * x + self.R[2, 1] * y + self.R[2, 2]) + self.t[2] < self.min_z_m
        fx, fy, cx, cy = (k.fx, k.fy, k.cx, k.cy) if isinstance(k, CameraIntrinsics) else k
        a = self.R[2, 0] * (np.arange(x0, x0 + w) - cx) / fx  # world z of the ray per unit depth
        b = self.R[2, 1] * (np.arange(y0, y0 + h) - cy) / fy + self.R[2, 2]
        with np.errstate(invalid="ignore"):
            return depth_roi * (b[:, None] + a[None, :]) + self.t[2] < self.min_z_m


def valid_depth(depth_m: np.ndarray) -> np.ndarray:
    """Pixels with a depth: finite and > 0 (a hole is 0, NaN or inf)."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth_m) & (depth_m > 0)


def _box_px(xyxy, width: int, height: int, grow: float = 0.0) -> tuple[int, int, int, int] | None:
    """Integer pixel bounds [x0, x1) × [y0, y1) of a box grown by ``grow`` of its size on each
    side, clipped to the image; None if empty."""
    x1, y1, x2, y2 = (float(c) for c in xyxy)
    if not all(np.isfinite((x1, y1, x2, y2))):
        return None
    gx, gy = grow * max(x2 - x1, 0.0), grow * max(y2 - y1, 0.0)
    x1, x2, y1, y2 = x1 - gx, x2 + gx, y1 - gy, y2 + gy
    x0, y0 = max(0, int(np.floor(x1))), max(0, int(np.floor(y1)))
    xe, ye = min(width, int(np.ceil(x2)) + 1), min(height, int(np.ceil(y2)) + 1)
    if xe - x0 < 1 or ye - y0 < 1:
        return None
    return x0, y0, xe, ye


def choose_seed(depth_roi: np.ndarray, valid_roi: np.ndarray, centre: tuple[int, int], window: float,
                tol_m: float) -> tuple[tuple[int, int], bool] | None:
    """The seed (col, row) within the ROI and whether it is a fallback: the centre if it has a
    depth not clearly behind the near part of the central window (more than 3 τ behind its
    nearest quarter of depths); else the valid pixel nearest the centre among that window's nearest quarter of
    depths (the whole ROI when the window has none). None when the ROI has no depth at all."""
    h, w = depth_roi.shape
    cu, cv = centre
    hw, hh = max(1, int(round(0.5 * window * w))), max(1, int(round(0.5 * window * h)))
    r0, r1, c0, c1 = max(0, cv - hh), min(h, cv + hh + 1), max(0, cu - hw), min(w, cu + hw + 1)
    win_valid = valid_roi[r0:r1, c0:c1]
    if not win_valid.any():
        r0, r1, c0, c1 = 0, h, 0, w
        win_valid = valid_roi
        if not win_valid.any():
            return None
    win_z = depth_roi[r0:r1, c0:c1][win_valid]
    near = float(np.quantile(win_z, 0.25))
    if valid_roi[cv, cu] and depth_roi[cv, cu] <= near + 3.0 * tol_m:
        return (cu, cv), False
    near += tol_m
    rows, cols = np.nonzero(win_valid & (depth_roi[r0:r1, c0:c1] <= near))
    rows, cols = rows + r0, cols + c0
    k = int(np.argmin((rows - cv) ** 2 + (cols - cu) ** 2))
    return (int(cols[k]), int(rows[k])), True


def segment_box(depth_m: np.ndarray, xyxy, cs, floor: Floor | None = None) -> Segment | None:
    """The depth-consistent mask of the object in box ``xyxy`` (x1, y1, x2, y2 px), or None when
    the box is empty, has no depth, or the mask has fewer than ``min_pixels`` pixels; pixels of
    the ``floor`` never join. Settings: the ``camera_state`` section ``cs`` (``depth_tol_m``,
    ``roi_grow``, ``max_depth_span_m``, ``seed_window``, ``min_pixels``)."""
    height, width = depth_m.shape
    bounds = _box_px(xyxy, width, height, cs.roi_grow)
    if bounds is None or _box_px(xyxy, width, height) is None:
        return None
    x0, y0, xe, ye = bounds
    roi = np.ascontiguousarray(depth_m[y0:ye, x0:xe], dtype=np.float32)
    valid = valid_depth(roi)
    if floor is not None:
        valid &= ~floor.mask(x0, y0, roi)
    h, w = roi.shape
    x1, y1, x2, y2 = (float(c) for c in xyxy)
    centre = (min(w - 1, max(0, int(round(0.5 * (x1 + x2))) - x0)),
              min(h - 1, max(0, int(round(0.5 * (y1 + y2))) - y0)))
    seed = choose_seed(roi, valid, centre, cs.seed_window, cs.depth_tol_m)
    if seed is None:
        return None
    (su, sv), fallback = seed
    fill = np.where(valid, roi, np.float32(0.0))  # holes are walls of the mask, their value is moot
    mask = np.zeros((h + 2, w + 2), dtype=np.uint8)
    mask[1:-1, 1:-1][~valid] = 1  # non-zero mask pixels are never filled
    tol = float(cs.depth_tol_m)
    cv2.floodFill(fill, mask, (su, sv), 0.0, tol, tol, 4 | cv2.FLOODFILL_MASK_ONLY | (255 << 8))
    inside = mask[1:-1, 1:-1] == 255
    seed_z = float(roi[sv, su])
    inside &= roi <= seed_z + cs.max_depth_span_m
    rows, cols = np.nonzero(inside)
    if rows.size < cs.min_pixels:
        return None
    u, v = cols + x0, rows + y0
    # the object may go on beyond the region the fill had, or beyond the image where the box does
    edge = 1.0  # px: a box this close to the image border is cut off by it
    touches = (bool(cols.min() == 0 or x1 <= edge), bool(rows.min() == 0 or y1 <= edge),
               bool(cols.max() == w - 1 or x2 >= width - 1 - edge), bool(rows.max() == h - 1 or y2 >= height - 1 - edge))
    return Segment(u.astype(np.int32), v.astype(np.int32), roi[rows, cols].astype(np.float64),
                   (su + x0, sv + y0), fallback, touches)
