"""Confidence intervals for a campaign's figures (``aprebot paper``), in numpy only.

- :func:`wilson_interval`: the 95 % Wilson score interval of a success rate (ASR); unlike the
  normal approximation it stays inside [0, 1] and is sensible at 0/n and n/n.
- :func:`bootstrap_mean_ci`: a percentile bootstrap interval of a mean (d_min, TNL, E over the
  successful trials), with a FIXED seed: the same values give the same interval on every run,
  so a rerun of a finished table prints the same numbers.
- :func:`describe`: mean, population std (ddof = 0, as :func:`aprebot.eval.missions.metrics.summarize`)
  and the bootstrap interval of a list of values.
- :func:`campaign_stats`: everything the paper's tables report for one campaign's result rows
  (crashed trials, rows with an ``error``, are set apart and counted, never scored).
"""

from __future__ import annotations

import math

import numpy as np

from aprebot.eval.missions.metrics import DIRECTIONS

__all__ = ["Z95", "BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "SCORED_KEYS", "wilson_interval", "bootstrap_mean_ci",
           "describe", "campaign_stats"]

#: The standard normal quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054
#: Bootstrap resamples of a mean, and the fixed seed of their generator.
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20250
#: The per-trial figures averaged over successful trials (the paper's d_min m, TNL, E J), and the
#: real-size body clearance m beside them.
SCORED_KEYS = ("d_min_m", "tnl", "energy_j", "clearance_m")


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float] | None:
    """The Wilson score interval ``(lo, hi)`` of the rate ``successes/trials`` (fractions in
    [0, 1]); None for no trials. ``z`` is the normal quantile (default: 95 %, two-sided)."""
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"wilson_interval: need 0 <= successes <= trials, found {successes}/{trials}")
    if trials == 0:
        return None
    n = float(trials)
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2.0 * n)) / (1.0 + z2 / n)
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / (1.0 + z2 / n)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends, where rounding would
    hi = 1.0 if successes == trials else min(1.0, centre + half)  # put the rate itself outside
    return lo, hi


def bootstrap_mean_ci(values, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED,
                      level: float = 0.95) -> tuple[float, float] | None:
    """The percentile bootstrap interval ``(lo, hi)`` of the mean of ``values``: ``resamples``
    resamples with replacement drawn by ``numpy.random.default_rng(seed)``; None for no values
    (one value: that value twice)."""
    v = np.asarray(list(values), dtype=float)
    if v.size == 0:
        return None
    if not np.all(np.isfinite(v)):
        raise ValueError("bootstrap_mean_ci: values must be finite")
    if resamples < 1 or not 0.0 < level < 1.0:
        raise ValueError(f"bootstrap_mean_ci: need resamples >= 1 and 0 < level < 1, found {resamples}, {level}")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(resamples, v.size))].mean(axis=1)
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(means, [tail, 100.0 - tail])
    return float(lo), float(hi)


def describe(values, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> dict:
    """``{"mean", "std", "ci", "n"}`` of ``values`` (std: population, ddof = 0; ci: the
    bootstrap interval of the mean as a list); mean, std and ci are None for no values."""
    v = np.asarray(list(values), dtype=float)
    if v.size == 0:
        return {"mean": None, "std": None, "ci": None, "n": 0}
    ci = bootstrap_mean_ci(v, resamples, seed)
    return {"mean": float(np.mean(v)), "std": float(np.std(v)), "ci": list(ci), "n": int(v.size)}


def _rate(successes: int, trials: int) -> dict:
    ci = wilson_interval(successes, trials)
    return {"asr": successes / trials if trials else None, "ci": None if ci is None else list(ci),
            "successes": successes, "trials": trials}


def campaign_stats(rows, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> dict:
    """The paper's figures of one campaign from its result rows (dicts of
    :func:`aprebot.eval.missions.metrics.compute_metrics` keys, one per trial; a row with an ``error``
    key is a crash, counted in ``errors`` and left out of everything else).

    Returns ``{"trials", "successes", "asr", "asr_ci", "collisions", "falls", "errors",
    "d_min_m", "tnl", "energy_j", "clearance_m", "late_triggers", "asr_by_direction"}``:
    ``asr`` the success rate of the scored trials with its Wilson interval ``asr_ci``; each of
    :data:`SCORED_KEYS` :func:`describe` over the SUCCESSFUL trials whose value is not None;
    ``late_triggers`` how many of those TNLs came at or after the closest approach;
    ``asr_by_direction`` ``{direction: {"asr", "ci", "successes", "trials"}}`` in the order
    front, left, right, rear, then any other label alphabetically.
    """
    rows = list(rows)
    scored = [r for r in rows if "error" not in r]
    ok = [r for r in scored if r.get("success")]
    out = {"trials": len(scored), "successes": len(ok)}
    rate = _rate(len(ok), len(scored))
    out["asr"], out["asr_ci"] = rate["asr"], rate["ci"]
    out["collisions"] = sum(bool(r.get("collision")) for r in scored)
    out["falls"] = sum(bool(r.get("fell")) for r in scored)
    out["errors"] = len(rows) - len(scored)
    for key in SCORED_KEYS:
        out[key] = describe([float(r[key]) for r in ok if r.get(key) is not None], resamples, seed)
    out["late_triggers"] = sum(1 for r in ok if r.get("tnl") is not None and r.get("late_trigger"))
    present = {str(r.get("direction")) for r in scored}
    order = [d for d in DIRECTIONS if d in present] + sorted(present - set(DIRECTIONS))
    out["asr_by_direction"] = {}
    for d in order:
        mine = [r for r in scored if str(r.get("direction")) == d]
        out["asr_by_direction"][d] = _rate(sum(bool(r.get("success")) for r in mine), len(mine))
    return out
