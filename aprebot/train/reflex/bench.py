"""``aprebot bench train-env`` and ``aprebot bench reflex``.

- train-env: how fast the PPO environment runs (decisions/s, simulated s per wall s) beside the
  bare MuJoCo physics of the same model measured in the same run (one core each).
- reflex: the standard dodge grid under the oracle with no tree in between: balls at 4, 6, 8 m/s
  from the front, left, right and rear aimed at the base at leg (0.15 m), body (0.3 m) and high
  (0.45 m) heights (the ball at the top of its arc there, radius 0.1 m), and sticks (2 m/s) at leg
  and body height from the four sides; the reflex triggered at a time to contact of 0.6 s. Each
  reflex policy (by default ``planned``, ``analytic_sidestep`` and ``learned``; a default not
  registered is skipped with a note) acts through its runtime class (``ReflexEvade``'s call) on
  the environment's noise-free observation; t_clear is the time from the trigger until the
  robot's body, frozen where it is, is out of the obstacle's swept volume.

  **The grid's own ceiling** (docs/design.md §7): from each case's trigger state (the same fork every
  policy starts from), every motion of the dodgeability oracle's reference set
  (``feasibility.primitives``, :mod:`aprebot_sim.oracle.primitives`) is rolled out open loop; the case is
  dodgeable when some motion is neither hit nor falls (the motions are tried in the set's order
  and the first that clears is named). A policy's ``of_ceiling`` is its dodge rate over the
  dodgeable cases; ``beyond_ceiling`` counts the cases it dodged that no reference motion did (a
  policy is not limited to the set: the sidestep, live skill tables, other start times).
"""

from __future__ import annotations

import math
import sys
import time
from typing import Sequence

import numpy as np

from aprebot.decision.reflex import REFLEX_POLICIES
from aprebot.decision.reflex.base import ReflexObservation
from aprebot.decision.reflex.features import N_ACTIONS
from aprebot.train.reflex.env import ReflexEnv, bare_physics_rtf, sample_engagement
from aprebot.train.settings import ReflexEnvSettings

__all__ = ["bench_train_env", "bench_reflex", "dodge_grid", "case_id", "case_ceiling", "dodge_ceiling", "of_ceiling",
           "format_bench_reflex", "format_bench_train_env", "DEFAULT_POLICIES"]

DIRECTIONS = {"front": 0.0, "left": math.pi / 2, "right": -math.pi / 2, "rear": math.pi}
BALL_SPEEDS = (4.0, 6.0, 8.0)
BALL_HEIGHTS = {"leg": 0.15, "body": 0.3, "high": 0.45}
STICK_HEIGHTS = {"leg": 0.15, "body": 0.3}
TRIGGER_TTC_S = 0.6
#: Policies ``bench_reflex`` runs when none is named (a name not registered yet is skipped).
DEFAULT_POLICIES = ("planned", "analytic_sidestep", "learned")


def bench_train_env(seconds: float = 10.0, seed: int = 0) -> dict:
    """Env decisions/s and real-time factor (random actions), and the bare physics RTF of the
    same model (mean of a measurement before and after); ratio = env_rtf / physics_rtf."""
    phys0 = bare_physics_rtf(max(seconds / 5, 1.0))
    env = ReflexEnv(ReflexEnvSettings(), seed=seed)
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


def case_id(case: dict) -> str:
    """A grid case's name, e.g. ``ball_6_front_body``."""
    return f"{case['kind']}_{case['speed_m_s']:g}_{case['from']}_{case['height']}"


def _group(case: dict) -> str:
    return f"{case['kind']}_{case['height']}"


def _reset_to_case(env: ReflexEnv, case: dict, seed: int) -> None:
    """Reset ``env`` to the case's trigger state (the fork): deterministic for a given seed."""
    def engagement(rng, base_xy, yaw, cfg):
        return sample_engagement(rng, base_xy, yaw, cfg, kind=case["kind"], speed_m_s=case["speed_m_s"],
                                 from_rad=DIRECTIONS[case["from"]], height_m=case["height_m"], offset_m=0.0,
                                 ttc_s=TRIGGER_TTC_S, radius_m=0.1 if case["kind"] == "ball" else None,
                                 vz_aim_m_s=0.0)

    env.reset(seed, engagement=engagement)


def _run_case(env: ReflexEnv, policy, case: dict, seed: int) -> dict:
    _reset_to_case(env, case, seed)
    policy.reset()
    done, info = False, {}
    while not done:
        robot, target, beta = env._last
        action = policy.act(ReflexObservation(env.t, robot, target, beta, skill_active=False))
        _, _, done, info = env.step_command(action.skill, action.v_body)
    e = info["engagement"]
    return {**case, "dodged": not e["hit"], "fallen": e["fallen"], "t_clear_s": e["t_clear_s"],
            "energy_j": e["energy_j"], "skills": e["skills"]}


def case_ceiling(env: ReflexEnv, case: dict, seed: int, primitives) -> dict:
    """Whether some reference motion (an iterable of :class:`aprebot_sim.oracle.primitives.Primitive`)
    clears ``case`` from its trigger state (seed ``seed``): each is rolled out from a fresh reset
    (:meth:`ReflexEnv.run_primitive`) until one is neither hit nor falls. Returns
    ``{"dodgeable", "cleared_by" (its name or None), "rollouts", "sim_s"}``."""
    rollouts, sim_s = 0, 0.0
    for prim in primitives:
        _reset_to_case(env, case, seed)
        r = env.run_primitive(prim)
        rollouts += 1
        sim_s += r["sim_s"]
        if not (r["hit"] or r["fallen"]):
            return {"dodgeable": True, "cleared_by": prim.name, "rollouts": rollouts, "sim_s": sim_s}
    return {"dodgeable": False, "cleared_by": None, "rollouts": rollouts, "sim_s": sim_s}


def dodge_ceiling(env: ReflexEnv, cases: Sequence[dict], primitive_set, seed: int = 0) -> dict:
    """The grid's own ceiling under ``primitive_set`` (:class:`aprebot_sim.oracle.primitives.PrimitiveSet`):
    case ``k`` forked with seed ``seed + k``, as the policies' rollouts are. ``dodgeable`` is the
    share of dodgeable cases, ``by_case`` that share per kind and height (the keys of a policy's
    ``dodge_rate_by_case``), ``cases`` each case's clearing motion (None: not dodgeable)."""
    t0 = time.perf_counter()
    rows = [case_ceiling(env, c, seed + k, primitive_set.primitives) for k, c in enumerate(cases)]
    by: dict[str, list[bool]] = {}
    for c, r in zip(cases, rows):
        by.setdefault(_group(c), []).append(r["dodgeable"])
    return {
        "primitives": primitive_set.name,
        "sha256": primitive_set.sha256,
        "motions": len(primitive_set),
        "dodgeable": round(float(np.mean([r["dodgeable"] for r in rows])), 4) if rows else None,
        "by_case": {k: round(float(np.mean(v)), 3) for k, v in sorted(by.items())},
        "cases": {case_id(c): r["cleared_by"] for c, r in zip(cases, rows)},
        "rollouts": int(sum(r["rollouts"] for r in rows)),
        "sim_s": round(float(sum(r["sim_s"] for r in rows)), 1),
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def of_ceiling(dodged: Sequence[bool], dodgeable: Sequence[bool]) -> tuple[float | None, int]:
    """(share of the dodgeable cases dodged = |dodged ∩ dodgeable| / |dodgeable|, or None when no
    case is dodgeable; the number of cases dodged that are not dodgeable), case by case."""
    if len(dodged) != len(dodgeable):
        raise ValueError(f"{len(dodged)} policy rows against {len(dodgeable)} ceiling cases")
    n = sum(bool(x) for x in dodgeable)
    both = sum(bool(a) and bool(b) for a, b in zip(dodged, dodgeable))
    beyond = sum(bool(a) and not bool(b) for a, b in zip(dodged, dodgeable))
    return (round(both / n, 4) if n else None), beyond


def _policy_names(policies: Sequence[str] | None) -> tuple[list[str], list[str]]:
    """(the policies to run, the defaults skipped because they are not registered); an unknown
    name asked for explicitly is a ValueError."""
    if policies is not None:
        for name in policies:
            if name not in REFLEX_POLICIES:
                raise ValueError(f"unknown reflex policy {name!r} (known: {', '.join(sorted(REFLEX_POLICIES))})")
        return list(policies), []
    run = [n for n in DEFAULT_POLICIES if n in REFLEX_POLICIES]
    skipped = [n for n in DEFAULT_POLICIES if n not in REFLEX_POLICIES]
    for name in skipped:
        print(f"bench reflex: default policy {name!r} is not registered (REFLEX_POLICIES): skipped", file=sys.stderr)
    return run, skipped


def bench_reflex(config, policies: Sequence[str] | None = None, seed: int = 0, ceiling: bool = True) -> dict:
    """The dodge grid for each policy and, with ``ceiling``, the grid's own ceiling under the
    config's reference set (see the module's doc). ``policies`` None: :data:`DEFAULT_POLICIES`."""
    t_start = time.perf_counter()
    names, skipped = _policy_names(policies)
    env_cfg = ReflexEnvSettings.from_config(config, randomise=False)
    env = ReflexEnv(env_cfg, seed=seed, track_clear=True)
    cases = dodge_grid()
    out = {"policies": {}, "cases": len(cases), "trigger_ttc_s": TRIGGER_TTC_S}
    if skipped:
        out["skipped"] = skipped
    dodgeable = None
    if ceiling:
        from aprebot_sim.oracle.primitives import load_primitive_set

        out["ceiling"] = dodge_ceiling(env, cases, load_primitive_set(config.get("feasibility.primitives")), seed)
        dodgeable = [out["ceiling"]["cases"][case_id(c)] is not None for c in cases]
    for name in names:
        policy = REFLEX_POLICIES[name](config)
        rows = [_run_case(env, policy, c, seed + k) for k, c in enumerate(cases)]
        clears = [r["t_clear_s"] for r in rows if r["t_clear_s"] is not None]
        by = {}
        for r in rows:
            by.setdefault(_group(r), []).append(r["dodged"])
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
        if dodgeable is not None:
            share, beyond = of_ceiling([r["dodged"] for r in rows], dodgeable)
            out["policies"][name]["of_ceiling"] = share
            out["policies"][name]["beyond_ceiling"] = beyond
    out["wall_s"] = round(time.perf_counter() - t_start, 1)
    return out


def format_bench_reflex(r: dict) -> str:
    lines = [f"dodge grid: {r['cases']} cases (balls 4/6/8 m/s x front/left/right/rear x leg/body/high, sticks "
             f"x leg/body), reflex triggered at TTC {r['trigger_ttc_s']} s, oracle observation, no tree"]
    c = r.get("ceiling")
    if c is not None:
        n = sum(v is not None for v in c["cases"].values())
        lines.append(f"ceiling: {c['dodgeable']:.3f} dodgeable ({n}/{len(c['cases'])}) by some motion of reference set "
                     f"{c['primitives']} ({c['motions']} motions, sha256 {c['sha256'][:12]}); {c['rollouts']} rollouts "
                     f"in {c['wall_s']} s")
        lines.append("    by case: " + ", ".join(f"{k} {v:.2f}" for k, v in c["by_case"].items()))
    lines.append(f"{'policy':20s} {'dodge':>6s} {'of ceil':>7s} {'t_clear med':>11s} {'p90':>6s} {'never':>5s} "
                 f"{'falls':>5s} {'energy J':>8s}")
    for name, p in r["policies"].items():
        t = p["t_clear_s"]
        oc = p.get("of_ceiling")
        oc_text = "-" if oc is None else f"{oc:.3f}"
        lines.append(f"{name:20s} {p['dodge_rate']:6.3f} {oc_text:>7s} {str(t['median']):>11s} {str(t['p90']):>6s} "
                     f"{t['never']:5d} {p['falls']:5d} {p['energy_j']['mean']:8.1f}")
        lines.append("    by case: " + ", ".join(f"{k} {v:.2f}" for k, v in p["dodge_rate_by_case"].items()))
        if p.get("beyond_ceiling"):
            lines.append(f"    dodged {p['beyond_ceiling']} case(s) no reference motion clears")
        lines.append(f"    skills: {p['skills'] or 'none'}")
    if r.get("skipped"):
        lines.append(f"skipped (not registered): {', '.join(r['skipped'])}")
    lines.append(f"wall time {r['wall_s']} s")
    return "\n".join(lines)
