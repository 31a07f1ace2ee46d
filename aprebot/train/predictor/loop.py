"""Training the one-step LSTM on recorded samples: tensors in the local frame, a loss on the
one-step predictions over the history and on the rollout (the model's own outputs fed back, as
at runtime), Adam with a cosine schedule, a checkpoint after every epoch (the same command
resumes from it); the settings are :class:`~aprebot.train.settings.PredictorTrainSettings`
(section ``train_predictor``)."""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from aprebot.perception.predict.features import (CLASSES, OUT_DP_SCALE_M, VEL_SCALE_M_S, LocalFrame, class_onehot,
                                                 step_features)
from aprebot.train.predictor.model import OneStepLSTM, rollout_torch
from aprebot.train.settings import PredictorTrainSettings

__all__ = ["tensors", "train", "LABEL_KNOWN_P"]

#: Share of training samples whose class is shown to the model (the camera labels only the tracks
#: it sees; the others are 'unknown').
LABEL_KNOWN_P = 0.5


def tensors(s, settings: PredictorTrainSettings, seed: int, label_known_p: float = LABEL_KNOWN_P,
            labels_known: bool | None = None) -> dict:
    """Local-frame torch tensors of :class:`~aprebot.eval.perception.predictor_data.Samples` ``s``.
    ``labels_known`` True/False shows every/no class; None: each with ``label_known_p``."""
    rng = np.random.default_rng(seed)
    H = settings.history_steps
    frame = LocalFrame(s.hist_p[:, -1], s.robot_xy, s.ground_z)
    pl = frame.position_to_local(s.hist_p)
    vl = frame.vector_to_local(s.hist_v)
    if labels_known is None:
        show = rng.random(len(s)) < label_known_p
    else:
        show = np.full(len(s), bool(labels_known))
    labels = [k if sh else "" for k, sh in zip(s.kind.tolist(), show)]
    onehot = class_onehot(labels)
    x = step_features(pl, vl, frame.z_ref, frame.range_m, s.valid, np.zeros(s.valid.shape), onehot)
    tp = frame.position_to_local(s.true_p)
    tv = frame.vector_to_local(s.true_v)
    f32 = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    return {"x": f32(x), "p_in": f32(pl), "valid": f32(s.valid), "tp": f32(tp), "tv": f32(tv),
            "ok": f32(s.true_ok), "z_ref": f32(frame.z_ref), "range": f32(frame.range_m), "onehot": f32(onehot),
            "H": H}


def _loss(model, b: dict, settings: PredictorTrainSettings, K: int):
    H = b["H"]
    ys, ps, vs = rollout_torch(model, b["x"], b["p_in"][:, -1], b["z_ref"], b["range"], b["onehot"], K)
    # one-step over the history: y_j predicts the state at history step j + 1 (truth index j)
    dp = ys[:, : H - 1, :3] * OUT_DP_SCALE_M
    vh = ys[:, : H - 1, 3:] * VEL_SCALE_M_S
    m_h = b["valid"][:, : H - 1] * b["ok"][:, : H - 1]
    e_h = ((b["p_in"][:, : H - 1] + dp - b["tp"][:, : H - 1]) ** 2).sum(-1)
    ev_h = ((vh - b["tv"][:, : H - 1]) ** 2).sum(-1)
    m_r = b["ok"][:, H - 1: H - 1 + K]
    e_r = ((ps - b["tp"][:, H - 1: H - 1 + K]) ** 2).sum(-1)
    ev_r = ((vs - b["tv"][:, H - 1: H - 1 + K]) ** 2).sum(-1)
    mean = lambda e, m: (e * m).sum() / m.sum().clamp_min(1.0)  # noqa: E731
    loss = mean(e_r, m_r) + settings.vel_weight * mean(ev_r, m_r) + settings.hist_weight * (
        mean(e_h, m_h) + settings.vel_weight * mean(ev_h, m_h))
    return loss, e_r.detach(), m_r


def _batch(t: dict, idx) -> dict:
    return {k: (v[idx] if torch.is_tensor(v) else v) for k, v in t.items()}


def train(train_t: dict, val_t: dict, settings: PredictorTrainSettings, ckpt_dir,
          progress=None) -> tuple[OneStepLSTM, dict]:
    """Train (or resume from ``ckpt_dir/checkpoint.pt``); the model and a summary."""
    torch.manual_seed(settings.seed)
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    model = OneStepLSTM(settings.hidden, settings.head)
    opt = torch.optim.AdamW(model.parameters(), lr=settings.lr, weight_decay=settings.weight_decay)
    n = int(train_t["x"].shape[0])
    steps_per_epoch = max(1, math.ceil(n / settings.batch))
    total = settings.epochs * steps_per_epoch
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda i: 0.5 * (1 + math.cos(math.pi * min(i, total) / total)))
    ckpt_dir = Path(ckpt_dir)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    ckpt = ckpt_dir / "checkpoint.pt"
    start_epoch, history, seconds = 0, [], 0.0
    if ckpt.is_file():
        state = torch.load(ckpt, weights_only=False)
        if state.get("settings") == asdict(settings) and state.get("n") == n:
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["opt"])
            sched.load_state_dict(state["sched"])
            start_epoch, history, seconds = state["epoch"], state["history"], state["seconds"]
            torch.set_rng_state(state["rng"])
            if progress:
                progress(f"resuming from {ckpt} after epoch {start_epoch}")
        elif progress:
            progress(f"{ckpt} is of other settings or data: starting afresh")
    K = settings.horizon_steps
    gen = torch.Generator().manual_seed(settings.seed)
    for _ in range(start_epoch):
        torch.randperm(n, generator=gen)  # the same batches as an uninterrupted run
    for epoch in range(start_epoch, settings.epochs):
        t0 = time.perf_counter()
        model.train()
        perm = torch.randperm(n, generator=gen)
        tot = 0.0
        for i in range(steps_per_epoch):
            b = _batch(train_t, perm[i * settings.batch:(i + 1) * settings.batch])
            loss, _, _ = _loss(model, b, settings, K)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            sched.step()
            tot += float(loss.detach())
        val = evaluate(model, val_t, settings)
        seconds += time.perf_counter() - t0
        history.append({"epoch": epoch + 1, "train_loss": round(tot / steps_per_epoch, 6),
                        "val_rmse_m": val, "seconds": round(seconds, 1)})
        if progress:
            progress(f"epoch {epoch + 1}/{settings.epochs}: train loss {tot / steps_per_epoch:.5f}, val RMSE "
                     f"0.05/0.3/0.5 s {val['0.05']:.3f}/{val['0.3']:.3f}/{val['0.5']:.3f} m ({seconds:.0f} s)")
        torch.save({"settings": asdict(settings), "n": n, "model": model.state_dict(), "opt": opt.state_dict(),
                    "sched": sched.state_dict(), "epoch": epoch + 1, "history": history, "seconds": seconds,
                    "rng": torch.get_rng_state()}, ckpt)
    (ckpt_dir / "history.json").write_text(json.dumps(history, indent=1) + "\n")
    params = sum(p.numel() for p in model.parameters())
    return model, {"epochs": settings.epochs, "train_seconds": round(seconds, 1), "parameters": int(params),
                   "history": history, "train_samples": n, "val_samples": int(val_t["x"].shape[0])}


@torch.no_grad()
def evaluate(model, t: dict, settings: PredictorTrainSettings, batch: int = 4096) -> dict:
    """Rollout position RMSE (m) at 0.05, 0.3 and 0.5 s over ``t``."""
    model.eval()
    K = settings.horizon_steps
    n = int(t["x"].shape[0])
    se = torch.zeros(K)
    cnt = torch.zeros(K)
    for i in range(0, n, batch):
        b = _batch(t, slice(i, i + batch))
        _, e, m = _loss(model, b, settings, K)
        se += (e * m).sum(0)
        cnt += m.sum(0)
    rm = torch.sqrt(se / cnt.clamp_min(1.0))
    out = {}
    for h, k in (("0.05", 0), ("0.3", 5), ("0.5", 9)):
        out[h] = round(float(rm[min(k, K - 1)]), 4)
    return out


assert len(CLASSES) == 4
