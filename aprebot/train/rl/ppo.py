"""The resumable PPO loop (stable-baselines3) of ``train reflex`` and ``train omni``
(:func:`ppo_learn`): checkpoints, the wall-time budget over resumptions, the learning curve."""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

__all__ = ["ppo_learn"]


#: What does not make a run another run: when to stop (a larger budget continues it).
_STOPPING = ("budget_s", "total_steps", "eval_episodes")


def _identity(cfg: dict) -> dict:
    return {k: v for k, v in cfg.items() if k not in _STOPPING}


def ppo_learn(out_dir: Path, cfg, fns, build_model, *, normalize: bool, say=print, stage: dict | None = None):
    """The resumable PPO loop shared by ``train reflex`` and ``train omni``: ``fns`` make the
    environments (one process each when more than one), ``build_model(venv)`` the fresh PPO model
    (a checkpoint in ``out_dir`` is resumed instead). ``cfg`` (the run's settings dataclass,
    :class:`~aprebot.train.settings.ReflexTrainSettings` or ``OmniTrainSettings``: ``seed``,
    ``total_steps``, ``budget_s``, ``checkpoint_every``, …) identifies the run: a checkpoint made
    with another is discarded (the stopping rules ``budget_s``, ``total_steps`` and
    ``eval_episodes`` excepted: a larger budget continues the run; ``stage``, when given, records
    the settings each resumption ran with in ``progress['stages']``). Steps until ``total_steps``
    or the wall budget (over resumptions), saving every ``checkpoint_every`` rollouts; the learning
    curve reads the episodes' ``engagement`` infos. Returns (model, venv, progress); the venv is
    closed."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor, VecNormalize

    torch.set_num_threads(1)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt, prog_path, norm_path = out_dir / "checkpoint.zip", out_dir / "progress.json", out_dir / "obs_norm.pkl"
    progress = json.loads(prog_path.read_text()) if prog_path.is_file() else {}
    if progress and _identity(progress.get("config", {})) != _identity(asdict(cfg)):
        say(f"{prog_path}: made with another configuration; starting afresh")
        progress = {}
        ckpt.unlink(missing_ok=True)
    progress["config"] = asdict(cfg)  # the stopping rules (budget, steps) may grow: the run goes on
    progress.setdefault("wall_s", 0.0)
    progress.setdefault("sim_s", 0.0)
    progress.setdefault("curve", [])
    progress.setdefault("stages", [])
    if stage is not None and (not progress["stages"] or progress["stages"][-1]["stage"] != stage):
        # a resumption with other settings (e.g. the environment's): recorded where it starts
        progress["stages"].append({"stage": stage, "from_steps": int(progress.get("steps", 0)),
                                   "from_wall_s": round(progress["wall_s"], 1)})
    venv = VecMonitor(SubprocVecEnv(fns, start_method="spawn") if len(fns) > 1 else DummyVecEnv(fns))
    if normalize:  # observations normalised by running statistics (baked into the exported ONNX)
        if ckpt.is_file() and norm_path.is_file():
            venv = VecNormalize.load(str(norm_path), venv)
        else:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0)
    if ckpt.is_file():
        model = PPO.load(str(ckpt), env=venv, device="cpu")
        say(f"resuming {ckpt} at {model.num_timesteps} steps, {progress['wall_s'] / 60:.1f} min in")
    else:
        model = build_model(venv)

    class Progress(BaseCallback):
        def __init__(self):
            super().__init__()
            self.t0 = time.time()
            self.wall0 = progress["wall_s"]
            self.sim0 = progress["sim_s"]  # simulated before this resumption
            self.rollouts = 0
            self.eps: list[dict] = []
            self.sim = {}

        def _on_step(self) -> bool:
            for i, info in enumerate(self.locals["infos"]):
                self.sim[i] = info.get("sim_s_total", 0.0)
                if "engagement" in info:
                    e = info["engagement"]
                    self.eps.append({"hit": e["hit"], "fallen": e["fallen"], "skills": len(e["skills"]),
                                     **({"settled": bool(e["settled"])} if "settled" in e else {})})
            return self.wall0 + time.time() - self.t0 < cfg.budget_s

        def _on_rollout_end(self) -> None:
            self.rollouts += 1
            wall = self.wall0 + time.time() - self.t0
            if self.eps:
                progress["curve"].append({
                    "steps": int(self.num_timesteps), "wall_s": round(wall, 1), "episodes": len(self.eps),
                    "dodge_rate": round(1 - float(np.mean([e["hit"] for e in self.eps])), 4),
                    "fall_rate": round(float(np.mean([e["fallen"] for e in self.eps])), 4),
                    "skill_rate": round(float(np.mean([e["skills"] for e in self.eps])), 3),
                    # the share of the episodes neither hit nor fallen that ended settled (the Omni env's)
                    **({"stop_rate": round(float(np.mean(stops)), 4)} if (stops := [
                        e["settled"] for e in self.eps if "settled" in e and not e["hit"] and not e["fallen"]])
                       else {}),
                    "reward_mean": round(float(np.mean(self.model.ep_info_buffer and
                                                       [e["r"] for e in self.model.ep_info_buffer] or [0.0])), 3)})
                self.eps = []
            if self.rollouts % cfg.checkpoint_every == 0:
                self._save(wall)

        def _save(self, wall):
            progress["wall_s"] = wall
            progress["steps"] = int(self.num_timesteps)
            progress["sim_s"] = self.sim0 + sum(self.sim.values())
            self.model.save(str(ckpt))
            if normalize:
                venv.save(str(norm_path))
            prog_path.write_text(json.dumps(progress, indent=1))
            if progress["curve"]:
                c = progress["curve"][-1]
                say(f"{c['steps']} steps, {wall / 60:.1f} min: dodge {c['dodge_rate']:.2f}, falls {c['fall_rate']:.2f}"
                    + (f", stop {c['stop_rate']:.2f}" if "stop_rate" in c else ""))

    cb = Progress()
    remaining = max(cfg.total_steps - model.num_timesteps, 0)
    if remaining and progress["wall_s"] < cfg.budget_s:
        model.learn(total_timesteps=remaining, callback=cb, reset_num_timesteps=False, progress_bar=False)
        cb._save(cb.wall0 + time.time() - cb.t0)
    venv.close()
    return model, venv, progress
