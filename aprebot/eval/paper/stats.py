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
- :func:`mcnemar_exact` and :func:`paired_comparison`: two rows on the same trials (trial i =
  seed + i in both), McNemar's exact test on the trials only one of them won.
- :func:`won_of_dodgeable`: of the trials the dodgeability oracle found dodgeable, how many a
  row won.
"""

from __future__ import annotations

import math

import numpy as np

from aprebot.eval.missions.metrics import DIRECTIONS

__all__ = ["Z95", "BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "SCORED_KEYS", "ALPHA", "CLASS_NAMES", "wilson_interval",
           "bootstrap_mean_ci", "describe", "campaign_stats", "mcnemar_exact", "paired_comparison", "paired_verdict",
           "dodgeable_trials", "won_of_dodgeable", "stops"]

#: The standard normal quantile of a two-sided 95 % interval.
Z95 = 1.959963984540054
#: Bootstrap resamples of a mean, and the fixed seed of their generator.
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20250
#: The per-trial figures averaged over successful trials (the paper's d_min m, TNL, E J), and the
#: real-size body clearance m beside them.
SCORED_KEYS = ("d_min_m", "tnl", "energy_j", "clearance_m")
#: The significance level of the paired tests (two-sided).
ALPHA = 0.05
#: A trial's obstacle class, from the kind of its scenario's primary obstacle, in print order.
CLASS_NAMES = {"human": "people", "ball": "balls", "stick": "sticks"}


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


def _class_of(row: dict, kinds: dict[str, str]) -> str:
    """The obstacle class of a trial row: its scenario's primary kind (``kinds``: scenario name ->
    kind) named by :data:`CLASS_NAMES`; ``other`` for a scenario the catalog does not know."""
    kind = kinds.get(str(row.get("scenario")))
    return "other" if kind is None else CLASS_NAMES.get(kind, kind)


def campaign_stats(rows, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED,
                   kinds: dict[str, str] | None = None) -> dict:
    """The paper's figures of one campaign from its result rows (dicts of
    :func:`aprebot.eval.missions.metrics.compute_metrics` keys, one per trial; a row with an ``error``
    key is a crash, counted in ``errors`` and left out of everything else).

    Returns ``{"trials", "successes", "asr", "asr_ci", "collisions", "falls", "errors",
    "d_min_m", "tnl", "energy_j", "clearance_m", "late_triggers", "asr_by_direction"}``:
    ``asr`` the success rate of the scored trials with its Wilson interval ``asr_ci``; each of
    :data:`SCORED_KEYS` :func:`describe` over the SUCCESSFUL trials whose value is not None;
    ``late_triggers`` how many of those TNLs came at or after the closest approach;
    ``asr_by_direction`` ``{direction: {"asr", "ci", "successes", "trials"}}`` in the order
    front, left, right, rear, then any other label alphabetically; ``asr_by_class`` the same per
    obstacle class (people, balls, sticks, then any other: ``kinds`` maps each scenario name to
    its primary obstacle's kind; None: no per-class figures); ``stops`` :func:`stops`.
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
    out["asr_by_class"] = {}
    if kinds is not None:
        present = {_class_of(r, kinds) for r in scored}
        names = list(CLASS_NAMES.values())
        for c in [c for c in names if c in present] + sorted(present - set(names)):
            mine = [r for r in scored if _class_of(r, kinds) == c]
            out["asr_by_class"][c] = _rate(sum(bool(r.get("success")) for r in mine), len(mine))
    out["stops"] = stops(scored)
    return out


def stops(rows) -> dict:
    """Of the contact-free trials (no ``collision``, no ``fell``; crashed rows left out), how many
    ended ``recovered`` (settled: :func:`aprebot.eval.missions.metrics.compute_metrics`):
    ``{"contact_free", "recovered", "share"}`` (share None over no trial)."""
    free = [r for r in rows if "error" not in r and not r.get("collision") and not r.get("fell")]
    k = sum(bool(r.get("recovered")) for r in free)
    return {"contact_free": len(free), "recovered": k, "share": k / len(free) if free else None}


# --------------------------------------------------------------------------- paired trials


def mcnemar_exact(b: int, c: int) -> float:
    """McNemar's exact test, two-sided: the p-value of ``b`` trials won by the first row only and
    ``c`` by the second only, under the null that each discordant trial is a fair coin
    (``2 * P(X <= min(b, c))``, X ~ Binomial(b + c, 1/2), capped at 1; no discordant trial: 1)."""
    if isinstance(b, bool) or isinstance(c, bool) or int(b) != b or int(c) != c or b < 0 or c < 0:
        raise ValueError(f"mcnemar_exact: need counts >= 0, found b={b!r}, c={c!r}")
    b, c = int(b), int(c)
    n = b + c
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(b, c) + 1))
    return min(1.0, 2.0 * tail / 2.0 ** n)


def paired_verdict(net: int, p_value: float | None, alpha: float = ALPHA) -> str:
    """``better, p < 0.05``, ``worse, p < 0.05`` (the first row against the second) or ``not
    separated``; ``not run`` without pairs (p None)."""
    if p_value is None:
        return "not run"
    if p_value < alpha and net != 0:
        return f"{'better' if net > 0 else 'worse'}, p < {alpha:g}"
    return "not separated"


def _by_index(rows) -> dict[int, dict]:
    return {int(r["index"]): r for r in rows if "index" in r}


def paired_comparison(first_rows, second_rows, alpha: float = ALPHA) -> dict:
    """Two campaigns on the same trials, paired by trial ``index`` (trial i = seed + i in both):
    only the indices scored in both (no ``error``) are pairs; the others are ``unpaired``.

    Returns ``{"pairs", "both_won", "both_lost", "only_first", "only_second", "net" (only_first -
    only_second: the first's gain in trials), "p_value" (:func:`mcnemar_exact`; None without
    pairs), "verdict" (:func:`paired_verdict`), "unpaired"}``."""
    a, b = _by_index(first_rows), _by_index(second_rows)
    both = sorted(i for i in set(a) & set(b) if "error" not in a[i] and "error" not in b[i])
    wa = {i: bool(a[i].get("success")) for i in both}
    wb = {i: bool(b[i].get("success")) for i in both}
    only_a = sum(1 for i in both if wa[i] and not wb[i])
    only_b = sum(1 for i in both if wb[i] and not wa[i])
    p = mcnemar_exact(only_a, only_b) if both else None
    return {"pairs": len(both), "both_won": sum(1 for i in both if wa[i] and wb[i]),
            "both_lost": sum(1 for i in both if not wa[i] and not wb[i]), "only_first": only_a,
            "only_second": only_b, "net": only_a - only_b, "p_value": p,
            "verdict": paired_verdict(only_a - only_b, p, alpha), "unpaired": len(set(a) | set(b)) - len(both)}


# --------------------------------------------------------------------------- the oracle's ceiling


def dodgeable_trials(rows, delay_s: float) -> set[int]:
    """The indices of ``rows`` (a campaign run with the dodgeability oracle) whose oracle entry is
    applicable and dodgeable at ``delay_s`` (s after the threat's onset)."""
    key = f"{float(delay_s):g}"  # the rows key their delays so (aprebot.eval.missions.metrics)
    out = set()
    for r in rows:
        f = r.get("feasibility")
        if "error" in r or not isinstance(f, dict) or not f.get("applicable"):
            continue
        if ((f.get("delays") or {}).get(key) or {}).get("dodgeable"):
            out.add(int(r["index"]))
    return out


def won_of_dodgeable(rows, dodgeable: set[int] | None) -> dict:
    """Of the ``dodgeable`` trial indices (None: the oracle did not run), how many ``rows``
    scored and won: ``{"won", "dodgeable" (those of them this row scored), "share"}``, all None
    when the oracle did not run."""
    if dodgeable is None:
        return {"won": None, "dodgeable": None, "share": None}
    mine = {i: r for i, r in _by_index(rows).items() if i in dodgeable and "error" not in r}
    won = sum(bool(r.get("success")) for r in mine.values())
    return {"won": won, "dodgeable": len(mine), "share": won / len(mine) if mine else None}
