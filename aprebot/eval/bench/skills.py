"""``aprebot bench skills``: what each evasive skill does at full intensity against its goals
(listed below), in the MuJoCo Go2 with the motors' torque–speed limit (:class:`aprebot_sim.world.skill_player.SkillRig`).

For each of hop left, hop right, dash, back-off, crouch and jump:

- ``t_stand_s``: time to the skill's goal from standing at nominal dynamics (friction 0.8), the
  median over a few standing starts (different standing times);
- ``reach_rate``: the share of ``entries`` random entries (walking up to 1 m/s any way, turning
  up to ±2 rad/s, any gait phase and heading; nominal dynamics) that reach the goal within the
  skill's time limit, and ``t_p90_s`` their 90th-percentile time to it (None: more than 10 %
  never reached it);
- ``falls_nominal`` over those entries, ``falls_random`` over as many random entries under random
  dynamics (friction 0.4–1.2, payload 0–3 kg, strength ×0.8–1.1, command delay 0–40 ms);
- ``walk_falls_random``: the reference — the walking policy alone, stopping from the same
  random-dynamics entries with no skill, falls this often;
- ``settle_median_s``/``settle_p90_s``: time after the skill's end until the base's planar speed
  is under 0.2 m/s (the walking policy back in control), over the nominal entries and the
  standing starts (a fall or never: infinite).

The goals (:data:`TARGETS`) are printed beside the figures. The goal of each skill is
:data:`aprebot_sim.world.skill_player.SKILL_GOALS` (hop 0.3 m to the side, dash 0.35 m forward,
back-off 0.3 m back, crouch base ≤ 0.18 m, jump feet ≥ 0.15 m clear).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np

__all__ = ["CASES", "TARGETS", "bench_skills", "format_bench_skills"]

#: (label, skill, direction).
CASES = (("hop_left", "hop", 1.0), ("hop_right", "hop", -1.0), ("dash", "dash", 1.0), ("backoff", "backoff", 1.0),
         ("crouch", "crouch", 1.0), ("jump", "jump", 1.0))
#: Per skill: time limit from standing (median, s), from random entries (s, in ≥ 90 % of them),
#: falls allowed over the entries at nominal / random dynamics, back to walking within (s).
#: None: no goal set (the back-off is "as fast as it can be").
TARGETS = {
    "hop": {"t_stand_s": 0.36, "t_entry_s": 0.50, "reach_rate": 0.9, "falls_nominal": 0, "falls_random": 2,
            "settle_s": 0.6},
    "dash": {"t_stand_s": 0.42, "t_entry_s": 0.55, "reach_rate": 0.9, "falls_nominal": 0, "falls_random": 2,
             "settle_s": 0.6},
    "backoff": {"t_stand_s": None, "t_entry_s": 0.55, "reach_rate": None, "falls_nominal": 0, "falls_random": 2,
                "settle_s": 0.6},
    "crouch": {"t_stand_s": 0.22, "t_entry_s": 0.22, "reach_rate": 0.9, "falls_nominal": 0, "falls_random": 2,
               "settle_s": 0.6},
    "jump": {"t_stand_s": 0.28, "t_entry_s": 0.28, "reach_rate": 0.9, "falls_nominal": 0, "falls_random": 2,
             "settle_s": 0.6},
}
#: Standing starts: standing still this long (s) before the skill (the median is over them).
STANDING_WALK_S = (0.6, 0.8, 1.0)

_RIG = None


def _run(job) -> list[dict]:
    """(params or None, [(label, skill, direction, SkillStart, kind)]) → one figure dict each."""
    global _RIG
    from aprebot.core.skills import SkillCommand
    from aprebot_sim.world.skill_player import SkillRig, skill_metrics

    params, items = job
    if _RIG is None:
        _RIG = SkillRig()
    out = []
    for label, skill, direction, start, kind in items:
        if skill is None:  # the reference: no skill, the walking policy stops (zero command)
            o = _RIG.walk((0.0, 0.0, 0.0), start, seconds=1.7)
            out.append({"label": label, "kind": kind, "fallen": bool(o.fallen)})
            continue
        o = _RIG.run(SkillCommand(skill, direction, 1.0), start, params=params)
        m = skill_metrics(skill, o, direction)
        out.append({"label": label, "kind": kind, "t_reach_s": m["t_reach_s"], "fallen": m["fallen"],
                    "settle_s": m["settle_s"], "reach": m["reach"]})
    return out


def _pct(values, q: float) -> float | None:
    """The q-th percentile of times where None (never) counts as infinite; None if infinite."""
    v = np.array([math.inf if x is None else x for x in values], dtype=float)
    if not len(v):
        return None
    p = float(np.percentile(v, q, method="higher"))
    return round(p, 3) if math.isfinite(p) else None


def bench_skills(entries: int = 100, seed: int = 0, params: dict | None = None, workers: int = 2,
                 params_file: str | None = None) -> dict:
    """The figures above for every case in :data:`CASES`; ``params`` (skill → name → value,
    the shipped tables by default) say which tables run; ``workers`` processes share the runs."""
    from multiprocessing import get_context

    from aprebot_sim.world.skill_player import SkillStart

    if entries < 1:
        raise ValueError(f"entries must be >= 1, got {entries}")
    rng = np.random.default_rng([seed, 23])
    nominal = [SkillStart.random(rng) for _ in range(entries)]
    randomised = [SkillStart.random(rng, dynamics=True) for _ in range(entries)]
    standing = [SkillStart(walk_s=w) for w in STANDING_WALK_S]
    items = []
    for label, skill, direction in CASES:
        items += [(label, skill, direction, s, "standing") for s in standing]
        items += [(label, skill, direction, s, "nominal") for s in nominal]
        items += [(label, skill, direction, s, "random") for s in randomised]
    items += [("walk", None, 0.0, s, "random") for s in randomised]
    t0 = time.perf_counter()
    n_jobs = max(1, workers) * 8
    chunks = [items[i::n_jobs] for i in range(n_jobs)]
    jobs = [(params, c) for c in chunks if c]
    if workers > 1:
        with get_context("spawn").Pool(workers) as pool:
            parts = pool.map(_run, jobs)
    else:
        parts = [_run(j) for j in jobs]
    rows = [r for p in parts for r in p]
    cases = {}
    for label, skill, _ in CASES:
        mine = [r for r in rows if r["label"] == label]
        st = [r for r in mine if r["kind"] == "standing"]
        nom = [r for r in mine if r["kind"] == "nominal"]
        ran = [r for r in mine if r["kind"] == "random"]
        tgt = TARGETS[skill]
        t_stand = [r["t_reach_s"] for r in st]
        limit = tgt["t_entry_s"]
        reached = [r["t_reach_s"] is not None and r["t_reach_s"] <= limit + 1e-9 and not r["fallen"] for r in nom]
        settle = [None if r["fallen"] else r["settle_s"] for r in st + nom]
        cases[label] = {
            "skill": skill,
            "t_stand_s": _pct(t_stand, 50),
            "reach_rate": round(float(np.mean(reached)), 3),
            "t_p90_s": _pct([None if r["fallen"] else r["t_reach_s"] for r in nom], 90),
            "t_median_s": _pct([None if r["fallen"] else r["t_reach_s"] for r in nom], 50),
            "falls_standing": int(sum(r["fallen"] for r in st)),
            "falls_nominal": int(sum(r["fallen"] for r in nom)),
            "falls_random": int(sum(r["fallen"] for r in ran)),
            "settle_median_s": _pct(settle, 50),
            "settle_p90_s": _pct(settle, 90),
            "reach_mean": round(float(np.mean([r["reach"] for r in nom])), 4),
            "targets": tgt,
        }
        cases[label]["meets"] = _meets(cases[label], tgt)
    walk_falls = int(sum(r["fallen"] for r in rows if r["label"] == "walk"))
    return {"entries": entries, "seed": seed, "workers": workers, "params": params_file or "shipped",
            "wall_s": round(time.perf_counter() - t0, 1), "walk_falls_random": walk_falls, "cases": cases}


def _meets(c: dict, tgt: dict) -> dict:
    """Which targets a case meets (None: no target set)."""
    def le(v, lim):
        return None if lim is None else (v is not None and v <= lim + 1e-9)

    return {"t_stand": le(c["t_stand_s"], tgt["t_stand_s"]),
            "reach_rate": None if tgt["reach_rate"] is None else c["reach_rate"] >= tgt["reach_rate"] - 1e-9,
            "falls_nominal": c["falls_nominal"] + c["falls_standing"] <= tgt["falls_nominal"],
            "falls_random": c["falls_random"] <= tgt["falls_random"],
            "settle": le(c["settle_p90_s"], tgt["settle_s"])}


def format_bench_skills(res: dict) -> str:
    def f(v, unit=""):
        return "never" if v is None else f"{v:.2f}{unit}"

    n = res["entries"]
    lines = [f"evasive skills at full intensity ({res['params']}), {n} random entries (seed {res['seed']}), "
             f"{res['wall_s']:.0f} s",
             f"{'skill':10s} {'t_stand':>8s} {'(goal)':>7s} {'reached':>8s} {'(goal)':>12s} {'t_p90':>6s} "
             f"{'falls nom':>9s} {'falls rand':>10s} {'back to walking med/p90':>24s} {'(goal)':>7s}"]
    for label, c in res["cases"].items():
        t = c["targets"]
        mark = {True: "", False: " ✗", None: ""}
        goal_reach = f"≥{t['reach_rate']:.0%} ≤{t['t_entry_s']}s" if t["reach_rate"] is not None else f"≤{t['t_entry_s']}s"
        lines.append(
            f"{label:10s} {f(c['t_stand_s'], 's'):>8s} {('≤' + str(t['t_stand_s'])) if t['t_stand_s'] else '-':>7s}"
            f"{mark[c['meets']['t_stand']]:2s}{c['reach_rate']:>6.0%} {goal_reach:>12s}{mark[c['meets']['reach_rate']]:2s}"
            f"{f(c['t_p90_s']):>6s} {c['falls_nominal'] + c['falls_standing']:>6d}/{n + len(STANDING_WALK_S)}"
            f"{mark[c['meets']['falls_nominal']]:2s}{c['falls_random']:>6d}/{n}{mark[c['meets']['falls_random']]:2s}"
            f"   {f(c['settle_median_s'], 's'):>10s}/{f(c['settle_p90_s'], 's'):<8s} {'≤' + str(t['settle_s']):>5s}"
            f"{mark[c['meets']['settle']]}")
    lines.append(f"reference: the walking policy alone (stopping, no skill) falls in {res['walk_falls_random']}/{n} of the "
                 "random-dynamics entries")
    lines.append("goals: falls ≤ 0 at nominal dynamics, ≤ 2 under random dynamics; ✗ marks a missed goal")
    return "\n".join(lines)


def load_params(path: str) -> dict:
    """A skills parameter file's ``params`` (as ``aprebot/models/skills.json``), each skill's
    defaults where it lacks one, checked against the parameter ranges."""
    from aprebot.robot.skill_tables import _checked_params, default_skill_params

    data = json.loads(Path(path).read_text())
    return _checked_params(data.get("params", data), default_skill_params())
