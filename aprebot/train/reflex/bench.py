"""``aprebot bench train-env`` and ``aprebot bench reflex``.

- train-env: how fast the PPO environment runs (decisions/s, simulated s per wall s) beside the
  bare MuJoCo physics of the same model measured in the same run (one core each).
- reflex: the standard dodge grid under the oracle with no tree in between: balls at 4, 6, 8 m/s
  from the front, left, right and rear aimed at the base at leg (0.15 m), body (0.3 m) and high
  (0.45 m) heights (the ball at the top of its arc there, radius 0.1 m), and sticks (2 m/s) at leg
and body height from the four sides; the reflex
  triggered at a time to contact of 0.6 s. Each registered reflex policy acts through its runtime
  class (``ReflexEvade``'s call) on the environment's noise-free observation; t_clear is the time
  from the trigger until the robot's body, frozen where it is, is out of the obstacle's swept
  volume.
"""

from __future__ import annotations

import math
import time

import numpy as np

from aprebot.decision.reflex import REFLEX_POLICIES
from aprebot.decision.reflex.base import ReflexObservation
from aprebot.decision.reflex.features import N_ACTIONS
from aprebot.train.reflex.env import ReflexEnv, ReflexEnvConfig, bare_physics_rtf, sample_engagement

__all__ = ["bench_train_env", "bench_reflex", "dodge_grid", "format_bench_reflex", "format_bench_train_env"]

DIRECTIONS = {"front": 0.0, "left": math.pi / 2, "right": -math.pi / 2, "rear": math.pi}
BALL_SPEEDS = (4.0, 6.0, 8.0)
BALL_HEIGHTS = {"leg": 0.15, "body": 0.3, "high": 0.45}
STICK_HEIGHTS = {"leg": 0.15, "body": 0.3}
TRIGGER_TTC_S = 0.6


def bench_train_env(seconds: float = 10.0, seed: int = 0) -> dict:
    """Env decisions/s and real-time factor (random actions), and the bare physics RTF of the
    same model (mean of a measurement before and after); ratio = env_rtf / physics_rtf."""
    phys0 = bare_physics_rtf(max(seconds / 5, 1.0))
    env = ReflexEnv(ReflexEnvConfig(), seed=seed)
    rng = np.random.default_rng(seed)
    env.reset()
    steps, episodes, sim0 = 0, 0, env.sim_s_total
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, done, _ = env.step(rng.uniform(-1.0, 1.0, N_ACTIONS))
        steps += 1
        if done:
            episodes += 1
            env.reset()
    wall = time.perf_counter() - t0
    phys1 = bare_physics_rtf(max(seconds / 5, 1.0))
    physics = 0.5 * (phys0 + phys1)
    env_rtf = (env.sim_s_total - sim0) / wall
    return {"env_steps_per_s": round(steps / wall, 1), "env_rtf": round(env_rtf, 2), "physics_rtf": round(physics, 2),
            "ratio": round(env_rtf / physics, 3), "episodes": episodes, "steps": steps, "wall_s": round(wall, 1)}


def format_bench_train_env(r: dict) -> str:
    return (f"reflex training env: {r['env_steps_per_s']} decisions/s, {r['env_rtf']}x real time "
            f"({r['episodes']} episodes in {r['wall_s']} s)\nbare physics of the same model: {r['physics_rtf']}x "
            f"real time\nratio env/physics: {r['ratio']} (aim >= 0.25)")


def dodge_grid() -> list[dict]:
    """The bench's cases: kind, speed m/s, from (direction name), height name and m."""
    cases = []
    for direction in DIRECTIONS:
        for speed in BALL_SPEEDS:
            for hname, h in BALL_HEIGHTS.items():
                cases.append({"kind": "ball", "speed_m_s": speed, "from": direction, "height": hname, "height_m": h})
        for hname, h in STICK_HEIGHTS.items():
            cases.append({"kind": "stick", "speed_m_s": 2.0, "from": direction, "height": hname, "height_m": h})
    return cases


def _run_case(env: ReflexEnv, policy, case: dict, seed: int) -> dict:
    def engagement(rng, base_xy, yaw, cfg):
        return sample_engagement(rng, base_xy, yaw, cfg, kind=case["kind"], speed_m_s=case["speed_m_s"],
                                 from_rad=DIRECTIONS[case["from"]], height_m=case["height_m"], offset_m=0.0,
                                 ttc_s=TRIGGER_TTC_S, radius_m=0.1 if case["kind"] == "ball" else None,
                                 vz_aim_m_s=0.0)

    env.reset(seed, engagement=engagement)
    policy.reset()
    done, info = False, {}
    while not done:
        robot, target, beta = env._last
        action = policy.act(ReflexObservation(env.t, robot, target, beta, skill_active=False))
        _, _, done, info = env.step_command(action.skill, action.v_body)
    e = info["engagement"]
    return {**case, "dodged": not e["hit"], "fallen": e["fallen"], "t_clear_s": e["t_clear_s"],
            "energy_j": e["energy_j"], "skills": e["skills"]}


def bench_reflex(config, policies=("analytic_sidestep", "learned"), seed: int = 0) -> dict:
    """The dodge grid for each policy (see the module's doc)."""
    env_cfg = ReflexEnvConfig.from_config(config, randomise=False)
    env = ReflexEnv(env_cfg, seed=seed, track_clear=True)
    cases = dodge_grid()
    out = {"policies": {}, "cases": len(cases), "trigger_ttc_s": TRIGGER_TTC_S}
    for name in policies:
        if name not in REFLEX_POLICIES:
            raise ValueError(f"unknown reflex policy {name!r} (known: {', '.join(sorted(REFLEX_POLICIES))})")
        policy = REFLEX_POLICIES[name](config)
        rows = [_run_case(env, policy, c, seed + k) for k, c in enumerate(cases)]
        clears = [r["t_clear_s"] for r in rows if r["t_clear_s"] is not None]
        by = {}
        for r in rows:
            key = f"{r['kind']}_{r['height']}"
            by.setdefault(key, []).append(r["dodged"])
        skills: dict[str, int] = {}
        for r in rows:
            for s in r["skills"]:
                skills[s] = skills.get(s, 0) + 1
        out["policies"][name] = {
            "dodge_rate": round(float(np.mean([r["dodged"] for r in rows])), 4),
            "t_clear_s": {"median": round(float(np.median(clears)), 3) if clears else None,
                          "p90": round(float(np.percentile(clears, 90)), 3) if clears else None,
                          "never": len(rows) - len(clears)},
            "falls": int(sum(r["fallen"] for r in rows)),
            "energy_j": {"mean": round(float(np.mean([r["energy_j"] for r in rows])), 2)},
            "dodge_rate_by_case": {k: round(float(np.mean(v)), 3) for k, v in sorted(by.items())},
            "skills": skills,
            "cases": rows,
        }
    return out


def format_bench_reflex(r: dict) -> str:
    lines = [f"dodge grid: {r['cases']} cases (balls 4/6/8 m/s x front/left/right/rear x leg/body/high, sticks "
             f"x leg/body), reflex triggered at TTC {r['trigger_ttc_s']} s, oracle observation, no tree"]
    lines.append(f"{'policy':20s} {'dodge':>6s} {'t_clear med':>11s} {'p90':>6s} {'never':>5s} {'falls':>5s} "
                 f"{'energy J':>8s}")
    for name, p in r["policies"].items():
        t = p["t_clear_s"]
        lines.append(f"{name:20s} {p['dodge_rate']:6.3f} {str(t['median']):>11s} {str(t['p90']):>6s} "
                     f"{t['never']:5d} {p['falls']:5d} {p['energy_j']['mean']:8.1f}")
        lines.append("    by case: " + ", ".join(f"{k} {v:.2f}" for k, v in p["dodge_rate_by_case"].items()))
        lines.append(f"    skills: {p['skills'] or 'none'}")
    return "\n".join(lines)
