"""Training, ONNX export and mAP of the project's own 2-D detector (``aprebot train detector``).

Works on data-set folders rendered by :mod:`sim.detector_data` (``meta.json`` and
``shard-*.npz``; the format is documented there) and never imports the simulator; torch is
imported on first use.

**Model** (:func:`TinyYolo`): an anchor-free YOLO-style network for a fixed 384×224 input
(width × height: the sim camera's 424×240 letterboxes to 384×217, a 640×480 image to 299×224).
Backbone: conv-BN-ReLU stages (two plain stride-2 convolutions, then YOLOv8-style C2f residual
blocks from stride 8) down to stride 32 with an SPPF; neck: a top-down path to stride 8 and a
bottom-up one back to 32 (PAN); one head per stride 8, 16, 32, each two 3×3 convolutions and a
1×1 layer giving, per cell, a box (centre offset and log size in strides of the cell) and one
logit per class. The box decoding and the sigmoid are inside the graph, so the exported ONNX
has YOLOv8's layout — input ``images`` (1, 3, 224, 384) RGB in [0, 1], output ``output0``
(1, 4 + nc, 1764): cx, cy, w, h in input pixels and class scores — and
:class:`aprebot.perception.detector.YoloOnnxDetector` runs it exactly as a user's YOLO export.
(Measured at 384×224: ReLU and no residual block at stride 4 cost 0.02 mAP in a short run
against SiLU with one, and cut the onnxruntime call from 5.2 to 3.8 ms and raise training from
64 to 94 images/s; that bought the input size and the training length, which mattered most.)

**Targets and loss** (:func:`assign_targets`, :func:`detection_loss`): YOLOv8's task-aligned
assignment — a ground truth's candidates are the cells of the strides its size suits within its
box or near its centre (so that boxes smaller than a cell get some), its positives the 10 whose
current prediction scores highest on score^0.5·IoU^6. Class loss: quality focal loss (GFL)
with the IoU of the positive's predicted box as its target, so scores rank localisation and
come out near that IoU; box loss: GIoU plus L1 on the offsets and log sizes. Ground truths too
small to learn (under 3 px or 16 px² in the input) are "ignore" regions: no positive, no
negative loss. AdamW, linear warm-up then cosine decay, weight EMA, bf16 autocast where the CPU
supports it; seeded (``torch.manual_seed``, numpy), ``torch.set_num_threads(2)``. Augmentation: horizontal flips,
random scale 0.65–1.5 and shift (else the runtime's plain letterbox), HSV jitter, noise, blur.

**mAP@0.5** (:func:`evaluate_model`): runs the exported ONNX through ``YoloOnnxDetector`` on
held-out renders (score floor 0.01, 100 boxes, the config's NMS IoU); per class, COCO-style
matching at IoU 0.5 (highest score first, each ground truth matched once, duplicates are false
positives) and 101-point interpolated AP, mean over the classes. Ground-truth boxes under
:data:`MIN_BOX_SIDE_PX` on the short side or :data:`MIN_BOX_AREA_PX` in area (original image
pixels) are ignore regions: a detection mostly on one (≥ 50 % of its area inside the region,
grown to at least :data:`IGNORE_REGION_PX` a side) is neither TP nor FP. The mAP with every
visible box scored is reported beside it.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import cv2
import numpy as np

__all__ = ["IMGSZ_WH", "STRIDES", "MIN_BOX_SIDE_PX", "MIN_BOX_AREA_PX", "IGNORE_REGION_PX", "DetectionSet",
           "load_dataset", "TinyYolo", "TrainSettings", "train_model", "export_onnx", "write_metadata",
           "evaluate_model", "score_detections", "average_precision", "is_ignored", "measure_latency", "latency_images",
           "train_detector", "model_card_path", "format_score", "format_latency"]

IMGSZ_WH = (384, 224)  #: model input, width × height (px)
STRIDES = (8, 16, 32)
#: longer box side (input px) each stride may learn (wide overlaps: the assigner picks among them)
LEVEL_RANGES = ((0.0, 96.0), (24.0, 192.0), (64.0, 1e9))
TOPK = 10  #: positives per ground-truth box
MIN_BOX_SIDE_PX = 6.0  #: evaluation: a ground truth with a shorter side than this is an ignore region
MIN_BOX_AREA_PX = 40.0  #: evaluation: ... or a smaller area (px², original image)
IGNORE_REGION_PX = 12.0  #: an ignore region is grown to at least this a side for matching
TRAIN_MIN_SIDE_PX, TRAIN_MIN_AREA_PX = 3.0, 16.0  #: training: smaller boxes (input px) are ignore regions
IOU_MATCH = 0.5
LOG_WH_MAX = 5.0  #: box log-size clamp (strides): w ≤ e⁵ strides


# -- data ----------------------------------------------------------------------------------------


@dataclass
class DetectionSet:
    """Images (each (H, W, 3) uint8 RGB, sizes may differ) with per-image ``boxes`` (k, 4)
    float32 xyxy px and ``classes`` (k,) int64 into ``class_names``."""

    images: list
    boxes: list
    classes: list
    class_names: tuple[str, ...]
    meta: dict

    def __len__(self) -> int:
        return len(self.images)


def load_dataset(folder, images: int | None = None) -> DetectionSet:
    """The first ``images`` images (all when None) of a rendered data-set folder."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / "meta.json").read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{folder}: not a detector data set (meta.json: {exc})") from None
    shards = []
    for f in sorted(folder.glob("shard-*.npz")):
        try:
            a, b = (int(x) for x in f.stem.split("-")[1:3])
        except ValueError:
            continue
        shards.append((a, b, f))
    shards.sort()
    out = DetectionSet([], [], [], tuple(meta["classes"]), meta)
    want = images if images is not None else (shards[-1][1] if shards else 0)
    for a, b, f in shards:
        if a != len(out.images) or a >= want:
            break
        with np.load(f) as z:
            imgs, boxes, classes, owner = z["images"], z["boxes"], z["classes"], z["image"]
        for k in range(min(b, want) - a):
            sel = owner == k
            out.images.append(imgs[k])
            out.boxes.append(boxes[sel].astype(np.float32))
            out.classes.append(classes[sel].astype(np.int64))
    if len(out.images) < want:
        raise ValueError(f"{folder}: holds {len(out.images)} consecutive images from 0, {want} wanted")
    return out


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


# -- model ---------------------------------------------------------------------------------------


def _torch():
    import torch

    return torch


def _build_modules():
    """The torch classes (defined on first use, so importing this module needs no torch)."""
    torch = _torch()
    nn = torch.nn

    acts = {"silu": nn.SiLU, "relu": nn.ReLU}
    current = {"act": nn.SiLU}

    class Conv(nn.Sequential):
        def __init__(self, ci, co, k=3, s=1):
            super().__init__(nn.Conv2d(ci, co, k, s, k // 2, bias=False), nn.BatchNorm2d(co), current["act"](inplace=True))

    class C2f(nn.Module):
        """YOLOv8's C2f: split, a chain of residual 3×3-3×3 bottlenecks, concatenate, fuse."""

        def __init__(self, ci, co, n=1):
            super().__init__()
            h = co // 2
            self.cv1 = Conv(ci, 2 * h, 1)
            self.m = nn.ModuleList(nn.Sequential(Conv(h, h), Conv(h, h)) for _ in range(n))
            self.cv2 = Conv((2 + n) * h, co, 1)

        def forward(self, x):
            y = list(self.cv1(x).chunk(2, 1))
            for m in self.m:
                y.append(y[-1] + m(y[-1]))
            return self.cv2(torch.cat(y, 1))

    class SPPF(nn.Module):
        def __init__(self, c):
            super().__init__()
            self.cv1 = Conv(c, c // 2, 1)
            self.pool = nn.MaxPool2d(5, 1, 2)
            self.cv2 = Conv(c * 2, c, 1)

        def forward(self, x):
            x = self.cv1(x)
            y1 = self.pool(x)
            y2 = self.pool(y1)
            return self.cv2(torch.cat([x, y1, y2, self.pool(y2)], 1))

    class TinyYolo(nn.Module):
        """See the module docstring. ``forward`` returns the raw (B, N, 4 + nc) box parameters
        and class logits of the N cells of all strides while training, and the decoded
        (B, 4 + nc, N) of the ONNX layout once :attr:`export` is set. ``act``: 'relu' or
        'silu'; ``stem_block``: a C2f block at stride 4 too."""

        def __init__(self, nc: int, channels=(16, 24, 48, 64, 96), head_channels=(32, 48, 48),
                     imgsz=IMGSZ_WH, act: str = "relu", stem_block: bool = False):
            super().__init__()
            current["act"] = acts[act]
            c0, c1, c2, c3, c4 = channels
            self.nc, self.imgsz, self.channels, self.head_channels = nc, tuple(imgsz), tuple(channels), tuple(head_channels)
            self.act, self.stem_block = act, stem_block
            self.stem = nn.Sequential(Conv(3, c0, 3, 2), Conv(c0, c1, 3, 2), *([C2f(c1, c1)] if stem_block else []))
            self.down3 = nn.Sequential(Conv(c1, c2, 3, 2), C2f(c2, c2))
            self.down4 = nn.Sequential(Conv(c2, c3, 3, 2), C2f(c3, c3))
            self.down5 = nn.Sequential(Conv(c3, c4, 3, 2), C2f(c4, c4), SPPF(c4))
            self.up = nn.Upsample(scale_factor=2, mode="nearest")
            self.top4 = C2f(c4 + c3, c3)
            self.top3 = C2f(c3 + c2, c2)
            self.bot4_down, self.bot4 = Conv(c2, c2, 3, 2), C2f(c2 + c3, c3)
            self.bot5_down, self.bot5 = Conv(c3, c3, 3, 2), C2f(c3 + c4, c4)
            self.heads = nn.ModuleList(
                nn.Sequential(Conv(c, h), Conv(h, h), nn.Conv2d(h, 4 + nc, 1))
                for c, h in zip((c2, c3, c4), head_channels))
            self.export = False
            W, H = imgsz
            ax, ay, st = [], [], []
            for s in STRIDES:
                gy, gx = torch.meshgrid(torch.arange(H // s), torch.arange(W // s), indexing="ij")
                ax.append((gx.reshape(-1) + 0.5) * s)
                ay.append((gy.reshape(-1) + 0.5) * s)
                st.append(torch.full((gx.numel(),), float(s)))
            self.register_buffer("anchor_x", torch.cat(ax).float(), persistent=False)
            self.register_buffer("anchor_y", torch.cat(ay).float(), persistent=False)
            self.register_buffer("anchor_stride", torch.cat(st).float(), persistent=False)
            self._init_bias()

        def _init_bias(self):
            for head in self.heads:
                last = head[-1]
                nn.init.zeros_(last.bias)
                nn.init.normal_(last.weight, std=0.01)
                with torch.no_grad():
                    last.bias[4:] = -math.log((1 - 0.01) / 0.01)  # initial scores ~0.01

        def raw(self, x):
            """(B, N, 4 + nc): box parameters and class logits of every anchor."""
            x = self.stem(x)
            p3 = self.down3(x)
            p4 = self.down4(p3)
            p5 = self.down5(p4)
            t4 = self.top4(torch.cat([self.up(p5), p4], 1))
            t3 = self.top3(torch.cat([self.up(t4), p3], 1))
            b4 = self.bot4(torch.cat([self.bot4_down(t3), t4], 1))
            b5 = self.bot5(torch.cat([self.bot5_down(b4), p5], 1))
            return torch.cat([h(f).flatten(2) for h, f in zip(self.heads, (t3, b4, b5))], 2).transpose(1, 2)

        def decode_boxes(self, r):
            """(…, N, 4) box parameters → cx, cy, w, h in input pixels."""
            s = self.anchor_stride
            cx = self.anchor_x + r[..., 0] * s
            cy = self.anchor_y + r[..., 1] * s
            w = torch.exp(r[..., 2].clamp(max=LOG_WH_MAX)) * s
            h = torch.exp(r[..., 3].clamp(max=LOG_WH_MAX)) * s
            return torch.stack([cx, cy, w, h], -1)

        def forward(self, x):
            r = self.raw(x)
            if not self.export:
                return r
            boxes = self.decode_boxes(r[..., :4])
            return torch.cat([boxes, torch.sigmoid(r[..., 4:])], -1).transpose(1, 2)

    return TinyYolo


_CLASSES: dict = {}


def TinyYolo(*args, **kwargs):  # noqa: N802  (a class, built lazily)
    """The detector network (see the module docstring)."""
    if "TinyYolo" not in _CLASSES:
        _CLASSES["TinyYolo"] = _build_modules()
    return _CLASSES["TinyYolo"](*args, **kwargs)


# -- targets and loss --------------------------------------------------------------------------


def _box_iou_xywh(a, b, giou: bool = False):
    """Element-wise IoU (and GIoU) of (…, 4) cx, cy, w, h boxes."""
    torch = _torch()
    ax1, ay1 = a[..., 0] - a[..., 2] / 2, a[..., 1] - a[..., 3] / 2
    ax2, ay2 = a[..., 0] + a[..., 2] / 2, a[..., 1] + a[..., 3] / 2
    bx1, by1 = b[..., 0] - b[..., 2] / 2, b[..., 1] - b[..., 3] / 2
    bx2, by2 = b[..., 0] + b[..., 2] / 2, b[..., 1] + b[..., 3] / 2
    iw = (torch.minimum(ax2, bx2) - torch.maximum(ax1, bx1)).clamp(min=0)
    ih = (torch.minimum(ay2, by2) - torch.maximum(ay1, by1)).clamp(min=0)
    inter = iw * ih
    union = a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter + 1e-7
    iou = inter / union
    if not giou:
        return iou
    cw = torch.maximum(ax2, bx2) - torch.minimum(ax1, bx1)
    ch = torch.maximum(ay2, by2) - torch.minimum(ay1, by1)
    c_area = cw * ch + 1e-7
    return iou, iou - (c_area - union) / c_area


def assign_targets(model, raw, gt_boxes, gt_classes, gt_ignore, topk: int = TOPK):
    """Positives of a batch by task alignment (YOLOv8's TAL, with a centre region so that boxes
    smaller than a cell still get anchors). ``raw`` (B, N, 4 + nc) predictions; ``gt_*`` (B, G,
    …) padded with ignore = True where absent: boxes xyxy (input px), classes, ignore (too small,
    or padding). A ground truth's candidates are the anchors of its strides (by size) within
    its box or near its centre; its positives are the ``topk`` candidates with the highest
    score^0.5·IoU^6 of their current prediction; an anchor claimed twice goes to the box it
    overlaps most. Returns the index of each anchor's ground truth (B, N), the positive mask
    (B, N), and the anchors to leave out of the class loss (B, N: near an ignore region and not
    positive)."""
    torch = _torch()
    ax, ay, s = model.anchor_x, model.anchor_y, model.anchor_stride  # (N,)
    B, G = gt_classes.shape
    x1, y1, x2, y2 = gt_boxes.unbind(-1)  # (B, G)
    w, h = (x2 - x1).clamp(min=0), (y2 - y1).clamp(min=0)
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    size = torch.maximum(w, h)
    lo = torch.tensor([r[0] for r in LEVEL_RANGES], device=s.device)
    hi = torch.tensor([r[1] for r in LEVEL_RANGES], device=s.device)
    level = torch.bucketize(s, torch.tensor(STRIDES, dtype=s.dtype, device=s.device))  # (N,) level index
    in_level = (size[..., None] > lo[level]) & (size[..., None] <= hi[level])  # (B, G, N)
    dx, dy = (ax - cx[..., None]).abs(), (ay - cy[..., None]).abs()
    near = (dx <= (w[..., None] / 2).clamp(min=0.75 * s)) & (dy <= (h[..., None] / 2).clamp(min=0.75 * s))
    valid = ~gt_ignore
    cand = near & in_level & valid[..., None]
    with torch.no_grad():
        pred = model.decode_boxes(raw[..., :4].float())  # (B, N, 4) cx, cy, w, h
        gt_xywh = torch.stack([cx, cy, w.clamp(min=0.5), h.clamp(min=0.5)], -1)  # (B, G, 4)
        iou = _box_iou_xywh(pred[:, None], gt_xywh[:, :, None])  # (B, G, N)
        prob = torch.sigmoid(raw[..., 4:].float()).transpose(1, 2)  # (B, nc, N)
        score = torch.gather(prob, 1, gt_classes.clamp(min=0)[..., None].expand(B, G, prob.shape[2]))
        # ties (an untrained model) go to the anchors nearest the centre
        closeness = 1.0 - (dx / s + dy / s) / 64.0
        align = score.pow(0.5) * iou.pow(6.0) + 1e-9 * closeness
        align = torch.where(cand, align, torch.full_like(align, -1.0))
        k = min(topk, align.shape[2])
        top = align.topk(k, dim=2).indices
        chosen = torch.zeros_like(cand).scatter_(2, top, True) & cand
        # one box per anchor: the one its prediction overlaps most
        claim = torch.where(chosen, iou + 1e-6, torch.zeros_like(iou))
        best, gt_index = claim.max(dim=1)  # (B, N)
        positive = best > 0
        # ignore regions (grown by half a stride): no negative loss there
        pad = 0.5 * s
        inside_ign = ((ax >= x1[..., None] - pad) & (ax <= x2[..., None] + pad) & (ay >= y1[..., None] - pad)
                      & (ay <= y2[..., None] + pad) & gt_ignore[..., None] & (w * h > 0)[..., None]).any(dim=1)
    return gt_index, positive, inside_ign & ~positive


def detection_loss(model, raw, gt_boxes, gt_classes, gt_ignore, weights=(1.0, 2.0, 0.5)):
    """Quality focal class loss + GIoU + L1 box loss of a batch; (total, parts dict)."""
    torch = _torch()
    F = torch.nn.functional
    raw = raw.float()
    gt_index, pos, skip = assign_targets(model, raw, gt_boxes, gt_classes, gt_ignore)
    logits = raw[..., 4:]
    target = torch.zeros_like(logits)
    n_pos = int(pos.sum())
    parts = {}
    if n_pos:
        b_idx, a_idx = pos.nonzero(as_tuple=True)
        g = gt_index[b_idx, a_idx]
        gb = gt_boxes[b_idx, g]
        gt_xywh = torch.stack([(gb[:, 0] + gb[:, 2]) / 2, (gb[:, 1] + gb[:, 3]) / 2,
                               (gb[:, 2] - gb[:, 0]).clamp(min=0.5), (gb[:, 3] - gb[:, 1]).clamp(min=0.5)], -1)
        r = raw[b_idx, a_idx, :4]
        pred = _decode_at(model, r, a_idx)
        iou, giou = _box_iou_xywh(pred, gt_xywh, giou=True)
        s = model.anchor_stride[a_idx]
        t = torch.stack([(gt_xywh[:, 0] - model.anchor_x[a_idx]) / s, (gt_xywh[:, 1] - model.anchor_y[a_idx]) / s,
                         torch.log(gt_xywh[:, 2] / s), torch.log(gt_xywh[:, 3] / s)], -1)
        box_loss = (1.0 - giou).mean()
        l1 = (r - t).abs().sum(-1).mean()
        target[b_idx, a_idx, gt_classes[b_idx, g]] = iou.detach().clamp(min=0.0)
    else:
        box_loss = l1 = raw.sum() * 0.0
    p = torch.sigmoid(logits)
    qfl = F.binary_cross_entropy_with_logits(logits, target, reduction="none") * (p - target).abs().pow(2)
    qfl = qfl * (~skip).unsqueeze(-1)
    cls_loss = qfl.sum() / max(n_pos, 1)
    total = weights[0] * cls_loss + weights[1] * box_loss + weights[2] * l1
    parts.update(cls=float(cls_loss.detach()), box=float(box_loss.detach()), l1=float(l1.detach()), pos=n_pos)
    return total, parts


def _decode_at(model, r, a_idx):
    torch = _torch()
    s = model.anchor_stride[a_idx]
    return torch.stack([model.anchor_x[a_idx] + r[:, 0] * s, model.anchor_y[a_idx] + r[:, 1] * s,
                        torch.exp(r[:, 2].clamp(max=LOG_WH_MAX)) * s, torch.exp(r[:, 3].clamp(max=LOG_WH_MAX)) * s], -1)


def _batch_targets(box_list, class_list, imgsz=IMGSZ_WH):
    """Pad a batch's boxes (input px) into (B, G, 4), classes (B, G), ignore (B, G)."""
    torch = _torch()
    B = len(box_list)
    G = max([len(b) for b in box_list] + [1])
    boxes = np.zeros((B, G, 4), np.float32)
    classes = np.zeros((B, G), np.int64)
    ignore = np.ones((B, G), bool)
    for i, (b, c) in enumerate(zip(box_list, class_list)):
        k = len(b)
        if not k:
            continue
        boxes[i, :k] = b
        classes[i, :k] = c
        w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
        ignore[i, :k] = (np.minimum(w, h) < TRAIN_MIN_SIDE_PX) | (w * h < TRAIN_MIN_AREA_PX)
    return torch.from_numpy(boxes), torch.from_numpy(classes), torch.from_numpy(ignore)


# -- training ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrainSettings:
    """Settings of :func:`train_model`: optimisation, and the network's shape (``channels`` at
    strides 2, 4, 8, 16, 32; ``head_channels`` at 8, 16, 32; input ``imgsz`` width × height)."""

    epochs: int = 12
    batch: int = 32
    lr: float = 2e-3
    weight_decay: float = 5e-4
    warmup_iters: int = 200
    ema_decay: float = 0.999
    seed: int = 0
    threads: int = 2
    bf16: bool = True
    channels: tuple = (16, 24, 48, 64, 96)
    head_channels: tuple = (32, 48, 48)
    imgsz: tuple = IMGSZ_WH
    act: str = "relu"
    stem_block: bool = False


def _bf16_ok() -> bool:
    torch = _torch()
    try:
        return bool(torch.backends.mkldnn.is_available()) and bool(getattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported",
                                                                          lambda: False)())
    except Exception:
        return False


class _EMA:
    def __init__(self, model, decay):
        import copy

        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        self.decay, self.updates = decay, 0

    def update(self, model):
        torch = _torch()
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / 500.0))
        with torch.no_grad():
            msd = model.state_dict()
            for k, v in self.model.state_dict().items():
                if v.dtype.is_floating_point:
                    v.mul_(d).add_(msd[k].detach(), alpha=1 - d)
                else:
                    v.copy_(msd[k])


def train_model(data: DetectionSet, settings: TrainSettings = TrainSettings(), progress: Callable | None = None):
    """Train a :class:`TinyYolo` on ``data``; the EMA model (eval mode) and a summary dict."""
    torch = _torch()
    say = progress or (lambda text: None)
    torch.manual_seed(settings.seed)
    torch.set_num_threads(settings.threads)
    rng = np.random.default_rng(settings.seed)
    nc = len(data.class_names)
    model = TinyYolo(nc, channels=settings.channels, head_channels=settings.head_channels, imgsz=settings.imgsz,
                     act=settings.act, stem_block=settings.stem_block)
    model.train()
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        (decay if p.ndim > 1 else no_decay).append(p)
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": settings.weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}], lr=settings.lr, betas=(0.9, 0.999))
    ema = _EMA(model, settings.ema_decay)
    n = len(data)
    per_epoch = max(1, n // settings.batch) if n >= settings.batch else 1
    total = per_epoch * settings.epochs
    bf16 = settings.bf16 and _bf16_ok()
    say(f"training {sum(p.numel() for p in model.parameters())} parameters on {n} images: {settings.epochs} epochs "
        f"x {per_epoch} batches of {min(settings.batch, n)}, {settings.threads} threads, "
        f"{'bf16 autocast' if bf16 else 'float32'}")
    t0 = time.perf_counter()
    it = 0
    running: dict = {}
    W, H = settings.imgsz
    for epoch in range(settings.epochs):
        order = rng.permutation(n)
        for b in range(per_epoch):
            idx = order[b * settings.batch:(b + 1) * settings.batch]
            x = np.empty((len(idx), H, W, 3), np.uint8)
            bl, cl = [], []
            for j, i in enumerate(idx):
                img, boxes = prepare(data.images[i], data.boxes[i], rng, settings.imgsz)
                x[j] = img
                keep = ((boxes[:, 2] - boxes[:, 0]) >= 1.0) & ((boxes[:, 3] - boxes[:, 1]) >= 1.0)
                bl.append(boxes[keep])
                cl.append(data.classes[i][keep])
            xb = torch.from_numpy(x).permute(0, 3, 1, 2).float().div_(255.0)
            gb, gc, gi = _batch_targets(bl, cl)
            lr = settings.lr * (min(1.0, (it + 1) / settings.warmup_iters) *
                                (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * it / max(total, 1)))))
            for g in opt.param_groups:
                g["lr"] = lr
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                raw = model.raw(xb)
            loss, parts = detection_loss(model, raw, gb, gc, gi)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            ema.update(model)
            it += 1
            for k, v in parts.items():
                running[k] = running.get(k, 0.0) * 0.9 + v * 0.1 if k in running else v
            if it % 50 == 0 or it == total:
                el = time.perf_counter() - t0
                say(f"  epoch {epoch + 1}/{settings.epochs} batch {b + 1}/{per_epoch}: loss cls {running['cls']:.3f} "
                    f"box {running['box']:.3f} l1 {running['l1']:.3f}, lr {lr:.2e}, {it * len(idx) / el:.0f} img/s, "
                    f"eta {el / it * (total - it) / 60:.1f} min")
    seconds = time.perf_counter() - t0
    final = ema.model
    final.eval()
    return final, {"epochs": settings.epochs, "iterations": total, "batch": settings.batch,
                   "train_seconds": round(seconds, 1), "bf16": bf16,
                   "parameters": int(sum(p.numel() for p in final.parameters()))}


# -- export ------------------------------------------------------------------------------------


def export_onnx(model, path, class_names: Sequence[str], metadata: dict | None = None) -> Path:
    """Write ``model`` as a YOLOv8-layout ONNX file with ultralytics-style metadata (names,
    imgsz [h, w], stride, task) plus ``metadata``; the path."""
    torch = _torch()
    try:
        import onnx  # noqa: F401  (torch.onnx.export needs it)
    except ImportError:
        raise ImportError("exporting the detector needs the onnx package: pip install onnx") from None
    import copy
    import warnings

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = copy.deepcopy(model).float().eval()
    m.export = True
    W, H = m.imgsz
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(m, torch.zeros(1, 3, H, W), str(tmp), input_names=["images"], output_names=["output0"],
                          opset_version=17, dynamo=False, do_constant_folding=True)
    meta = {"names": str({i: n for i, n in enumerate(class_names)}), "imgsz": str([H, W]),
            "stride": str(max(STRIDES)), "task": "detect", "batch": "1",
            "description": "APREBot detector for the simulator's humans, balls and sticks (aprebot train detector)",
            "author": "aprebot", "license": "BSD-3-Clause"}
    meta.update({k: str(v) for k, v in (metadata or {}).items()})
    write_metadata(tmp, meta)
    os.replace(tmp, path)
    return path


def write_metadata(path, metadata: dict) -> None:
    """Set (replace) string metadata props of an ONNX file in place."""
    import onnx

    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    props.update({k: str(v) for k, v in metadata.items()})
    del model.metadata_props[:]
    for k, v in props.items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(path))


# -- evaluation ---------------------------------------------------------------------------------


def _iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of (n, 4) × (m, 4) xyxy boxes."""
    if not len(a) or not len(b):
        return np.zeros((len(a), len(b)))
    iw = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    ih = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = iw * ih
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-9)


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
            iou = _iou_matrix(d, g_ok)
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


def evaluate_model(model_path, data: DetectionSet, class_map: Sequence[str] | None = None, *, score_min: float = 0.01,
                   nms_iou: float = 0.6, max_detections: int = 100, progress: Callable | None = None) -> dict:
    """mAP@0.5 of an ONNX model on ``data``, run through ``YoloOnnxDetector`` (as deployed).
    ``class_map`` defaults to the data set's class names mapped to themselves."""
    from aprebot.perception.detector import YoloOnnxDetector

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


def _latency_main() -> None:
    """Child process of :func:`measure_latency`: argv model, images .npz, runs; JSON on stdout."""
    import sys

    from aprebot.bench import one_core

    path, images_npz, runs = sys.argv[1], sys.argv[2], int(sys.argv[3])
    core = one_core()["core"]
    from aprebot.perception.detector import YoloOnnxDetector

    with np.load(images_npz) as z:
        images = [z[k] for k in sorted(z.files)]
    det = YoloOnnxDetector(path, [f"{i}:{i}" for i in range(1000)], score_min=0.1, threads=1)
    rounds = 5
    per = max(1, runs // rounds)
    times = {k: ([], []) for k in range(len(images))}
    for _ in range(rounds):  # interleaved rounds: a burst of load elsewhere spoils one, not all
        for k, img in enumerate(images):
            for _ in range(5):
                det.detect(img)
            ts, run_ts = [], []
            for _ in range(per):
                t = time.perf_counter()
                det.detect(img)
                ts.append(time.perf_counter() - t)
            for _ in range(per):
                t = time.perf_counter()
                det._run()
                run_ts.append(time.perf_counter() - t)
            times[k][0].append(ts)
            times[k][1].append(run_ts)
    out = {}
    for k, img in enumerate(images):
        det_t, run_t = (np.asarray(v) * 1e3 for v in times[k])
        out[f"{img.shape[1]}x{img.shape[0]}"] = {
            "detect_ms_median": round(float(np.median(det_t)), 3),
            "detect_ms_p90": round(float(np.percentile(det_t, 90)), 3),
            "detect_ms_quietest_round_median": round(float(np.median(det_t, axis=1).min()), 3),
            "onnxruntime_ms_median": round(float(np.median(run_t)), 3),
            "onnxruntime_ms_quietest_round_median": round(float(np.median(run_t, axis=1).min()), 3),
            "core": core, "runs": per * rounds}
    print(json.dumps(out))


def measure_latency(model_path, images: Sequence[np.ndarray] | None = None, runs: int = 100) -> dict:
    """Median time of ``detect`` (letterbox + onnxruntime + decode + NMS) and of the onnxruntime
    call alone, one thread, in a child process pinned to one core, per image size (ms): over all
    ``runs`` and over the quietest of 5 interleaved rounds (the machine may be shared).
    ``images``: RGB images (default: noise at 424×240 and 640×480)."""
    import subprocess
    import sys
    import tempfile

    if images is None:
        rng = np.random.default_rng(0)
        images = [rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for w, h in ((424, 240), (640, 480))]
    with tempfile.TemporaryDirectory() as tmp:
        npz = Path(tmp) / "images.npz"
        np.savez(npz, **{f"i{k:02d}": img for k, img in enumerate(images)})
        proc = subprocess.run([sys.executable, "-c", "from aprebot.detector_train import _latency_main; _latency_main()",
                               str(model_path), str(npz), str(int(runs))], capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"latency measurement failed: {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# -- the command -------------------------------------------------------------------------------


def latency_images(data: DetectionSet) -> list:
    """A held-out render at 424×240 and one at 640×480 (rescaled where the set has none)."""
    found = {}
    for img in data.images:
        found.setdefault((img.shape[1], img.shape[0]), img)
    return [found[wh] if wh in found else cv2.resize(data.images[0], wh, interpolation=cv2.INTER_LINEAR)
            for wh in ((424, 240), (640, 480))]


def format_latency(latency: dict) -> str:
    return ("latency on one core, one thread (letterbox + onnxruntime + decode + NMS, median): " + ", ".join(
        f"{k} {v['detect_ms_median']:.2f} ms (onnxruntime {v['onnxruntime_ms_median']:.2f} ms)"
        for k, v in latency.items()))


def model_card_path(model_path) -> Path:
    """The model card beside a model file: ``detector.onnx`` → ``detector.json``."""
    return Path(model_path).with_suffix(".json")


def train_detector(train: DetectionSet, val: DetectionSet, out_path, *, settings: TrainSettings,
                   command: str, data_info: dict, progress: Callable | None = None, latency_runs: int = 100,
                   nms_iou: float = 0.6) -> dict:
    """Train, export ``out_path``, measure mAP on ``val`` through the ONNX and its latency, write
    the metadata and the model card (``model_card_path(out_path)``); the card."""
    say = progress or (lambda text: None)
    model, info = train_model(train, settings, progress)
    out_path = Path(out_path)
    base_meta = {"aprebot_seed": settings.seed, "aprebot_command": command, "aprebot_train_images": len(train),
                 "aprebot_val_images": len(val), "aprebot_epochs": settings.epochs}
    export_onnx(model, out_path, train.class_names, base_meta)
    say(f"exported {out_path} ({out_path.stat().st_size / 1e6:.2f} MB); measuring mAP@0.5 on {len(val)} held-out renders")
    score = evaluate_model(out_path, val, nms_iou=nms_iou)
    say("measuring latency (one core, one thread)")
    latency = measure_latency(out_path, latency_images(val), runs=latency_runs)
    write_metadata(out_path, {"aprebot_map50": score["map50"],
                              "aprebot_ap50": json.dumps({k: v["ap50"] for k, v in score["per_class"].items()})})
    card = {
        "model": out_path.name, "command": command, "seed": settings.seed,
        "train_images": len(train), "val_images": len(val), "data": data_info,
        "epochs": settings.epochs, "batch": settings.batch, "iterations": info["iterations"],
        "train_seconds": info["train_seconds"], "bf16_autocast": info["bf16"],
        "input_wh": list(settings.imgsz), "strides": list(STRIDES), "classes": list(train.class_names),
        "channels": list(settings.channels), "head_channels": list(settings.head_channels),
        "activation": settings.act, "stride4_block": settings.stem_block,
        "parameters": info["parameters"], "file_bytes": out_path.stat().st_size,
        "map50": score["map50"], "ap50": {k: v["ap50"] for k, v in score["per_class"].items()},
        "evaluation": score, "latency_one_core": latency,
    }
    model_card_path(out_path).write_text(json.dumps(card, indent=2) + "\n")
    return card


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
