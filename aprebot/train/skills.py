"""``aprebot train skills``: optimise the evasive skills' phase tables offline with CMA-ES.

Each skill (:mod:`aprebot.core.skills`) is a parameterised joint-target trajectory; CMA-ES
(the ``cmaes`` package) searches its parameters, normalised to [0, 1] between the bounds in
``SKILL_PARAMS``, in the MuJoCo Go2 with the motors' torque–speed limit. Every candidate of a
generation is scored on the same starts (:class:`aprebot_sim.world.skill_player.SkillStart`): standing
ones at nominal dynamics, random entries (walking up to 1 m/s any way, turning up to ±2 rad/s,
any gait phase and heading) at nominal dynamics, and random entries under random dynamics
(friction 0.4–1.2, payload 0–3 kg, motor strength ×0.8–1.1, command delay 0–40 ms). What a
skill is scored on (:func:`score_outcome`):

- ``hop``: time until the base is 0.3 m to the commanded side (both directions) and how far it
  is 0.36 s in; ``dash``: 0.35 m forward, how far 0.42 s in; ``backoff``: 0.3 m back, 0.40 s in.
- ``crouch``: time until the base is at or below 0.18 m, without going under 0.16 m (the fall
  line is 0.15 m), held ≥ 0.15 s.
- ``jump``: time until every foot is 0.15 m off the floor; apex clearance not beyond 0.25 m.
- all: staying upright through the skill and 1 s of walking after it (a fall costs 10, more than
  any gain), back to walking (base planar speed < 0.2 m/s) soon after the skill, little tilt,
  drift and energy.

The result is ``aprebot/models/skills.json`` (parameters, held-out scores, curves) and its model
card ``skills.md`` (with ``skills_curve.png`` beside it when matplotlib is there); the search's
state is saved in the run directory every generation, so the same command resumes.
"""

from __future__ import annotations

import json
import math
import pickle
import time
from pathlib import Path

import numpy as np

from aprebot.core.log import get_logger
from aprebot.core.model_hash import stamp_model_hash
from aprebot.core.physics import CONTROL_PERIOD_S
from aprebot.robot.skill_tables import SKILL_PARAMS, SKILLS, SkillCommand, default_skill_params, skill_params_path
from aprebot.train.settings import SkillTrainSettings

__all__ = ["score_outcome", "skill_metrics", "train_skills", "make_starts", "TRAIN_ORDER"]

LOG = get_logger("aprebot.train.skills")
CROUCH_M = 0.18
CROUCH_FLOOR_M = 0.16
JUMP_CLEAR_M = 0.15
JUMP_MAX_CLEAR_M = 0.25
#: Back to walking (base planar speed < 0.2 m/s, ``aprebot_sim.world.skill_player.SETTLE_SPEED_M_S``)
#: within this, s, after the skill.
SETTLE_GOAL_S = 0.6
#: A fall costs this, more than any gain a skill can score.
FALL_COST = 10.0
#: The order skills are searched in (the movers first).
TRAIN_ORDER = ("hop", "dash", "backoff", "crouch", "jump")
#: The most a mover may go past its goal at the skill's end, m (the gate's fence check takes the
#: skills' displacement as known: ``aprebot.robot.go2.gate.SKILL_DISPLACEMENT_M``).
OVERSHOOT_M = 0.15


def _directions(name: str) -> tuple[float, ...]:
    return (1.0, -1.0) if name == "hop" else (1.0,)


def score_outcome(name: str, outcome, direction: float = 1.0) -> float:
    """Higher is better; a fall costs :data:`FALL_COST` (more than any gain)."""
    from aprebot_sim.world.skill_player import SKILL_GOALS, skill_metrics

    mt = skill_metrics(name, outcome, direction)
    score = (-FALL_COST * mt["fallen"] - max(0.0, mt["max_tilt_rad"] - 0.5) - 0.3 * mt["drift_m"]
             - 0.001 * mt["energy_j"])
    settle = mt["settle_s"]
    score -= 1.0 if settle is None else 0.3 * settle + 2.0 * max(0.0, settle - SETTLE_GOAL_S)
    t = mt["t_reach_s"]
    col, sign, goal, t_read = SKILL_GOALS[name]
    if name in ("hop", "dash", "backoff"):
        if name == "hop":
            sign = 1.0 if direction >= 0 else -1.0
        # fast first: how far it is t_read s in counts beside the time to the goal
        early = float(np.interp(t_read, outcome.trace[:, 0], sign * outcome.trace[:, col]))
        score += 4.0 * min(early, goal) + (-2.0 * t if t is not None else -1.5 - 4.0 * max(0.0, goal - mt["reach"]))
        score -= 2.0 * max(0.0, mt["end_m"] - goal - OVERSHOOT_M)
    elif name == "crouch":
        low = outcome.trace[:, 3] <= CROUCH_M
        held = float(low.sum()) * CONTROL_PERIOD_S
        score += (-2.0 * t if t is not None else -1.5 - 5.0 * (mt["reach"] - CROUCH_M))
        score -= 10.0 * max(0.0, CROUCH_FLOOR_M - mt["reach"]) + max(0.0, 0.15 - held)
    else:
        score += -2.0 * t if t is not None else -1.5 - 5.0 * (JUMP_CLEAR_M - mt["reach"])
        score -= 3.0 * max(0.0, mt["reach"] - JUMP_MAX_CLEAR_M)
    return float(score)


# -- worker side ---------------------------------------------------------------------------------

_RIG = None


def _rig():
    global _RIG
    if _RIG is None:
        from aprebot_sim.world.skill_player import SkillRig

        _RIG = SkillRig()
    return _RIG


def _evaluate(job) -> tuple[float, list]:
    """(skill, full params of that skill, [(direction, SkillStart)]) → (mean score, metrics)."""
    from aprebot_sim.world.skill_player import skill_metrics

    name, values, starts = job
    params = default_skill_params()
    params[name] = values
    scores, metrics = [], []
    for direction, start in starts:
        out = _rig().run(SkillCommand(name, direction, 1.0), start, params=params)
        scores.append(score_outcome(name, out, direction))
        metrics.append(skill_metrics(name, out, direction))
    return float(np.mean(scores)), metrics


def make_starts(name: str, seed, standing: int, entries: int, randomised: int) -> list:
    """[(direction, SkillStart)]: ``standing`` nominal standing starts, ``entries`` random
    entries at nominal dynamics, ``randomised`` random entries under random dynamics, all from
    ``seed``; the hop's direction alternates."""
    from aprebot_sim.world.skill_player import SkillStart

    rng = np.random.default_rng(seed)
    starts = [SkillStart.nominal() for _ in range(standing)]
    starts += [SkillStart.random(rng) for _ in range(entries)]
    starts += [SkillStart.random(rng, dynamics=True) for _ in range(randomised)]
    dirs = _directions(name)
    return [(dirs[k % len(dirs)], s) for k, s in enumerate(starts)]


def skill_metrics(name: str, outcome, direction: float = 1.0) -> dict:
    """:func:`aprebot_sim.world.skill_player.skill_metrics` (the skill's figures from one outcome)."""
    from aprebot_sim.world.skill_player import skill_metrics as metrics

    return metrics(name, outcome, direction)


def _denorm(name: str, x: np.ndarray) -> dict[str, float]:
    spec = SKILL_PARAMS[name]
    return {k: float(lo + (hi - lo) * min(max(xi, 0.0), 1.0)) for xi, (k, (_, lo, hi)) in zip(x, spec.items())}


def _norm(name: str, values: dict[str, float]) -> np.ndarray:
    spec = SKILL_PARAMS[name]
    return np.array([min(max((values[k] - lo) / (hi - lo), 0.0), 1.0) for k, (_, lo, hi) in spec.items()])


def _initial(name: str) -> dict[str, float]:
    """Where the search starts: the shipped parameters (their defaults where missing)."""
    from aprebot.robot.skill_tables import shipped_skill_params

    return dict(shipped_skill_params()[name])


def train_skills(out_dir: Path, cfg: SkillTrainSettings, *, skills=TRAIN_ORDER, model_path: Path | None = None,
                 command: str = "aprebot train skills") -> dict:
    """CMA-ES per skill; resumes from ``out_dir`` (``state.json`` + ``cma-<skill>.pkl``, saved
    every generation); writes ``skills.json`` + ``skills.md`` (and ``skills_curve.png``)."""
    from multiprocessing import get_context

    from cmaes import CMA

    out_dir.mkdir(parents=True, exist_ok=True)
    state_path = out_dir / "state.json"
    state = json.loads(state_path.read_text()) if state_path.is_file() else {}
    grows = {"generations", "hop_generations", "dash_generations", "backoff_generations"}  # more generations: go on
    same = {k: v for k, v in cfg.__dict__.items() if k not in grows}
    if state and {k: v for k, v in state.get("config", {}).items() if k not in grows} != same:
        LOG.warning("skills_state_config_changed", path=str(state_path), action="starting afresh")
        state = {}
        for f in out_dir.glob("cma-*.pkl"):
            f.unlink()
    state["config"] = cfg.__dict__
    state.setdefault("skills", {})
    state.setdefault("wall_s", 0.0)
    t_start = time.time() - state["wall_s"]
    pool = get_context("spawn").Pool(cfg.workers) if cfg.workers > 1 else None
    run = (lambda jobs: pool.map(_evaluate, jobs)) if pool else (lambda jobs: [_evaluate(j) for j in jobs])
    try:
        for si, name in enumerate(skills):
            st = state["skills"].setdefault(name, {})
            cma_path = out_dir / f"cma-{name}.pkl"
            if st.get("names") != list(SKILL_PARAMS[name]) or not cma_path.is_file():  # fresh, or parameters changed
                st.clear()
                st["names"] = list(SKILL_PARAMS[name])
                st["initial"] = _initial(name)
                opt = CMA(mean=_norm(name, st["initial"]), sigma=cfg.sigma0, bounds=np.array([[0.0, 1.0]] * len(st["names"])),
                          seed=cfg.seed * 1000 + si, population_size=cfg.population)
            else:
                opt = pickle.loads(cma_path.read_bytes())
            while st.get("generation", 0) < cfg.generations_of(name):
                gen = st.get("generation", 0)
                starts = make_starts(name, [cfg.seed, si, gen], cfg.standing, cfg.entries, cfg.randomised)
                cands = [opt.ask() for _ in range(opt.population_size)]
                cands.append(np.clip(opt.mean, 0.0, 1.0))  # the mean, scored on the same starts
                results = run([(name, _denorm(name, c), starts) for c in cands])
                scores = np.array([r[0] for r in results])
                opt.tell([(c, -s) for c, s in zip(cands[:-1], scores[:-1])])
                k = int(np.argmax(scores))
                falls = [sum(m["fallen"] for m in r[1]) for r in results]
                if scores[k] > st.get("best_score", -1e9):
                    st.update(best_score=float(scores[k]), best=_denorm(name, cands[k]), best_generation=gen)
                st["mean"] = _denorm(name, np.clip(opt.mean, 0.0, 1.0))
                st["generation"] = gen + 1
                st.setdefault("curve", []).append({"generation": gen + 1, "mean_score": round(float(scores[-1]), 4),
                                                   "best_score": round(float(scores[k]), 4),
                                                   "mean_falls": int(falls[-1]), "starts": len(starts)})
                cma_path.write_bytes(pickle.dumps(opt))
                state["wall_s"] = time.time() - t_start
                state_path.write_text(json.dumps(state, indent=1))
                LOG.info("skills_generation", skill=name, generation=gen + 1, mean_score=round(float(scores[-1]), 3),
                         best=round(float(scores[k]), 3), mean_falls=int(falls[-1]), wall_s=round(state["wall_s"], 1))
        # choose between the shipped table, the best candidate seen (picked on few starts: often
        # lucky) and the final search mean on validation starts (seeds 20000+), fewest falls
        # first, then the higher score; then score the choice on held-out starts (seeds 10000+)
        held_out, chosen = {}, {}
        for name in skills:
            st = state["skills"][name]
            options = {"shipped": st["initial"], "best": st.get("best", st["initial"]), "mean": st.get("mean", st["initial"])}
            n_val = cfg.validation
            val = make_starts(name, [cfg.seed, 20_000, SKILLS.index(name)], n_val // 4, n_val // 2, n_val - n_val // 4 - n_val // 2)
            labels = list(options)
            results = run([(name, options[k], val) for k in labels])
            scored = {k: (sum(m["fallen"] for m in r[1]), -r[0]) for k, r in zip(labels, results)}
            label = min(scored, key=scored.get)
            chosen[name] = {"params": options[label], "from": label,
                            "validation": {k: {"falls": v[0], "score": round(-v[1], 4)} for k, v in scored.items()}}
            n = cfg.held_out
            test = make_starts(name, [cfg.seed, 10_000, SKILLS.index(name)], max(1, n // 5), n // 2, n - max(1, n // 5) - n // 2)
            chunks = [test[i::max(1, cfg.workers)] for i in range(max(1, cfg.workers))]
            parts = run([(name, options[label], c) for c in chunks if c])
            metrics = [m for p in parts for m in p[1]]
            score = float(np.mean([p[0] for p in parts]))
            held_out[name] = {"score": round(score, 4), "falls": int(sum(m["fallen"] for m in metrics)),
                              "t_reach_s_median": _median([m["t_reach_s"] for m in metrics]),
                              "reached": int(sum(m["t_reach_s"] is not None for m in metrics)),
                              "reach_mean": round(float(np.mean([m["reach"] for m in metrics])), 4),
                              "settle_s_median": _median([m["settle_s"] for m in metrics]),
                              "trials": len(metrics)}
    finally:
        if pool:
            pool.close()
            pool.join()
    wall = time.time() - t_start
    ordered = [n for n in SKILLS if n in skills]
    result = {"command": command, "seed": cfg.seed, "config": cfg.__dict__, "wall_s": round(wall, 1),
              "optimiser": "CMA-ES (cmaes)",
              "params": {n: chosen[n]["params"] for n in ordered},
              "chosen": {n: {k: v for k, v in chosen[n].items() if k != "params"} for n in ordered},
              "held_out": {n: held_out[n] for n in ordered},
              "curves": {n: state["skills"][n].get("curve", []) for n in ordered}}
    path = model_path or skill_params_path()
    path.write_text(json.dumps(result, indent=1) + "\n")
    png = path.with_name(path.stem + "_curve.png")
    plotted = _plot_curves(result["curves"], png)
    _write_card(path.with_suffix(".md"), result, png.name if plotted else None)
    result["sha256"] = stamp_model_hash(path)  # into skills.md: checked when the parameters load
    return result


def _median(values) -> float | None:
    """Median of the times reached (None when none was)."""
    vals = [v for v in values if v is not None]
    return round(float(np.median(vals)), 3) if vals else None


def _plot_curves(curves: dict, path: Path) -> bool:
    """Each skill's search curve (the mean's score and the generation's best) as a small PNG;
    False when matplotlib is missing or there is nothing to plot."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    if not any(curves.values()):
        return False
    fig, axes = plt.subplots(1, len(curves), figsize=(2.4 * len(curves), 2.4), squeeze=False)
    for ax, (name, curve) in zip(axes[0], curves.items()):
        g = [c["generation"] for c in curve]
        ax.plot(g, [c["mean_score"] for c in curve], label="mean")
        ax.plot(g, [c["best_score"] for c in curve], label="best", alpha=0.6)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("generation", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel("score", fontsize=8)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Evasive skills: CMA-ES search (score on the generation's starts)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=70)
    plt.close(fig)
    return True


def _write_card(path: Path, result: dict, png: str | None) -> None:
    c = result["config"]
    rows = "\n".join(
        f"| {n} | {h['reached']}/{h['trials']} | {h['t_reach_s_median']} | {h['reach_mean']} | {h['falls']}/{h['trials']} "
        f"| {h['settle_s_median']} | {result['chosen'][n]['from']} |" for n, h in result["held_out"].items())
    curves = "\n".join(f"- {n}: " + ", ".join(f"{p['mean_score']:.2f}" for p in cv[:: max(1, len(cv) // 8)] + cv[-1:])
                       for n, cv in result["curves"].items() if cv)
    path.write_text(f"""# Evasive skills (phase tables optimised by CMA-ES)

- Made by: `{result['command']}` (seed {result['seed']}), {result['wall_s'] / 60:.1f} min on this machine.
- Search: CMA-ES (`cmaes`), {c['population']} candidates per generation, {c['hop_generations']} generations
  for the hop, {c['dash_generations']} for the dash, {c['backoff_generations']} for the back-off,
  {c['generations']} for the crouch and the jump; every candidate
  scored on {c['standing']} standing starts, {c['entries']} random entries (walking up to 1 m/s any way,
  ±2 rad/s turning, any gait phase and heading) and {c['randomised']} random entries under random
  dynamics (friction 0.4–1.2, payload 0–3 kg, motor strength ×0.8–1.1, command delay 0–40 ms), in the
  MuJoCo Go2 with the motors' torque–speed limit. A fall costs {FALL_COST:g}, more than any gain.
- Goals: hop 0.3 m sideways, dash 0.35 m forward, back-off 0.3 m back, crouch base ≤ 0.18 m, jump
  feet ≥ 0.15 m clear; back to walking (< 0.2 m/s) within 0.6 s after.

Held out ({c['held_out']} starts per skill, seeds 10000+, full intensity, a fifth standing, half random
entries, the rest random entries under random dynamics): how often the goal was reached within the
skill, the median time to it (s, where reached), what was reached (mean: m of displacement, base
height or foot clearance), falls, the median time back to walking after the skill (s), and which
candidate was shipped (the table the search started from, the best one seen or the final search
mean, chosen on validation starts 20000+ by fewest falls, then score). `aprebot bench skills` gives
the figures against the goals.

| skill | goal reached | t_reach median (s) | reached (mean) | falls | back to walking (s) | shipped |
|---|---|---|---|---|---|---|
{rows}

Search curves (score of the search mean per generation, sampled){f': `{png}`' if png else ''}:

{curves}
""")
