"""Training targets and loss of :func:`~aprebot.train.detector.model.TinyYolo`: padded batch targets
(xyxy input px), task-aligned assignment, and quality focal + GIoU + L1 loss; torch on first use.

YOLOv8's task-aligned assignment — a ground truth's candidates are the cells of the strides its
size suits within its box or near its centre (so that boxes smaller than a cell get some), its
positives the 10 whose current prediction scores highest on score^0.5·IoU^6. Class loss: quality
focal loss (GFL) with the IoU of the positive's predicted box as its target, so scores rank
localisation and come out near that IoU; box loss: GIoU plus L1 on the offsets and log sizes.
Ground truths too small to learn (under 3 px or 16 px² in the input) are "ignore" regions: no
positive, no negative loss. The differentiable IoU here (:func:`_box_iou_xywh`, torch) is
training's own; scoring uses the project's numpy :func:`aprebot.core.geometry.iou_xyxy`.
"""

from __future__ import annotations

import numpy as np

from aprebot.train.detector.model import IMGSZ_WH, LOG_WH_MAX, STRIDES, _torch

__all__ = ["assign_targets", "detection_loss"]

#: longer box side (input px) each stride may learn (wide overlaps: the assigner picks among them)
LEVEL_RANGES = ((0.0, 96.0), (24.0, 192.0), (64.0, 1e9))
TOPK = 10  #: positives per ground-truth box
TRAIN_MIN_SIDE_PX, TRAIN_MIN_AREA_PX = 3.0, 16.0  #: training: smaller boxes (input px) are ignore regions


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
