"""``aprebot train reflex``: PPO (stable-baselines3) over the skills in :class:`ReflexEnv`.

The settings are :class:`~aprebot.train.settings.ReflexTrainSettings` (section ``train_reflex``) and
:class:`~aprebot.train.settings.ReflexEnvSettings`. The run (:func:`aprebot.train.rl.ppo.ppo_learn`)
checkpoints every ``checkpoint_every`` rollouts into ``out`` (``checkpoint.zip`` with the
optimiser state, ``progress.json`` with the steps, wall time and learning curve), and the same
command resumes it; it stops at ``total_steps`` or when the wall-time budget (summed over
resumptions) is spent. At the end it exports the deterministic actor to ONNX
(``aprebot/models/reflex.onnx``, metadata: features version, the card), scores it against the
analytic sidestep on held-out engagements, and writes the model card (``reflex.md``) and the
learning curve (``reflex_curve.png``).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.model_hash import stamp_model_hash
from aprebot.decision.reflex.features import N_ACTIONS, N_OBS
from aprebot.decision.reflex.learned import FEATURES_VERSION
from aprebot.train.reflex.env import ReflexEnv
from aprebot.train.rl.curve import plot_curve
from aprebot.train.rl.export import export_onnx
from aprebot.train.rl.ppo import ppo_learn
from aprebot.train.settings import ReflexEnvSettings, ReflexTrainSettings

__all__ = ["GymReflexEnv", "train_reflex", "export_actor", "evaluate_policy"]

LOG = get_logger("aprebot.train.reflex")


def _gym():
    import gymnasium as gym
    return gym


class GymReflexEnv:  # a gymnasium.Env (built lazily so the module imports without gymnasium)
    def __new__(cls, seed: int = 0, env_cfg: ReflexEnvSettings | None = None):
        gym = _gym()

        class _Env(gym.Env):
            metadata = {"render_modes": []}

            def __init__(self):
                self.env = ReflexEnv(env_cfg or ReflexEnvSettings(), seed=seed)
                self.observation_space = gym.spaces.Box(-np.inf, np.inf, (N_OBS,), np.float32)
                self.action_space = gym.spaces.Box(-1.0, 1.0, (N_ACTIONS,), np.float32)

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                return self.env.reset(seed), {}

            def step(self, action):
                obs, r, done, info = self.env.step(action)
                info = dict(info)
                info["sim_s_total"] = self.env.sim_s_total
                return obs, r, done, False, info

        return _Env()


def _make(seed: int, env_cfg: ReflexEnvSettings):
    def f():
        import torch

        torch.set_num_threads(1)
        return GymReflexEnv(seed, env_cfg)
    return f


def export_actor(model, path: Path, card: dict, norm=None) -> Path:
    """The PPO actor's deterministic action (the Gaussian's mean) as ONNX: ``obs`` (n, N_OBS) →
    ``action`` (n, N_ACTIONS), with the training's observation normalisation ``norm`` = (mean,
    std, clip) inside; checked against torch."""
    import torch

    policy = model.policy.eval()

    mean, std, clip = norm if norm is not None else (np.zeros(N_OBS, np.float32), np.ones(N_OBS, np.float32), 1e9)

    class Actor(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.extractor = policy.mlp_extractor
            self.head = policy.action_net
            self.register_buffer("mean", torch.as_tensor(mean))
            self.register_buffer("std", torch.as_tensor(std))
            self.clip = float(clip)

        def forward(self, obs):
            x = torch.clamp((obs - self.mean) / self.std, -self.clip, self.clip)
            return self.head(self.extractor.forward_actor(x))

    return export_onnx(Actor().eval(), path, N_OBS, {"features_version": str(FEATURES_VERSION), "n_obs": str(N_OBS),
                                                     "n_actions": str(N_ACTIONS), "card": json.dumps(card)})


def evaluate_policy(act, episodes: int, seed: int = 90_000, env_cfg: ReflexEnvSettings | None = None) -> dict:
    """Dodge figures of ``act(obs) -> action`` on held-out engagements (seeds from ``seed``)."""
    env = ReflexEnv(env_cfg or ReflexEnvSettings(), seed=seed)
    hits = falls = 0
    energy, skills, ret = [], {}, []
    for k in range(episodes):
        obs = env.reset(seed + k)
        done, total = False, 0.0
        while not done:
            obs, r, done, info = env.step(act(obs))
            total += r
        ep = info["engagement"]
        hits += ep["hit"]
        falls += ep["fallen"]
        energy.append(ep["energy_j"])
        ret.append(total)
        for s in ep["skills"]:
            skills[s] = skills.get(s, 0) + 1
    return {"episodes": episodes, "dodge_rate": round(1 - hits / episodes, 4), "falls": int(falls),
            "energy_j_mean": round(float(np.mean(energy)), 2), "return_mean": round(float(np.mean(ret)), 3),
            "skills": skills}


def walk_only_action(obs) -> np.ndarray:
    """The analytic sidestep through the walking policy (never a skill): the reference."""
    a = np.full(N_ACTIONS, -1.0, dtype=np.float32)
    a[0] = 1.0
    return a


def train_reflex(out_dir: Path, cfg: ReflexTrainSettings, *, model_path: Path, env_cfg: ReflexEnvSettings | None = None,
                 command: str = "aprebot train reflex", say=print) -> dict:
    """Train (resuming from ``out_dir``), export, score, write the card and the curve."""
    import torch
    from stable_baselines3 import PPO

    env_cfg = env_cfg or ReflexEnvSettings()
    n_curve = len(json.loads((out_dir / "progress.json").read_text()).get("curve", [])) \
        if (out_dir / "progress.json").is_file() else 0
    fns = [_make(cfg.seed * 1000 + i + 17 * n_curve, env_cfg) for i in range(cfg.n_envs)]

    def build(venv):
        model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                    learning_rate=cfg.learning_rate, gamma=cfg.gamma, ent_coef=cfg.ent_coef, seed=cfg.seed,
                    policy_kwargs={"net_arch": [cfg.hidden, cfg.hidden]}, device="cpu", verbose=0)
        # start near the analytic reflex: "keep walking" scores walk_bias above the skills, and a
        # narrower exploration noise, so a skill is tried in about a quarter of the engagements at
        # first rather than 5 in 6 (random skills mostly fall or get hit, which teaches little)
        with torch.no_grad():
            model.policy.action_net.bias[0] += cfg.walk_bias
            model.policy.log_std.fill_(cfg.log_std_init)
        return model

    model, venv, progress = ppo_learn(out_dir, cfg, fns, build, normalize=True, say=say)
    wall, steps = progress["wall_s"], int(model.num_timesteps)
    card = {"command": command, "seed": cfg.seed, "steps": steps, "wall_s": round(wall, 1),
            "steps_per_s": round(steps / max(wall, 1e-9), 1), "sim_s": round(progress.get("sim_s", 0.0), 1),
            "config": asdict(cfg), "env": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(env_cfg).items()}}
    norm = (venv.obs_rms.mean.astype(np.float32), np.sqrt(venv.obs_rms.var + venv.epsilon).astype(np.float32),
            float(venv.clip_obs))
    export_actor(model, model_path, card, norm)
    # held-out comparison with the walking-only analytic sidestep, and the final reward terms
    import onnxruntime as ort

    sess = ort.InferenceSession(str(model_path), providers=["CPUExecutionProvider"])
    act = lambda o: sess.run(None, {"obs": o.reshape(1, -1).astype(np.float32)})[0][0]  # noqa: E731
    card["held_out"] = {"learned": evaluate_policy(act, cfg.eval_episodes, env_cfg=env_cfg),
                        "analytic_sidestep": evaluate_policy(walk_only_action, cfg.eval_episodes, env_cfg=env_cfg)}
    card["final_reward_terms"] = _reward_terms(act, min(cfg.eval_episodes, 100), env_cfg)
    export_actor(model, model_path, card, norm)
    model_path.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")
    plot_curve(progress["curve"], model_path.with_name(model_path.stem + "_curve.png"),
               title="Learned reflex: PPO training (rollouts of the training environment)",
               xlabel="engagements (PPO steps)")
    _write_card(model_path.with_suffix(".md"), card)
    card["sha256"] = stamp_model_hash(model_path)  # into reflex.json and .md: checked when the model loads
    return card


def _reward_terms(act, episodes: int, env_cfg) -> dict:
    env = ReflexEnv(env_cfg, seed=95_000)
    sums: dict[str, float] = {}
    for k in range(episodes):
        obs = env.reset(95_000 + k)
        done = False
        while not done:
            obs, r, done, info = env.step(act(obs))
            for name, v in info["terms"].items():
                sums[name] = sums.get(name, 0.0) + v
    return {k: round(v / episodes, 4) for k, v in sums.items()}


def _write_card(path: Path, card: dict) -> None:
    h = card["held_out"]
    rows = "\n".join(f"| {name} | {r['dodge_rate']:.3f} | {r['falls']} | {r['energy_j_mean']} | {r['skills']} |"
                     for name, r in h.items())
    terms = ", ".join(f"{k} {v}" for k, v in card["final_reward_terms"].items())
    path.write_text(f"""# Learned reflex (PPO over the evasive skills)

- Made by: `{card['command']}` (seed {card['seed']}), {card['steps']} env steps (one engagement each),
  {card['wall_s'] / 60:.1f} min on this machine ({card['steps_per_s']} steps/s, {card['sim_s']:.0f} s simulated).
- Environment: `aprebot.train.reflex.env.ReflexEnv` (balls 3–8 m/s and sticks from any direction,
  domain randomisation of mass, friction, joint damping, observation noise and latency).
- Policy: MLP {card['config']['hidden']}×{card['config']['hidden']} (tanh), 13 observations → 6 choice
  scores + intensity + timing, one plan per engagement (`aprebot/decision/reflex/features.py`); ONNX
  with the deterministic action and the observation normalisation.
- Final reward terms (mean per episode, held-out): {terms}.

Held out ({h['learned']['episodes']} engagements, seeds 90000+): the learned reflex against the analytic
sidestep through the walking policy, in the same environment.

| policy | dodge rate | falls | energy (J) | skills used |
|---|---|---|---|---|
{rows}

Learning curve: `reflex_curve.png`.
""")

