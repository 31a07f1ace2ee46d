"""``aprebot train omni``: PPO on the point cloud through a PD-RiskNet-style encoder.

Omni-Perception's training code is not public; this is a re-implementation of its idea under
this project's CPU budget (≤ 75 min on 2 cores). The policy (:class:`PDRiskNet` + an MLP):

- the proximal set (``K_PROX`` points by farthest-point sampling within 2.5 m) and the distal set
  (``K_DIST`` points by sorted subsampling, 2.5–10 m) of each of the ``HISTORY_LAGS_S`` frames go
  through their own shared per-point MLP (4 → w → w) and a max-pool (PointNet), each set's
  pooled features of all frames through its own history layer (an MLP over the stacked frames);
- both codes and the proprioception (base velocity, previous action) go to the actor and critic
  MLPs; the action is a planar body velocity in [-1, 1]² × ``max_speed_m_s``.

The settings are :class:`~aprebot.train.settings.OmniTrainSettings` (section ``train_omni``) and
:class:`~aprebot.train.settings.OmniEnvSettings`. Checkpoints, resumption and the wall budget are
:func:`aprebot.train.rl.ppo.ppo_learn`'s.
At the end the deterministic actor is exported to ONNX (``aprebot/models/omni.onnx``), scored on
held-out engagements against standing still, and the card (``omni.md``/``omni.json``) and the
learning curve (``omni_curve.png``) are written.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from aprebot.core.model_hash import stamp_model_hash
from aprebot.methods.omni_features import (FEATURES_VERSION, HISTORY_LAGS_S, K_DIST, K_PROX, N_ACTIONS, N_OBS,
                                           N_POINT_ROWS, N_PROPRIO)
from aprebot.train.omni.env import OmniEnv
from aprebot.train.rl.curve import plot_curve
from aprebot.train.rl.export import export_onnx
from aprebot.train.rl.ppo import ppo_learn
from aprebot.train.settings import OmniEnvSettings, OmniTrainSettings, ReflexEnvSettings

__all__ = ["train_omni", "export_omni", "evaluate_omni", "pd_risknet_class"]


def pd_risknet_class():
    """The SB3 features extractor (built lazily: torch and stable-baselines3 are training-only)."""
    import torch
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    nn = torch.nn
    n_lags = len(HISTORY_LAGS_S)

    class PDRiskNet(BaseFeaturesExtractor):
        """Proximal and distal PointNet encoders, each with a history layer over the frames."""

        def __init__(self, observation_space, width: int = 32, code: int = 64):
            super().__init__(observation_space, features_dim=2 * code + N_PROPRIO)
            self.prox = nn.Sequential(nn.Linear(4, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())
            self.dist = nn.Sequential(nn.Linear(4, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())
            self.prox_hist = nn.Sequential(nn.Linear(n_lags * width, code), nn.ReLU())
            self.dist_hist = nn.Sequential(nn.Linear(n_lags * width, code), nn.ReLU())

        def forward(self, obs):
            n = obs.shape[0]
            pts = obs[:, :N_POINT_ROWS * 4].reshape(n, n_lags, K_PROX + K_DIST, 4)
            mask = pts[..., 3:4]
            fp = (self.prox(pts[:, :, :K_PROX]) * mask[:, :, :K_PROX]).amax(dim=2)
            fd = (self.dist(pts[:, :, K_PROX:]) * mask[:, :, K_PROX:]).amax(dim=2)
            return torch.cat([self.prox_hist(fp.reshape(n, -1)), self.dist_hist(fd.reshape(n, -1)),
                              obs[:, N_POINT_ROWS * 4:]], dim=1)

    return PDRiskNet


def _gym_env(seed: int, env_cfg: OmniEnvSettings, reflex: ReflexEnvSettings | None = None):
    import gymnasium as gym

    class _Env(gym.Env):
        metadata = {"render_modes": []}

        def __init__(self):
            self.env = OmniEnv(env_cfg, seed=seed, reflex=reflex)
            self.observation_space = gym.spaces.Box(-np.inf, np.inf, (N_OBS,), np.float32)
            self.action_space = gym.spaces.Box(-1.0, 1.0, (N_ACTIONS,), np.float32)
            self._episode = 0

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self._episode += 1
            return self.env.reset(None if seed is None else seed), {}

        def step(self, action):
            obs, r, done, info = self.env.step(action)
            info = dict(info)
            info["sim_s_total"] = self.env.sim_s_total
            return obs, r, done, False, info

    return _Env()


def _make(seed: int, env_cfg: OmniEnvSettings, reflex: ReflexEnvSettings | None = None):
    def f():
        import torch

        torch.set_num_threads(1)
        env = _gym_env(seed, env_cfg, reflex)
        env.env.reset(seed)  # seeds the env's own streams once; later resets continue them
        return env
    return f


def export_omni(model, path: Path, card: dict) -> Path:
    """The deterministic actor as ONNX: ``obs`` (n, N_OBS) → ``action`` (n, 2) in [-1, 1]; the
    metadata carries the features version and the card. Checked against torch."""
    import torch

    policy = model.policy.eval()

    class Actor(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.features = policy.pi_features_extractor
            self.extractor = policy.mlp_extractor
            self.head = policy.action_net

        def forward(self, obs):
            return torch.clamp(self.head(self.extractor.forward_actor(self.features(obs))), -1.0, 1.0)

    return export_onnx(Actor().eval(), path, N_OBS, {"features_version": str(FEATURES_VERSION), "n_obs": str(N_OBS),
                                                     "n_actions": str(N_ACTIONS), "card": json.dumps(card)})


def evaluate_omni(act, episodes: int, seed: int = 90_000, env_cfg: OmniEnvSettings | None = None,
                  reflex: ReflexEnvSettings | None = None) -> dict:
    """Dodge and stop figures of ``act(obs) -> action`` on held-out episodes (seeds from ``seed``),
    per kind (a no-threat episode's kind is its distractor's): ``dodge_rate`` the share not hit,
    ``stop_rate`` the share of those neither hit nor fallen that ended settled (the robot still
    for ``settle_hold_s`` after the pass; still at the end of a no-threat episode)."""
    env = OmniEnv(env_cfg or OmniEnvSettings(), seed=seed, reflex=reflex)
    rows = []
    for k in range(episodes):
        obs = env.reset(seed + k)
        done, total = False, 0.0
        while not done:
            obs, r, done, info = env.step(act(obs))
            total += r
        e = info["engagement"]
        kind = e.get("distractor") or e["kind"]
        rows.append((kind, e["hit"], e["fallen"], e["energy_j"], total, e.get("settled", False), e.get("t_settle_s")))

    def rates(sel: list) -> dict:
        clean = [r for r in sel if not r[1] and not r[2]]
        t_settle = [r[6] for r in clean if r[5] and r[6] is not None]
        return {"n": len(sel), "dodge_rate": round(1 - float(np.mean([r[1] for r in sel])), 4),
                "stop_rate": round(float(np.mean([r[5] for r in clean])), 4) if clean else None,
                "t_settle_s_median": round(float(np.median(t_settle)), 3) if t_settle else None}

    out = {"episodes": episodes, **{k: v for k, v in rates(rows).items() if k != "n"},
           "falls": int(sum(r[2] for r in rows)), "energy_j_mean": round(float(np.mean([r[3] for r in rows])), 2),
           "return_mean": round(float(np.mean([r[4] for r in rows])), 3), "by_kind": {}}
    for kind in sorted({r[0] for r in rows}):
        out["by_kind"][kind] = rates([r for r in rows if r[0] == kind])
    return out


def _stand(obs) -> np.ndarray:
    return np.zeros(N_ACTIONS, dtype=np.float32)


def train_omni(out_dir: Path, cfg: OmniTrainSettings, *, model_path: Path, env_cfg: OmniEnvSettings | None = None,
               reflex: ReflexEnvSettings | None = None, command: str = "aprebot train omni", say=print) -> dict:
    """Train (resuming from ``out_dir``), export, score, write the card and the curve; ``reflex``:
    the reflex environment's settings under the Omni environment (default: the declared ones)."""
    import torch
    from stable_baselines3 import PPO

    env_cfg = env_cfg or OmniEnvSettings()
    fns = [_make(cfg.seed * 1000 + i, env_cfg, reflex) for i in range(cfg.n_envs)]

    def build(venv):
        model = PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                    learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
                    ent_coef=cfg.ent_coef, seed=cfg.seed, device="cpu", verbose=0,
                    policy_kwargs={"features_extractor_class": pd_risknet_class(),
                                   "features_extractor_kwargs": {"width": cfg.width, "code": cfg.code},
                                   "net_arch": {"pi": [cfg.hidden, cfg.hidden], "vf": [cfg.hidden, cfg.hidden]},
                                   "log_std_init": cfg.log_std_init})
        with torch.no_grad():  # start at standing still: the exploration noise does the rest
            model.policy.action_net.weight.mul_(0.01)
            model.policy.action_net.bias.zero_()
        return model

    env_json = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(env_cfg).items()}
    model, _, progress = ppo_learn(out_dir, cfg, fns, build, normalize=False, say=say,
                                   stage={"command": command, "env": env_json})
    wall, steps = progress["wall_s"], int(model.num_timesteps)
    card = {"command": command, "seed": cfg.seed, "steps": steps, "wall_s": round(wall, 1),
            "steps_per_s": round(steps / max(wall, 1e-9), 1), "sim_s": round(progress.get("sim_s", 0.0), 1),
            "features_version": FEATURES_VERSION, "config": asdict(cfg), "env": env_json,
            "stages": progress.get("stages", [])}
    export_omni(model, model_path, card)
    import onnxruntime as ort

    sess = ort.InferenceSession(str(model_path), providers=["CPUExecutionProvider"])
    act = lambda o: sess.run(None, {"obs": o.reshape(1, -1).astype(np.float32)})[0][0]  # noqa: E731
    card["held_out"] = {"omni": evaluate_omni(act, cfg.eval_episodes, env_cfg=env_cfg, reflex=reflex),
                        "stand_still": evaluate_omni(_stand, cfg.eval_episodes, env_cfg=env_cfg, reflex=reflex)}
    export_omni(model, model_path, card)
    model_path.with_suffix(".json").write_text(json.dumps(card, indent=1) + "\n")
    title = "Omni baseline (PD-RiskNet re-implementation): PPO training"
    for i, st in enumerate(progress.get("stages", [])[1:], start=2):
        title += (f" (stage {i} from {st['from_steps']:,} steps: "
                  f"{100 * st['stage']['env'].get('distractor_fraction', 0.0):.0f} % distractors)")
    plot_curve(progress["curve"], model_path.with_name(model_path.stem + "_curve.png"), title=title,
               xlabel="decisions (PPO steps)", skills=False)
    _write_card(model_path.with_suffix(".md"), card)
    card["sha256"] = stamp_model_hash(model_path)  # into omni.json and .md: checked when the model loads
    return card


def _write_card(path: Path, card: dict) -> None:
    h = card["held_out"]
    def pct(x) -> str:
        return "—" if x is None else f"{x:.2f}"

    rows = "\n".join(f"| {name} | {r['dodge_rate']:.3f} | {pct(r.get('stop_rate'))} | "
                     + ", ".join(f"{k} {v['dodge_rate']:.2f} / {pct(v.get('stop_rate'))} (n={v['n']})"
                                 for k, v in r["by_kind"].items())
                     + f" | {r['falls']} | {r['energy_j_mean']} |" for name, r in h.items())
    c = card["config"]
    st = card.get("stages", [])
    stages = "" if len(st) < 2 else "- In stages, each resuming the one before (the same run folder):\n" + "\n".join(
        f"  {i + 1}. from step {x['from_steps']} ({x['from_wall_s'] / 60:.1f} min): `{x['stage']['command']}`, "
        f"distractor fraction {x['stage']['env'].get('distractor_fraction', 0.0)}" for i, x in enumerate(st))
    path.write_text(f"""# Omni baseline: a PD-RiskNet re-implementation trained by PPO on CPU

Omni-Perception (CoRL 2025) has no public training code. This model re-implements its idea under
this project's CPU budget; it is a baseline for the paper's Table I, not the authors' policy.

- Made by: `{card['command']}` (seed {card['seed']}), {card['steps']} PPO steps (one per 40 ms decision),
  {card['wall_s'] / 60:.1f} min on this machine in all ({card['steps_per_s']} steps/s, {card['sim_s']:.0f} s simulated).
{stages}
- Environment: `aprebot.train.omni.env.OmniEnv` — the reflex environment's Go2 with the walking policy,
  balls, sticks and walking people from any direction, domain randomisation of mass, friction and
  joint damping; episodes outlast the engagement (the policy in control until the robot is still
  {card['env']['settle_hold_s']} s after the pass, at most {card['env']['tail_s']} s), and
  {100 * card['env']['distractor_fraction']:.0f} % have no threat (a person walking past or standing, a ball at rest,
  {card['env']['distractor_s']} s, moving costs); a reduced LiDAR pattern ({card['env']['rays']} random rays per 20 Hz frame over the MID-360's
  field of view, analytic hits on the obstacle). Evaluation in the missions uses the full simulated MID-360.
- Policy: PD-RiskNet-style encoder (proximal {K_PROX} points by farthest-point sampling, distal {K_DIST} by
  sorted subsampling, frames at lags {list(HISTORY_LAGS_S)} s, per-point MLP width {c['width']}, history
  code {c['code']}) + MLP {c['hidden']}×{c['hidden']}; action: planar body velocity (vx, vy) in
  [-1, 1] × {card['env']['max_speed_m_s']} m/s, sent to the walking policy. Features version {card['features_version']}.

Held out ({h['omni']['episodes']} episodes, seeds 90000+), same environment: the dodge rate is the share
not hit; the stop rate the share of those neither hit nor fallen that ended settled (still for
{card['env']['settle_hold_s']} s after the pass, within {card['env']['tail_s']} s of it; still at the end of a
no-threat episode). By kind: dodge / stop.

| policy | dodge rate | stop rate | by kind | falls | energy (J) |
|---|---|---|---|---|---|
{rows}

Learning curve: `omni_curve.png`.
""")
