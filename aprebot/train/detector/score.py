"""mAP@0.5 of a detector on held-out renders (:func:`evaluate_model`), its arithmetic
(:func:`score_detections`, :func:`average_precision`) and its text (:func:`format_score`); boxes xyxy px.

:func:`evaluate_model` runs the exported ONNX through ``YoloOnnxDetector`` on held-out renders
(score floor 0.01, 100 boxes, the config's NMS IoU); per class, COCO-style matching at IoU 0.5
(highest score first, each ground truth matched once, duplicates are false positives) and
101-point interpolated AP, mean over the classes. Ground-truth boxes under
:data:`MIN_BOX_SIDE_PX` on the short side or :data:`MIN_BOX_AREA_PX` in area (original image
pixels) are ignore regions: a detection mostly on one (≥ 50 % of its area inside the region,
grown to at least :data:`IGNORE_REGION_PX` a side) is neither TP nor FP. The mAP with every
visible box scored is reported beside it.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Sequence

import numpy as np

from aprebot.core.geometry import iou_xyxy
from aprebot.train.detector.data import DetectionSet

__all__ = ["MIN_BOX_SIDE_PX", "MIN_BOX_AREA_PX", "IGNORE_REGION_PX", "IOU_MATCH", "RECALL_SCORE", "evaluate_model",
           "score_detections", "recall_at", "average_precision", "is_ignored", "format_score"]

MIN_BOX_SIDE_PX = 6.0  #: evaluation: a ground truth with a shorter side than this is an ignore region
MIN_BOX_AREA_PX = 40.0  #: evaluation: ... or a smaller area (px², original image)
IGNORE_REGION_PX = 12.0  #: an ignore region is grown to at least this a side for matching
IOU_MATCH = 0.5
RECALL_SCORE = 0.5  #: recall is counted over boxes scoring at least this (ByteTrack's camera_tracking.high_score)


def _ioa(a: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """Fraction of each (n, 4) box ``a`` inside each of (m, 4) ``regions``."""
    if not len(a) or not len(regions):
        return np.zeros((len(a), len(regions)))
    iw = np.clip(np.minimum(a[:, None, 2], regions[None, :, 2]) - np.maximum(a[:, None, 0], regions[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, None, 3], regions[None, :, 3]) - np.maximum(a[:, None, 1], regions[None, :, 1]), 0, None)
    area = np.maximum((a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1]), 1e-9)
    return iw * ih / area[:, None]


def is_ignored(boxes: np.ndarray) -> np.ndarray:
    """Which ground-truth boxes (original px) are ignore regions (too small to score)."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    w, h = boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]
    return (np.minimum(w, h) < MIN_BOX_SIDE_PX) | (w * h < MIN_BOX_AREA_PX)


def _grow(boxes: np.ndarray, side: float) -> np.ndarray:
    out = boxes.astype(np.float64).copy()
    for lo, hi in ((0, 2), (1, 3)):
        c = (out[:, lo] + out[:, hi]) / 2
        half = np.maximum((out[:, hi] - out[:, lo]) / 2, side / 2)
        out[:, lo], out[:, hi] = c - half, c + half
    return out


def average_precision(tp: np.ndarray, scores: np.ndarray, n_gt: int) -> float:
    """101-point interpolated AP (COCO) of detections (TP flags, scores) against ``n_gt``."""
    if n_gt == 0:
        return float("nan")
    if not len(tp):
        return 0.0
    order = np.argsort(-scores, kind="stable")
    tp = tp[order].astype(np.float64)
    ctp, cfp = np.cumsum(tp), np.cumsum(1.0 - tp)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1e-12)
    precision = np.maximum.accumulate(precision[::-1])[::-1]  # the envelope
    points = np.linspace(0.0, 1.0, 101)
    idx = np.searchsorted(recall, points, side="left")
    return float(np.mean(np.where(idx < len(precision), precision[np.minimum(idx, len(precision) - 1)], 0.0)))


def score_detections(dets: list, data: DetectionSet, ignore_small: bool = True) -> dict:
    """AP@0.5 per class and their mean. ``dets[i]``: (xyxy (n, 4), score (n,), labels) of
    image i; ground-truth classes are matched to detection labels by name."""
    per_class = {}
    for c, name in enumerate(data.class_names):
        tp_all, sc_all, n_gt, n_ign = [], [], 0, 0
        for i, (xyxy, score, labels) in enumerate(dets):
            gt = data.boxes[i][data.classes[i] == c]
            ign = is_ignored(gt) if ignore_small else np.zeros(len(gt), bool)
            g_ok, g_ign = gt[~ign], _grow(gt[ign], IGNORE_REGION_PX)
            n_gt += len(g_ok)
            n_ign += int(ign.sum())
            sel = np.array([lab == name for lab in labels], dtype=bool)
            d, s = xyxy[sel], score[sel]
            order = np.argsort(-s, kind="stable")
            d, s = d[order], s[order]
            iou = iou_xyxy(d, g_ok)
            ioa = _ioa(d, g_ign)
            matched = np.zeros(len(g_ok), bool)
            for k in range(len(d)):
                if len(g_ok):
                    cand = np.where(matched, -1.0, iou[k])
                    j = int(np.argmax(cand))
                    if cand[j] >= IOU_MATCH:
                        matched[j] = True
                        tp_all.append(1.0)
                        sc_all.append(s[k])
                        continue
                if len(g_ign) and ioa[k].max() >= 0.5:
                    continue  # on an ignore region: neither TP nor FP
                tp_all.append(0.0)
                sc_all.append(s[k])
        ap = average_precision(np.asarray(tp_all), np.asarray(sc_all), n_gt)
        per_class[name] = {"ap50": None if math.isnan(ap) else round(ap, 4), "ground_truth": n_gt,
                           "ignored": n_ign, "detections": len(tp_all), "true_positives": int(sum(tp_all))}
    aps = [v["ap50"] for v in per_class.values() if v["ap50"] is not None]
    return {"map50": round(float(np.mean(aps)), 4) if aps else None, "per_class": per_class}


def recall_at(dets: list, data: DetectionSet, score_min: float = RECALL_SCORE, iou_min: float = IOU_MATCH) -> dict:
    """Per class: the share of the scored (not ignored) ground-truth boxes that a detection of
    that class scoring at least ``score_min`` overlaps by IoU >= ``iou_min`` (None: no box)."""
    out = {}
    for c, name in enumerate(data.class_names):
        found = n_gt = 0
        for i, (xyxy, score, labels) in enumerate(dets):
            gt = data.boxes[i][data.classes[i] == c]
            gt = gt[~is_ignored(gt)]
            n_gt += len(gt)
            sel = np.array([lab == name for lab in labels], dtype=bool) & (np.asarray(score) >= score_min)
            if len(gt) and sel.any():
                found += int((iou_xyxy(gt, xyxy[sel]).max(axis=1) >= iou_min).sum())
        out[name] = round(found / n_gt, 4) if n_gt else None
    return out


def evaluate_model(model_path, data: DetectionSet, class_map: Sequence[str] | None = None, *, score_min: float = 0.01,
                   nms_iou: float = 0.6, max_detections: int = 100, progress: Callable | None = None) -> dict:
    """mAP@0.5 of an ONNX model on ``data``, run through ``YoloOnnxDetector`` (as deployed).
    ``class_map`` defaults to the data set's class names mapped to themselves."""
    from aprebot.perception.camera.detector import YoloOnnxDetector

    class_map = list(class_map) if class_map else [f"{n}:{n}" for n in data.class_names]
    det = YoloOnnxDetector(model_path, class_map, score_min=score_min, nms_iou=nms_iou,
                           max_detections=max_detections, threads=1)
    dets, times = [], []
    for img in data.images:
        t = time.perf_counter()
        d = det.detect(img)
        times.append(time.perf_counter() - t)
        dets.append((d.xyxy, d.score, d.label))
    out = score_detections(dets, data)
    every = score_detections(dets, data, ignore_small=False)
    out["recall"] = {"score_min": RECALL_SCORE, "iou": IOU_MATCH, "per_class": recall_at(dets, data)}
    out["map50_no_ignore"] = every["map50"]
    out["per_class_no_ignore"] = {k: v["ap50"] for k, v in every["per_class"].items()}
    sizes: dict = {}
    for img in data.images:
        key = f"{img.shape[1]}x{img.shape[0]}"
        sizes[key] = sizes.get(key, 0) + 1
    out.update(images=len(data), image_sizes=sizes, model_labels=list(det.labels),
               thresholds={"score_min": score_min, "nms_iou": nms_iou, "max_detections": max_detections,
                           "iou_match": IOU_MATCH, "ignore_below_side_px": MIN_BOX_SIDE_PX,
                           "ignore_below_area_px2": MIN_BOX_AREA_PX},
               detect_ms_median_unpinned=round(1e3 * float(np.median(times)), 2) if times else None)
    return out


def format_score(score: dict) -> str:
    """mAP overall and per class as text lines."""
    lines = [f"mAP@0.5 {score['map50'] if score['map50'] is not None else 'n/a'} on {score['images']} held-out "
             f"images ({', '.join(f'{k}: {v}' for k, v in score['image_sizes'].items())})"]
    for name, v in score["per_class"].items():
        ap = "n/a" if v["ap50"] is None else f"{v['ap50']:.3f}"
        lines.append(f"  {name:6s} AP@0.5 {ap}  ({v['ground_truth']} boxes scored, {v['ignored']} ignored as "
                     f"smaller than {MIN_BOX_SIDE_PX:g} px / {MIN_BOX_AREA_PX:g} px², {v['true_positives']} found)")
    lines.append(f"  without ignore regions (every visible box): mAP@0.5 {score['map50_no_ignore']}")
    return "\n".join(lines)
