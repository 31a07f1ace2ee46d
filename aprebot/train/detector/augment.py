"""The model-input frame of a training image (384×224 px): the runtime's letterbox
(:func:`letterbox_params`) and, for training, its random augmentation (:func:`prepare`).

Augmentation: horizontal flips, random scale 0.65–1.5 and shift (else the runtime's plain
letterbox), HSV jitter, noise, blur; boxes (xyxy px) follow and are clipped to the canvas.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from aprebot.train.detector.model import IMGSZ_WH

__all__ = ["letterbox_params", "prepare"]


def letterbox_params(w: int, h: int, imgsz=IMGSZ_WH) -> tuple[float, int, int, int, int]:
    """The runtime's letterbox (as ultralytics): scale, new width, height, left and top pad."""
    W, H = imgsz
    r = min(W / w, H / h)
    nw, nh = int(round(w * r)), int(round(h * r))
    return r, nw, nh, int(round((W - nw) / 2 - 0.1)), int(round((H - nh) / 2 - 0.1))


def _hsv_jitter(img: np.ndarray, rng, gains=(0.03, 0.5, 0.4)) -> np.ndarray:
    hg, sg, vg = rng.uniform(-1, 1, 3) * gains + (0.0, 1.0, 1.0)
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)
    x = np.arange(256, dtype=np.float32)
    lut_h = ((x + hg * 180.0) % 180).astype(np.uint8)
    lut_s = np.clip(x * sg, 0, 255).astype(np.uint8)
    lut_v = np.clip(x * vg, 0, 255).astype(np.uint8)
    hsv = cv2.merge((cv2.LUT(hsv[..., 0], lut_h), cv2.LUT(hsv[..., 1], lut_s), cv2.LUT(hsv[..., 2], lut_v)))
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def prepare(img: np.ndarray, boxes: np.ndarray, rng=None, imgsz=IMGSZ_WH) -> tuple[np.ndarray, np.ndarray]:
    """``img`` in the model's input frame and its boxes there: the runtime letterbox when
    ``rng`` is None, else a random augmentation of it. Boxes are clipped to the canvas."""
    W, H = imgsz
    h, w = img.shape[:2]
    r, nw, nh, left, top = letterbox_params(w, h, imgsz)
    boxes = boxes.astype(np.float32).reshape(-1, 4).copy()
    if rng is not None and rng.random() < 0.6:
        f = math.exp(rng.uniform(math.log(0.65), math.log(1.5)))
        r2 = r * f
        tx = (W - w * r2) / 2 + rng.uniform(-0.3, 0.3) * W
        ty = (H - h * r2) / 2 + rng.uniform(-0.3, 0.3) * H
        # box edges map as x' = r2·x + tx; warpAffine maps pixel centres: offset tx − 0.5 + 0.5·r2
        M = np.array([[r2, 0.0, tx - 0.5 + 0.5 * r2], [0.0, r2, ty - 0.5 + 0.5 * r2]], dtype=np.float64)
        canvas = cv2.warpAffine(img, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                borderValue=(114, 114, 114))
        boxes[:, [0, 2]] = boxes[:, [0, 2]] * r2 + tx
        boxes[:, [1, 3]] = boxes[:, [1, 3]] * r2 + ty
    else:
        canvas = np.full((H, W, 3), 114, dtype=np.uint8)
        canvas[top:top + nh, left:left + nw] = img if (nw, nh) == (w, h) else \
            cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR)
        boxes[:, [0, 2]] = boxes[:, [0, 2]] * r + left
        boxes[:, [1, 3]] = boxes[:, [1, 3]] * r + top
    if rng is not None:
        if rng.random() < 0.5:
            canvas = canvas[:, ::-1]
            boxes[:, [0, 2]] = W - boxes[:, [2, 0]]
        if rng.random() < 0.8:
            canvas = _hsv_jitter(np.ascontiguousarray(canvas), rng)
        if rng.random() < 0.3:
            noise = rng.normal(0.0, rng.uniform(1.0, 6.0), canvas.shape).astype(np.float32)
            canvas = np.clip(canvas.astype(np.float32) + noise, 0, 255).astype(np.uint8)
        if rng.random() < 0.1:
            canvas = cv2.GaussianBlur(np.ascontiguousarray(canvas), (3, 3), 0)
    boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, W)
    boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, H)
    return np.ascontiguousarray(canvas), boxes
