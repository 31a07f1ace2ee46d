"""The detector network, :func:`TinyYolo`, for a fixed 384×224 px input (:data:`IMGSZ_WH`) at
strides 8, 16, 32 px; torch is imported on first use.

An anchor-free YOLO-style network (the sim camera's 424×240 letterboxes to 384×217, a 640×480
image to 299×224). Backbone: conv-BN-ReLU stages (two plain stride-2 convolutions, then
YOLOv8-style C2f residual blocks from stride 8) down to stride 32 with an SPPF; neck: a
top-down path to stride 8 and a bottom-up one back to 32 (PAN); one head per stride 8, 16, 32,
each two 3×3 convolutions and a 1×1 layer giving, per cell, a box (centre offset and log size in
strides of the cell) and one logit per class. The box decoding and the sigmoid are inside the
graph, so the exported ONNX has YOLOv8's layout — input ``images`` (1, 3, 224, 384) RGB in
[0, 1], output ``output0`` (1, 4 + nc, 1764): cx, cy, w, h in input pixels and class scores — and
:class:`aprebot.perception.camera.detector.YoloOnnxDetector` runs it exactly as a user's YOLO export.
(Measured at 384×224: ReLU and no residual block at stride 4 cost 0.02 mAP in a short run
against SiLU with one, and cut the onnxruntime call from 5.2 to 3.8 ms and raise training from
64 to 94 images/s; that bought the input size and the training length, which mattered most.)
"""

from __future__ import annotations

import math

__all__ = ["IMGSZ_WH", "STRIDES", "LOG_WH_MAX", "TinyYolo"]

IMGSZ_WH = (384, 224)  #: model input, width × height (px)
STRIDES = (8, 16, 32)
LOG_WH_MAX = 5.0  #: box log-size clamp (strides): w ≤ e⁵ strides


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
