"""The training loop (:func:`train_model`, its settings
:class:`~aprebot.train.settings.DetectorTrainSettings`, section ``train_detector``) and the whole
command, :func:`train_detector`: train, export, score, time (ms) and write the model card; durations in s.

AdamW, linear warm-up then cosine decay, weight EMA, bf16 autocast where the CPU supports it;
seeded (``torch.manual_seed``, numpy), ``torch.set_num_threads(2)``; torch on first use. A run may
start from an existing model (``DetectorTrainSettings.init``: an exported ONNX, fine-tuned with its
BatchNorm statistics frozen, or a checkpoint; :mod:`.init`) and write a checkpoint as it goes
(``DetectorTrainSettings.checkpoint``), from which the same call resumes.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from aprebot.train.detector.augment import prepare
from aprebot.core.model_hash import stamp_model_hash
from aprebot.train.detector.card import model_card, write_model_card
from aprebot.train.detector.data import DetectionSet
from aprebot.train.detector.export import export_onnx, write_metadata
from aprebot.train.detector.init import freeze_batchnorm, init_from, load_checkpoint, save_checkpoint
from aprebot.train.detector.latency import latency_images, measure_latency
from aprebot.train.detector.loss import _batch_targets, detection_loss
from aprebot.train.detector.model import TinyYolo, _torch
from aprebot.train.detector.score import evaluate_model
from aprebot.train.settings import DetectorTrainSettings

__all__ = ["train_model", "train_detector"]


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


def train_model(data: DetectionSet, settings: DetectorTrainSettings = DetectorTrainSettings(),
                progress: Callable | None = None):
    """Train a :class:`TinyYolo` on ``data`` (from ``settings.init`` when set; resuming from
    ``settings.checkpoint`` when that file exists); the EMA model (eval mode) and a summary dict."""
    torch = _torch()
    say = progress or (lambda text: None)
    torch.manual_seed(settings.seed)
    torch.set_num_threads(settings.threads)
    rng = np.random.default_rng(settings.seed)
    nc = len(data.class_names)
    arch = dict(channels=settings.channels, head_channels=settings.head_channels, imgsz=settings.imgsz,
                act=settings.act, stem_block=settings.stem_block)
    folded = False
    if settings.init:
        model, folded = init_from(settings.init, nc, **arch)
        say(f"starting from {settings.init}{' (BatchNorm folded: its statistics stay frozen)' if folded else ''}")
    else:
        model = TinyYolo(nc, **arch)
    model.train()
    if folded:
        freeze_batchnorm(model)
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
    it, start_epoch, start_b, order, before_s = 0, 0, 0, None, 0.0
    ck_path = Path(settings.checkpoint) if settings.checkpoint else None
    if ck_path is not None and ck_path.is_file():
        ck = load_checkpoint(ck_path)
        model.load_state_dict(ck["model"])
        ema.model.load_state_dict(ck["ema"])
        ema.updates = ck["ema_updates"]
        opt.load_state_dict(ck["opt"])
        st = ck["state"]
        it, start_epoch, start_b = st["it"], st["epoch"], st["b"]
        order = None if st["order"] is None else np.asarray(st["order"])
        rng.bit_generator.state = st["rng"]
        before_s = float(st.get("seconds", 0.0))
        say(f"resuming from {ck_path} at iteration {it} of {total}")
    say(f"training {sum(p.numel() for p in model.parameters())} parameters on {n} images: {settings.epochs} epochs "
        f"x {per_epoch} batches of {min(settings.batch, n)}, {settings.threads} threads, "
        f"{'bf16 autocast' if bf16 else 'float32'}")
    t0 = time.perf_counter()
    it0 = it
    running: dict = {}
    W, H = settings.imgsz
    for epoch in range(start_epoch, settings.epochs):
        if order is None or epoch != start_epoch:
            order = rng.permutation(n)
            start_b = 0 if epoch != start_epoch else start_b
        for b in range(start_b, per_epoch):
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
                    f"box {running['box']:.3f} l1 {running['l1']:.3f}, lr {lr:.2e}, "
                    f"{(it - it0) * len(idx) / el:.0f} img/s, eta {el / (it - it0) * (total - it) / 60:.1f} min")
            if ck_path is not None and (it % settings.checkpoint_every == 0 or b + 1 == per_epoch):
                nxt_epoch, nxt_b = (epoch, b + 1) if b + 1 < per_epoch else (epoch + 1, 0)
                save_checkpoint(ck_path, model, ema, opt, {
                    "it": it, "epoch": nxt_epoch, "b": nxt_b, "folded": folded, "rng": rng.bit_generator.state,
                    "seconds": before_s + time.perf_counter() - t0,
                    # the next epoch draws its own order
                    "order": order.tolist() if nxt_b else None})
        start_b = 0
    seconds = before_s + time.perf_counter() - t0
    final = ema.model
    final.eval()
    return final, {"epochs": settings.epochs, "iterations": total, "batch": settings.batch,
                   "train_seconds": round(seconds, 1), "bf16": bf16, "init": settings.init or None,
                   "batchnorm_frozen": folded,
                   "parameters": int(sum(p.numel() for p in final.parameters()))}


def train_detector(train: DetectionSet, val: DetectionSet, out_path, *, settings: DetectorTrainSettings,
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
    stamp_model_hash(out_path)  # the card beside it may be an older model's: scoring loads this one
    say(f"exported {out_path} ({out_path.stat().st_size / 1e6:.2f} MB); measuring mAP@0.5 on {len(val)} held-out renders")
    score = evaluate_model(out_path, val, nms_iou=nms_iou)
    say("measuring latency (one core, one thread)")
    latency = measure_latency(out_path, latency_images(val), runs=latency_runs)
    write_metadata(out_path, {"aprebot_map50": score["map50"],
                              "aprebot_ap50": json.dumps({k: v["ap50"] for k, v in score["per_class"].items()})})
    stamp_model_hash(out_path)
    card = model_card(out_path, train, val, settings, info, score, latency, command=command, data_info=data_info)
    write_model_card(out_path, card)
    return card
