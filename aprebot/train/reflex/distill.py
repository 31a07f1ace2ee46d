"""``aprebot train reflex --teacher planned``: the learned skill chooser distilled from the
model-predictive planner, which serves as its teacher.

The learned reflex plans once per engagement (:mod:`aprebot.decision.reflex.features`: a
choice among keep-walking and the skills, an intensity, and the time to contact at which the
skill starts). Its teacher is the ``planned`` reflex, which re-plans every tick with the
measured motion table: in the reflex training environment (:class:`ReflexEnv`, the PPO
training's own engagements and domain randomisation) the planner drives each engagement tick
by tick; the observation the learned reflex would read (the first tick β reaches the trigger)
is labelled with what the planner did in the end — the skill it started (a hop's side relative
to the analytic sidestep's, as the chooser encodes it), its intensity, and the target's time to
contact when it started — or keep walking. A small MLP (torch, CPU) learns the labels: cross
entropy over the choices, squared error on intensity and timing (on skill samples only). It is
exported as the same ONNX layout the PPO policy has, so ``reflex.policy: learned`` runs it.

The collection and the training checkpoint in ``--run-dir`` (the collected samples, then the
network per epoch), so the same command resumes.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from aprebot.core.log import get_logger
from aprebot.decision.reflex.base import ReflexObservation
from aprebot.decision.reflex.features import CHOICES, N_ACTIONS, N_OBS, TIMING_RANGE_S, reflex_features
from aprebot.train.settings import DistillSettings, ReflexEnvSettings

__all__ = ["collect_teacher", "distill_reflex"]

LOG = get_logger("aprebot.train.reflex.distill")


def _label(skill, sidestep_vy: float, ttc_at_start: float) -> tuple[int, float, float]:
    """(choice index, intensity in [0, 1], timing in [0, 1]) of the planner's decision."""
    if skill is None:
        return 0, 0.5, 0.5
    if skill.name == "hop":
        side = 1.0 if sidestep_vy >= 0.0 else -1.0
        rel = 1.0 if skill.direction * side > 0 else -1.0
        k = CHOICES.index(("hop", rel))
    else:
        k = CHOICES.index((skill.name, 1.0))
    lo, hi = TIMING_RANGE_S
    timing = min(max((ttc_at_start - lo) / (hi - lo), 0.0), 1.0)
    return k, float(skill.intensity), float(timing)


def _collect_chunk(job) -> list:
    """Episodes ``seeds`` driven by the planner: [(obs (N_OBS,), choice, intensity, timing)]."""
    seeds, config_files, sets = job
    from aprebot.config import load_config
    from aprebot.decision.reflex import REFLEX_POLICIES
    from aprebot.train.reflex.env import ReflexEnv

    config = load_config(config_files, sets)
    env = ReflexEnv(ReflexEnvSettings.from_config(config), seed=int(seeds[0]))
    teacher = REFLEX_POLICIES["planned"](config)
    out = []
    for seed in seeds:
        env.reset(int(seed))
        teacher.reset()
        obs_vec, label, done = None, None, False
        while not done:
            robot, target, beta = env._last
            if obs_vec is None and beta >= teacher.trigger_beta:
                obs_vec = reflex_features(robot.p, robot.v, robot.yaw, target.p, target.v, target.r, target.threat,
                                          beta, target.ttc_s).copy()
            action = teacher.act(ReflexObservation(env.t, robot, target, beta, skill_active=False))
            if action.skill is not None and label is None and obs_vec is not None:
                walk = teacher.analytic.act(ReflexObservation(env.t, robot, target, beta))
                label = _label(action.skill, float(walk.v_body[1]), float(target.ttc_s))
            _, _, done, _ = env.step_command(action.skill, action.v_body)
        if obs_vec is not None:
            out.append((obs_vec.tolist(), *(label or _label(None, 0.0, 0.0))))
    return out


def collect_teacher(cfg: DistillSettings, run_dir: Path, config_files=(), sets=(), say=print) -> list:
    """The labelled samples (resumed from ``run_dir/samples.json``)."""
    from multiprocessing import get_context

    path = run_dir / "samples.json"
    done = json.loads(path.read_text()) if path.is_file() else {"chunks": {}}
    chunk = 50
    seeds = [cfg.seed * 1_000_003 + k for k in range(cfg.episodes)]
    jobs = {str(i): (seeds[i:i + chunk], list(config_files), list(sets)) for i in range(0, len(seeds), chunk)}
    todo = [k for k in jobs if k not in done["chunks"]]
    pool = get_context("spawn").Pool(cfg.workers) if cfg.workers > 1 and len(todo) > 1 else None
    t0 = time.time()
    try:
        results = pool.imap(_collect_chunk, [jobs[k] for k in todo]) if pool else map(_collect_chunk, [jobs[k] for k in todo])
        for k, rows in zip(todo, results):
            done["chunks"][k] = rows
            path.write_text(json.dumps(done))
            say(f"  teacher episodes {min(len(done['chunks']) * chunk, cfg.episodes)}/{cfg.episodes} "
                f"({time.time() - t0:.0f} s)")
    finally:
        if pool:
            pool.close()
            pool.join()
    return [row for k in sorted(done["chunks"], key=int) for row in done["chunks"][k]]


def distill_reflex(run_dir: Path, cfg: DistillSettings, *, model_path: Path, config_files=(), sets=(),
                   command: str = "", say=print) -> dict:
    """Collect the teacher's decisions, fit the MLP, export ONNX and its card; the card."""
    import torch

    from aprebot.core.model_hash import stamp_model_hash
    from aprebot.train.rl.export import export_onnx
    from aprebot.decision.reflex.learned import FEATURES_VERSION

    run_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    rows = collect_teacher(cfg, run_dir, config_files, sets, say)
    if len(rows) < 4:
        raise RuntimeError(f"only {len(rows)} teacher samples: too few to learn from")
    x = torch.tensor([r[0] for r in rows], dtype=torch.float32)
    y = torch.tensor([r[1] for r in rows], dtype=torch.long)
    a = torch.tensor([[r[2], r[3]] for r in rows], dtype=torch.float32)
    g = torch.Generator().manual_seed(cfg.seed)
    perm = torch.randperm(len(rows), generator=g)
    n_val = max(1, int(round(cfg.val_share * len(rows))))
    val, tr = perm[:n_val], perm[n_val:]
    mean, std = x[tr].mean(0), x[tr].std(0).clamp_min(1e-3)
    torch.manual_seed(cfg.seed)
    n_choice = len(CHOICES)
    net = torch.nn.Sequential(torch.nn.Linear(N_OBS, cfg.hidden), torch.nn.Tanh(), torch.nn.Linear(cfg.hidden, cfg.hidden),
                              torch.nn.Tanh(), torch.nn.Linear(cfg.hidden, n_choice + 2))
    ckpt = run_dir / "net.pt"
    state = torch.load(ckpt) if ckpt.is_file() else None
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr)
    curve, start = [], 0
    if state is not None and state.get("n") == len(rows):
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        curve, start = state["curve"], state["epoch"]
    weights = 1.0 / torch.bincount(y[tr], minlength=n_choice).clamp_min(1).float()
    weights = weights / weights.sum() * n_choice

    def loss_of(idx):
        out = net((x[idx] - mean) / std)
        ce = torch.nn.functional.cross_entropy(out[:, :n_choice], y[idx], weight=weights)
        skill = y[idx] > 0
        reg = ((torch.sigmoid(out[skill, n_choice:]) - a[idx][skill]) ** 2).mean() if skill.any() else out.sum() * 0
        return ce + reg, out

    for epoch in range(start, cfg.epochs):
        opt.zero_grad()
        loss, _ = loss_of(tr)
        loss.backward()
        opt.step()
        with torch.no_grad():
            vloss, vout = loss_of(val)
            acc = float((vout[:, :n_choice].argmax(1) == y[val]).float().mean())
        curve.append([float(loss.detach()), float(vloss), acc])
        if (epoch + 1) % 25 == 0 or epoch + 1 == cfg.epochs:
            torch.save({"net": net.state_dict(), "opt": opt.state_dict(), "curve": curve, "epoch": epoch + 1,
                        "n": len(rows)}, ckpt)

    class Actor(torch.nn.Module):  # the PPO policy's output layout: scores, then intensity and timing in [-1, 1]
        def __init__(self):
            super().__init__()
            self.net, self.mean, self.std = net, mean, std

        def forward(self, obs):
            out = self.net((obs - self.mean) / self.std)
            return torch.cat([out[:, :n_choice], 2.0 * torch.sigmoid(out[:, n_choice:]) - 1.0], dim=1)

    counts = {f"{n or 'walk'}{'' if d == 1.0 or n is None else '_across'}": int((y == k).sum())
              for k, (n, d) in enumerate(CHOICES)}
    card = {"command": command, "seed": cfg.seed, "method": "behaviour cloning of the planned reflex (teacher)",
            "config": asdict(cfg), "samples": len(rows), "validation": {"samples": int(n_val),
                                                                         "choice_accuracy": round(curve[-1][2], 4)},
            "teacher_choices": counts, "wall_s": round(time.time() - t0, 1)}
    model_path.parent.mkdir(parents=True, exist_ok=True)
    export_onnx(Actor().eval(), model_path, N_OBS, {"features_version": str(FEATURES_VERSION), "n_obs": str(N_OBS),
                                                   "n_actions": str(N_ACTIONS), "card": json.dumps(card)})
    _plot(curve, model_path.with_name(model_path.stem + "_curve.png"))
    model_path.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")
    _write_md(model_path.with_suffix(".md"), card)
    card["sha256"] = stamp_model_hash(model_path)  # into reflex.json and reflex.md
    return card


def _plot(curve: list, path: Path) -> None:
    """Training and validation loss and the validation choice accuracy per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = np.array(curve)
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
    ax[0].plot(c[:, 0], label="training loss")
    ax[0].plot(c[:, 1], label="validation loss")
    ax[0].set_xlabel("epoch")
    ax[0].legend()
    ax[1].plot(c[:, 2])
    ax[1].set_ylim(0, 1)
    ax[1].set_xlabel("epoch")
    ax[1].set_ylabel("validation choice accuracy")
    fig.suptitle("Learned reflex: distilled from the planned reflex")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _write_md(path: Path, card: dict) -> None:
    choices = ", ".join(f"{k} {v}" for k, v in card["teacher_choices"].items())
    path.write_text(f"""# Learned reflex (skill chooser distilled from the planned reflex)

- Made by: `{card['command']}` (seed {card['seed']}), {card['wall_s'] / 60:.1f} min on this machine.
- Method: {card['method']}. The planner (`reflex.policy: planned`, the shipped motion table) drove
  {card['config']['episodes']} engagements of the reflex training environment (its randomised balls and sticks,
  noise, latency and dynamics); each engagement's first triggered observation is labelled with the skill the
  planner started (or keep walking), its intensity and the time to contact at its start.
- Samples: {card['samples']} ({choices}); MLP {card['config']['hidden']}×2 tanh, {card['config']['epochs']}
  full-batch Adam epochs; held-out choice accuracy {card['validation']['choice_accuracy']} on
  {card['validation']['samples']} samples. Curve: `reflex_curve.png`.
""")
