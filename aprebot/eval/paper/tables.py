"""``aprebot paper``: the paper's Table I (methods) and Table II (ablations) in the simulator,
the paired comparisons, a sensor-fault table and a dynamics section, each campaign resumable
(:func:`aprebot.eval.missions.campaign.run_campaign`). What runs is :mod:`aprebot.eval.paper.rows`.

Every row is one campaign in ``OUT/<row>/`` (trial i uses seed + i, so a row is deterministic
per seed and every two rows are paired trial by trial); a row already complete is read, not
rerun, and an interrupted one resumes. A row whose campaign cannot start (an unknown method, a
missing model, another campaign in its folder) is reported as "not run: <reason>" and the others
go on. Table II's ``full`` row IS the ``aprebot`` campaign (same folder), which alone runs the
dodgeability oracle (delay :data:`~aprebot.eval.paper.rows.FEASIBILITY_DELAY_S`): every row's
"won / dodgeable" counts the trials the oracle found dodgeable in the full system's own runs.
With ``--only``, the rows not named are read from ``OUT`` where a matching campaign is there
(never run), so a partial rerun rewrites whole tables.

The faults and the dynamics: APREBot (defaults) and FAPP on the first N trials of the same suite
and seed, once per fault (perturbation of the simulated robot) alone and once with all of them;
the reference (``none``) is the Table I campaign's trials 0..N-1 (the same folder: nothing runs
twice). Each is compared with its reference trial by trial: the net change in trials won and
McNemar's exact p.

Figures are mean ± population std over successful trials with a bootstrap 95 % interval of the
mean, and ASR with its 95 % Wilson interval (:mod:`aprebot.eval.paper.stats`); the paper's figure is
printed beside each. Real-robot and simulated numbers differ: the ordering and the targets are
reported (``ordering``, ``targets``), never enforced.
"""

from __future__ import annotations

import json
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from aprebot.eval.missions.metrics import json_safe
from aprebot.eval.paper.render import (clock, dynamics_csv, dynamics_markdown, faults_csv, faults_markdown,
                                       paired_csv, paired_markdown, pct, table_csv, table_markdown, wall_line,
                                       wall_markdown)
from aprebot.eval.paper.rows import (DYNAMICS, DYNAMICS_GOAL_FALLS, DYNAMICS_GOAL_TRIALS, DYNAMICS_METHODS,
                                     DYNAMICS_NONE, DYNAMICS_PSEUDO_ROW, FAULT_GOAL_TRIALS, FAULT_METHODS, FAULTS,
                                     FAULTS_PSEUDO_ROW, FEASIBILITY_DELAY_S, METHOD_ORDER, OMNI_STOPS_GOAL, PAIRED,
                                     ROW, ROWS, TABLE1, TABLE2, WALL_TARGET_S, PaperFigures, PaperRow, row_names, slug)
from aprebot.eval.paper.stats import (BOOTSTRAP_RESAMPLES, campaign_stats, dodgeable_trials, paired_comparison,
                                      won_of_dodgeable)

__all__ = ["PaperFigures", "PaperRow", "ROWS", "ROW", "TABLE1", "TABLE2", "PAIRED", "FAULTS", "FAULT_METHODS",
           "FAULT_GOAL_TRIALS", "DYNAMICS", "DYNAMICS_METHODS", "PaperOptions", "row_names", "run_paper",
           "ordering_check", "paired_block", "dynamics_goal", "primary_kinds", "table_markdown", "table_csv",
           "faults_markdown", "faults_csv", "dynamics_markdown", "dynamics_csv", "json_view"]


@dataclass
class PaperOptions:
    """How to run the tables: ``out`` the folder, ``only`` the row names to run (empty: every row,
    the faults and the dynamics), ``fault_trials`` and ``dynamics_trials`` the trials of each
    fault and dynamics campaign, ``config_files`` and ``sets`` the user's overlays (every row's own
    overlays come after them)."""

    suite: str = "paper"
    trials: int = 100
    seed: int = 1000
    workers: int = 1
    out: Path = Path("runs/paper")
    ray: str | None = None
    only: tuple[str, ...] = ()
    fault_trials: int = 36
    dynamics_trials: int = 36
    config_files: tuple[str, ...] = ()
    sets: tuple[str, ...] = ()
    resamples: int = BOOTSTRAP_RESAMPLES
    stream: object = None


@dataclass
class _Outcome:
    """One campaign's result: ``status`` ok | not run | skipped (not selected, nothing to read)."""

    status: str
    folder: str
    reason: str = ""
    results: list = field(default_factory=list)
    trials_wanted: int = 0
    wall_s: float = 0.0
    ran_now: int = 0
    read_only: bool = False
    run_wall_s: float = 0.0  # seconds spent running this campaign's trials, over every invocation


#: In each campaign folder: the wall time spent running its trials, summed over invocations.
WALL_FILE = "wall.json"


def _run_wall(folder: Path, add_s: float = 0.0, trials: int = 0) -> float:
    """The campaign's summed trial-running wall time (s), ``add_s`` added and saved first when > 0."""
    path = folder / WALL_FILE
    try:
        old = json.loads(path.read_text())
        total, runs = float(old["wall_s"]), int(old["trials_run"])
    except (OSError, ValueError, KeyError, TypeError):
        total, runs = 0.0, 0
    if add_s > 0.0 and folder.is_dir():
        total, runs = total + add_s, runs + trials
        path.write_text(json.dumps({"wall_s": round(total, 3), "trials_run": runs}) + "\n")
    return total


def _one_line(exc: BaseException) -> str:
    text = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    return f"{type(exc).__name__}: {text}"


def _row_setup(row: PaperRow, opts: PaperOptions):
    """(config, config files, tree path) of a row: the user's overlays, then the row's."""
    from aprebot.config import load_config
    from aprebot.paths import config_dir, trees_dir

    files = list(opts.config_files) + [str(config_dir() / f) for f in row.config]
    tree = trees_dir() / row.tree
    if not tree.is_file():
        raise FileNotFoundError(f"tree {tree}: no such file")
    return load_config(files, list(opts.sets)), files, str(tree)


def _rows_of(folder: Path, trials: int) -> tuple[list[dict], int]:
    from aprebot.eval.missions.campaign import read_results

    done, _ = read_results(folder / "results.jsonl")
    rows = [done[i] for i in range(trials) if i in done]
    return rows, sum(1 for r in rows if "error" not in r)


def _present(folder: Path) -> int:
    """One past the highest trial index in the folder's results (0: none)."""
    from aprebot.eval.missions.campaign import read_results

    done, _ = read_results(folder / "results.jsonl")
    return max(done) + 1 if done else 0


def _campaign(row: PaperRow, opts: PaperOptions, folder: Path, trials: int, faults: str | None = None,
              dynamics: str | None = None, keep: int | None = None) -> _Outcome:
    """Run (or resume, or just read when complete) one campaign of ``row`` on trials 0..trials-1
    and report its first ``keep`` (default all); the row's own campaign (no faults, no dynamics)
    runs with the row's ``feasibility``. Never raises for a campaign that cannot start: that is
    an outcome 'not run' with the reason."""
    from aprebot.eval.missions.campaign import run_campaign

    t0 = time.monotonic()
    stream = opts.stream or sys.stderr
    keep = trials if keep is None else keep
    own = faults is None and not dynamics
    try:
        cfg, files, tree = _row_setup(row, opts)
        _, before = _rows_of(folder, trials)
        run_campaign(suite=opts.suite, trials=trials, base_seed=opts.seed, workers=opts.workers,
                     perception=row.perception, tree=tree, config=cfg, config_files=files, sets=list(opts.sets),
                     out_dir=str(folder), stream=stream, method=row.method, faults=faults, ray=opts.ray,
                     feasibility=row.feasibility if own else None, **({"dynamics": dynamics} if dynamics else {}))
    except Exception as exc:  # noqa: BLE001 — one row that cannot start must not stop the table
        if os.environ.get("APREBOT_DEBUG"):
            traceback.print_exc(file=stream)
        return _Outcome("not run", str(folder), _one_line(exc), trials_wanted=keep, wall_s=time.monotonic() - t0)
    rows, _ = _rows_of(folder, trials)
    # what was pending (missing or crashed) ran now, but for what is still missing (a worker died)
    wall, ran = time.monotonic() - t0, max(0, (trials - before) - (trials - len(rows)))
    rows = [r for r in rows if r["index"] < keep]
    out = _Outcome("ok", str(folder), results=rows, trials_wanted=keep, wall_s=wall, ran_now=ran,
                   run_wall_s=_run_wall(folder, wall if ran else 0.0, ran))
    crashed = [r for r in rows if "error" in r]
    if crashed and len(crashed) == len(rows):
        out.status, out.reason = "not run", f"all {len(rows)} trial(s) crashed: {crashed[0]['error']}"
    return out


def _identity(row: PaperRow, opts: PaperOptions) -> dict:
    """The identity :func:`run_campaign` writes for the row's own campaign (its oracle included)."""
    from aprebot.eval.missions.campaign import campaign_identity, oracle_identity
    from aprebot.methods import method_perception

    cfg, _, tree = _row_setup(row, opts)
    extra = {} if row.feasibility is None else {"feasibility": oracle_identity(cfg, row.feasibility)}
    return campaign_identity(suite=opts.suite, base_seed=opts.seed,
                             perception=method_perception(row.method, row.perception), tree=tree, config=cfg,
                             method=row.method, faults=None, **extra)


def _read_only(row: PaperRow, opts: PaperOptions, folder: Path, trials: int | None = None) -> _Outcome:
    """A row not selected by ``--only``: its campaign's results (trials 0..trials-1, default
    ``opts.trials``) when ``folder`` holds the same campaign, else 'skipped'."""
    trials = opts.trials if trials is None else trials
    meta = folder / "campaign.json"
    if not meta.is_file():
        return _Outcome("skipped", str(folder), "not selected (--only)")
    try:
        same = json.loads(meta.read_text()) == _identity(row, opts)
    except Exception as exc:  # noqa: BLE001 — reading an old campaign is a courtesy, never fatal
        return _Outcome("skipped", str(folder), f"not selected (--only); cannot read it: {_one_line(exc)}")
    if not same:
        return _Outcome("skipped", str(folder), f"not selected (--only); {meta} holds a different campaign")
    rows, _ = _rows_of(folder, trials)
    return _Outcome("ok", str(folder), results=rows, trials_wanted=trials, read_only=True,
                    run_wall_s=_run_wall(folder))


def _reference(row: PaperRow, opts: PaperOptions, n: int) -> _Outcome:
    """The first ``n`` trials of the row's Table I campaign: read when all are there, else run
    (over every trial the folder already holds, so the oracle's ``feasibility.jsonl`` keeps them)."""
    folder = Path(opts.out) / row.campaign
    out = _read_only(row, opts, folder, n)
    if out.status == "ok" and len(out.results) == n and not any("error" in r for r in out.results):
        out.read_only = False
        return out
    return _campaign(row, opts, folder, max(n, _present(folder)), keep=n)


def _entry(row: PaperRow, out: _Outcome, resamples: int, kinds: dict[str, str] | None = None,
           dodgeable: set[int] | None = None) -> dict:
    """The JSON entry of a row: its figures (:func:`campaign_stats`, per class with ``kinds``),
    won / dodgeable (of ``dodgeable``, None: the oracle did not run), status and flags, and the
    paper's figures."""
    stats = campaign_stats(out.results, resamples=resamples, kinds=kinds)
    not_run = max(0, out.trials_wanted - len(out.results))
    flags = []
    if out.status == "ok":
        if stats["errors"]:
            flags.append(f"{stats['errors']} trial(s) crashed")
        if not_run:
            flags.append(f"{not_run} trial(s) not run")
    entry = {"label": row.label, "status": out.status, **({"reason": out.reason} if out.reason else {}),
             "paper_row": row.paper_row, "extra": row.extra, **stats, "not_run": not_run, "flags": flags,
             "won_dodgeable": won_of_dodgeable(out.results, dodgeable if out.status == "ok" else None),
             "paper": None if row.paper is None else row.paper.to_json(), "folder": out.folder,
             "wall_s": round(out.wall_s, 3), "run_wall_s": round(out.run_wall_s, 3), "trials_run_now": out.ran_now}
    if out.read_only:
        entry["read_only"] = True
    return json_safe(entry)


def _values(out: _Outcome, key: str) -> list[float]:
    """``key`` of the successful, scored trials (what the figures plot)."""
    return [float(r[key]) for r in out.results if "error" not in r and r.get("success") and r.get(key) is not None]


def _progress(stream, k: int, n: int, name: str, out: _Outcome, t_start: float) -> None:
    """One line per campaign: its name, trials done (crashed, run now or read), times and the
    rate of the trials run now (per minute of the campaign's wall time)."""
    rate = ""
    if out.status == "ok":
        done = sum(1 for r in out.results if "error" not in r)
        crashed = len(out.results) - done
        what = f"{done}/{out.trials_wanted} trials done" + (f", {crashed} crashed" if crashed else "")
        what += f" ({out.ran_now} run now)" if out.ran_now else " (read, nothing to run)"
        if out.ran_now:
            from aprebot.eval.missions.campaign import trials_per_min

            rate = f", {trials_per_min(out.ran_now, out.wall_s)}"
    else:
        what = f"{out.status}: {out.reason}"
    print(f"[{k}/{n}] {name}: {what}; {out.wall_s:.1f} s{rate}, elapsed {clock(time.monotonic() - t_start)}",
          file=stream, flush=True)


def primary_kinds(suite: str) -> dict[str, str]:
    """Scenario name -> the kind of its primary obstacle (human, ball, stick), from the scenario
    catalog (:mod:`aprebot_sim.scenarios.catalog`: the first obstacle of a scenario is its primary)."""
    from aprebot.eval.missions.trial import scenario_catalog

    return {s.name: s.entries[0].kind for s in scenario_catalog().load_suite(suite).scenarios if s.entries}


# --------------------------------------------------------------------------- ordering, paired tests


def _asr(entry: dict | None) -> float | None:
    if not entry or entry.get("status") != "ok":
        return None
    return entry.get("asr")


def _chain(asr: dict, chain) -> dict:
    """Whether ``asr`` (row name: ASR or None) strictly decreases along ``chain``, pair by pair."""
    pairs = []
    for hi, lo in zip(chain, chain[1:]):
        a, b = asr.get(hi), asr.get(lo)
        pairs.append({"higher": hi, "lower": lo, "holds": None if a is None or b is None else bool(a > b)})
    verdicts = [p["holds"] for p in pairs]
    holds = False if False in verdicts else (None if None in verdicts else True)
    return {"holds": holds, "chain": list(chain), "asr": {n: asr.get(n) for n in chain}, "pairs": pairs}


def _all(verdicts) -> bool | None:
    verdicts = list(verdicts)
    return False if False in verdicts else (None if None in verdicts or not verdicts else True)


def ordering_check(table1: dict, table2: dict) -> dict:
    """Whether ASR orders APREBot > Omni > FAPP > Raycast (``methods``: this project's APREBot;
    ``methods_paper_config``: the paper's design) and whether every ablation's ASR is below the
    full system's (``ablations``); ``holds`` None where a row needed has no figure. Reported,
    never enforced; ``line`` says it in words."""
    asr1 = {n: _asr(e) for n, e in table1.items()}
    methods = _chain(asr1, METHOD_ORDER)
    paper_cfg = _chain(asr1, ("aprebot_paper",) + METHOD_ORDER[1:])
    full = _asr(table2.get("full"))
    below = {}
    for name in TABLE2:
        if name != "full":
            a = _asr(table2.get(name))
            below[name] = None if a is None or full is None else bool(a < full)
    ablations = {"holds": _all(below.values()), "full": full, "below_full": below,
                 "asr": {n: _asr(table2.get(n)) for n in below}}
    result = {"methods": methods, "methods_paper_config": paper_cfg, "ablations": ablations}
    result["line"] = _ordering_line(result)
    return result


def _verdict(holds) -> str:
    return {True: "holds", False: "does NOT hold", None: "not checked"}[holds]


def _ordering_line(res: dict) -> str:
    def chain_text(c: dict) -> str:
        missing = [n for n in c["chain"] if c["asr"][n] is None]
        return ", ".join(f"{n} {pct(c['asr'][n])}" for n in c["chain"]) + (
            f"; no figure for {', '.join(missing)}" if missing else "")

    m, p, a = res["methods"], res["methods_paper_config"], res["ablations"]
    abl = ", ".join(f"{n} {pct(a['asr'][n])}" for n in a["below_full"])
    return (f"ordering on ASR: APREBot > Omni > FAPP > Raycast {_verdict(m['holds'])} ({chain_text(m)}); "
            f"with the paper's design {_verdict(p['holds'])} ({chain_text(p)}); "
            f"every ablation below full ({pct(a['full'])}): {_verdict(a['holds'])} ({abl})")


def paired_block(entries: dict, results: dict[str, list]) -> dict:
    """The paired comparisons of :data:`PAIRED`, keyed ``"first vs second"``: each
    :func:`paired_comparison` of the two rows' trials (``results``: row name -> its result rows)
    with ``first``, ``second`` and ``status`` (not run, with the reason, where a row has no figures)."""
    keys = ("pairs", "both_won", "both_lost", "only_first", "only_second", "net", "p_value", "unpaired")
    out = {}
    for a, b in PAIRED:
        missing = [n for n in (a, b) if entries[n]["status"] != "ok"]
        head = {"first": a, "second": b}
        if missing:
            out[f"{a} vs {b}"] = {**head, "status": "not run", "reason": f"no figures for {', '.join(missing)}",
                                  **{k: None for k in keys}, "verdict": "not run"}
        else:
            out[f"{a} vs {b}"] = {**head, "status": "ok", **paired_comparison(results[a], results[b])}
    return out


# --------------------------------------------------------------------------- faults and dynamics


def _sub_entry(out: _Outcome, spec: str, ref: _Outcome | None, method: str, resamples: int, keep: tuple) -> dict:
    """A fault or dynamics campaign's entry (``keep`` its fields): ASR, and against ``ref`` (the
    reference on the same trials; None for the reference itself) the paired comparison."""
    e = _entry(ROW[method], out, resamples)
    f = {k: e[k] for k in keep if k in e}
    f["spec"] = spec
    if ref is not None:
        both = f["status"] == "ok" and ref.status == "ok"
        f["paired"] = paired_comparison(out.results, ref.results) if both else None
    return f


_FAULT_KEYS = ("status", "reason", "asr", "asr_ci", "trials", "successes", "errors", "not_run", "flags", "folder",
               "wall_s", "run_wall_s", "trials_run_now", "asr_by_direction", "falls")


def _fault_entry(out: _Outcome, spec: str, ref: _Outcome, method: str, resamples: int) -> dict:
    """A fault campaign's entry (``spec`` '' for the reference): ASR, and for a fault its change in
    points and net trials from the reference on the same trials (McNemar's p), and whether that
    breaks APREBot's goal (``over_goal``)."""
    f = _sub_entry(out, spec, ref if spec else None, method, resamples, _FAULT_KEYS)
    if spec:
        scored = [r for r in ref.results if "error" not in r]
        ref_asr = sum(bool(r.get("success")) for r in scored) / len(scored) if ref.status == "ok" and scored else None
        f["drop_pts"] = (None if ref_asr is None or f["asr"] is None or f["status"] != "ok"
                         else 100.0 * (ref_asr - f["asr"]))
        pair = f["paired"]
        f["net_trials"] = None if pair is None else pair["net"]
        f["p_value"] = None if pair is None else pair["p_value"]
        f["over_goal"] = None if pair is None else bool(method == "aprebot" and pair["net"] < -FAULT_GOAL_TRIALS)
    return f


def _run_faults(opts: PaperOptions, tick) -> tuple[dict, list[tuple[str, _Outcome]]]:
    """The fault table (each method's reference, then one campaign per fault) and every campaign's
    (name, outcome); ``tick(name, outcome)`` reports each."""
    n = opts.fault_trials
    block: dict = {"trials": n, "goal_trials": FAULT_GOAL_TRIALS, "methods": {}}
    ran: list[tuple[str, _Outcome]] = []
    for m in FAULT_METHODS:
        ref = _reference(ROW[m], opts, n)  # Table I's campaign, trials 0..n-1
        tick(f"faults/{m}-reference", ref)
        ran.append((f"faults/{m}-reference", ref))
        mine = {"reference": _fault_entry(ref, "", ref, m, opts.resamples), "faults": {}}
        for name, spec in FAULTS:
            out = _campaign(ROW[m], opts, Path(opts.out) / "faults" / f"{m}-{name}", n, faults=spec)
            tick(f"faults/{m}-{name}", out)
            ran.append((f"faults/{m}-{name}", out))
            mine["faults"][name] = _fault_entry(out, spec, ref, m, opts.resamples)
        block["methods"][m] = mine
    ours = block["methods"].get("aprebot", {}).get("faults", {})
    block["goal_met"] = _all(None if f["over_goal"] is None else not f["over_goal"] for f in ours.values())
    block["over_goal"] = [name for name, f in ours.items() if f.get("over_goal")]
    return block, ran


_DYNAMICS_KEYS = ("status", "reason", "asr", "asr_ci", "falls", "trials", "successes", "errors", "not_run", "flags",
                  "folder", "wall_s", "run_wall_s", "trials_run_now")


def _dynamics_entry(out: _Outcome, spec: str, ref: _Outcome | None, method: str, resamples: int) -> dict:
    d = _sub_entry(out, spec, ref, method, resamples, _DYNAMICS_KEYS)
    if ref is not None:
        pair = d["paired"]
        d["net_vs_none"] = None if pair is None else pair["net"]
        d["p_vs_none"] = None if pair is None else pair["p_value"]
    return d


def _run_dynamics(opts: PaperOptions, tick) -> tuple[dict, list[tuple[str, _Outcome]]]:
    """The dynamics section ``{"none": {method: entry}, <perturbation key>: {method: entry}}`` (the
    reference, then one campaign per perturbation and method in ``OUT/dynamics/<method>-<slug>/``)
    and every campaign's (name, outcome); ``tick(name, outcome)`` reports each."""
    n = opts.dynamics_trials
    block: dict = {DYNAMICS_NONE: {}, **{key: {} for key, _ in DYNAMICS}}
    ran: list[tuple[str, _Outcome]] = []
    for m in DYNAMICS_METHODS:
        ref = _reference(ROW[m], opts, n)
        tick(f"dynamics/{m}-{DYNAMICS_NONE}", ref)
        ran.append((f"dynamics/{m}-{DYNAMICS_NONE}", ref))
        block[DYNAMICS_NONE][m] = _dynamics_entry(ref, "", None, m, opts.resamples)
        for key, spec in DYNAMICS:
            out = _campaign(ROW[m], opts, Path(opts.out) / "dynamics" / f"{m}-{slug(key)}", n, dynamics=spec)
            tick(f"dynamics/{m}-{slug(key)}", out)
            ran.append((f"dynamics/{m}-{slug(key)}", out))
            block[key][m] = _dynamics_entry(out, spec, ref, m, opts.resamples)
    return block, ran


def dynamics_goal(dynamics: dict, trials: int, method: str = "aprebot") -> dict:
    """APREBot's target under each perturbation: at most :data:`DYNAMICS_GOAL_TRIALS` trials lost
    net against ``none`` and at most :data:`DYNAMICS_GOAL_FALLS` falls. ``{"trials", "max_net_loss",
    "max_falls", "per": {key: {"net", "falls", "met", "verdict"}}, "met", "failing"}`` (``met`` None
    where a campaign did not run)."""
    per = {}
    for key, block in dynamics.items():
        if key == DYNAMICS_NONE:
            continue
        d = block.get(method) or {}
        net = d.get("net_vs_none") if d.get("status") == "ok" else None
        falls = d.get("falls") if d.get("status") == "ok" else None
        met = None if net is None else bool(net >= -DYNAMICS_GOAL_TRIALS and falls <= DYNAMICS_GOAL_FALLS)
        verdict = "not checked" if met is None else f"{'met' if met else 'NOT met'} ({net:+d} trials net, {falls} " \
                                                    "fall(s))"
        per[key] = {"net": net, "falls": falls, "met": met, "verdict": verdict}
    return {"trials": trials, "max_net_loss": DYNAMICS_GOAL_TRIALS, "max_falls": DYNAMICS_GOAL_FALLS, "per": per,
            "met": _all(p["met"] for p in per.values()), "failing": [k for k, p in per.items() if p["met"] is False]}


# --------------------------------------------------------------------------- the command


def _selected(opts: PaperOptions) -> tuple[set[str], bool, bool]:
    """(campaign folders to run, whether to run the faults, whether to run the dynamics) from
    ``--only`` (none: everything)."""
    only = set(opts.only)
    rows = [r for r in ROWS if not only or r.name in only]
    return {r.campaign for r in rows}, not only or FAULTS_PSEUDO_ROW in only, not only or DYNAMICS_PSEUDO_ROW in only


def json_view(result: dict) -> dict:
    """What ``--json`` prints: both tables, the paired comparisons, the ordering and the targets,
    and the faults and the dynamics when they ran."""
    out = {k: result[k] for k in ("table1", "table2", "paired", "ordering", "targets")}
    for k in ("faults", "dynamics"):
        if result.get(k) is not None:
            out[k] = result[k]
    return out


def _omni_stops(table1: dict) -> dict:
    s = (table1.get("omni") or {}).get("stops") or {}
    ok = (table1.get("omni") or {}).get("status") == "ok" and s.get("share") is not None
    return {"goal": OMNI_STOPS_GOAL, **s, "met": bool(s["share"] >= OMNI_STOPS_GOAL) if ok else None}


def _wall(opts: PaperOptions, campaigns: list[tuple[str, _Outcome]], t_start: float) -> dict:
    """Wall time per campaign folder (this run; summed over every run of its trials), in all, and
    the target: checked on the sum over the runs when everything was selected and ran."""
    per: dict[str, dict] = {}
    root = Path(opts.out)
    for _, out in campaigns:
        name = Path(out.folder).relative_to(root).as_posix() if Path(out.folder).is_relative_to(root) else out.folder
        w = per.setdefault(name, {"this_run_s": 0.0, "all_runs_s": 0.0})
        w["this_run_s"] = round(w["this_run_s"] + out.wall_s, 3)
        w["all_runs_s"] = round(max(w["all_runs_s"], out.run_wall_s), 3)
    this_run = round(time.monotonic() - t_start, 3)
    all_runs = round(sum(w["all_runs_s"] for w in per.values()), 3)
    bad = [n for n, o in campaigns if o.status != "ok" or len(o.results) < o.trials_wanted
           or any("error" in r for r in o.results)]
    why = "--only ran part of it" if opts.only else (f"{bad[0]} did not run or lost trials" if bad else "")
    met = None if why else bool(all_runs <= WALL_TARGET_S)
    wall = {"campaigns": per, "this_run_s": this_run, "all_runs_s": all_runs, "target_s": WALL_TARGET_S,
            "met": met, **({"why_unchecked": why} if why else {})}
    wall["line"] = wall_line(wall)
    return wall


def run_paper(opts: PaperOptions) -> dict:
    """Run (resume, or read) every selected row, the faults and the dynamics, write the tables,
    figures and ``paper.json`` into ``opts.out``; return what ``paper.json`` holds (``exit_code`` 1
    when a selected campaign did not run, or lost trials to crashes or a dead worker). The
    campaigns share one pool of ``opts.workers`` processes
    (:func:`aprebot.eval.missions.campaign.shared_workers`)."""
    from aprebot.eval.missions.campaign import shared_workers
    from aprebot.eval.paper.plots import write_figures

    stream = opts.stream or sys.stderr
    t_start = time.monotonic()
    out_dir = Path(opts.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_folders, with_faults, with_dynamics = _selected(opts)
    n_steps = (len(run_folders) + (len(FAULT_METHODS) * (len(FAULTS) + 1) if with_faults else 0)
               + (len(DYNAMICS_METHODS) * (len(DYNAMICS) + 1) if with_dynamics else 0))
    step = [0]
    kinds = primary_kinds(opts.suite)

    def tick(name: str, out: _Outcome) -> None:
        step[0] += 1
        _progress(stream, step[0], n_steps, name, out, t_start)

    outcomes: dict[str, _Outcome] = {}
    ran: list[tuple[str, _Outcome]] = []
    with shared_workers(opts.workers):  # one set of worker processes for every campaign below
        for row in ROWS:
            if row.campaign in outcomes:
                continue
            folder = out_dir / row.campaign
            if row.campaign in run_folders:
                what = [row.method] + [row.perception] * bool(row.perception) + list(row.config)
                what += [f"tree {row.tree}"] if row.method == "aprebot" else []
                what += [f"oracle at {', '.join(f'{d:g}' for d in row.feasibility)} s"] if row.feasibility else []
                print(f"[{step[0] + 1}/{n_steps}] {row.campaign}: {row.label} ({', '.join(what)})", file=stream,
                      flush=True)
                outcomes[row.campaign] = _campaign(row, opts, folder, opts.trials)
                tick(row.campaign, outcomes[row.campaign])
                ran.append((row.campaign, outcomes[row.campaign]))
            else:
                outcomes[row.campaign] = _read_only(row, opts, folder)
        full = outcomes[ROW["full"].campaign]
        dodge = dodgeable_trials(full.results, FEASIBILITY_DELAY_S) if full.status == "ok" and any(
            isinstance(r.get("feasibility"), dict) for r in full.results) else None
        entries = {r.name: _entry(r, outcomes[r.campaign], opts.resamples, kinds, dodge) for r in ROWS}
        table1 = {n: entries[n] for n in TABLE1}
        table2 = {n: entries[n] for n in TABLE2}
        paired = paired_block(entries, {n: outcomes[ROW[n].campaign].results for n in ROW})
        faults, fault_runs = _run_faults(opts, tick) if with_faults else (None, [])
        dynamics, dynamics_runs = _run_dynamics(opts, tick) if with_dynamics else (None, [])
    ordering = ordering_check(table1, table2)
    ran += fault_runs + dynamics_runs
    wall = _wall(opts, ran + [(c, o) for c, o in outcomes.items() if o.status == "ok" and o.read_only], t_start)
    targets = {"omni_stops": _omni_stops(table1),
               "baselines_better": {k: c["verdict"] for k, c in paired.items() if c["first"] == "aprebot"},
               "ablations_below": {k: c["verdict"] for k, c in paired.items() if c["first"] == "full"},
               "faults": None if faults is None else {"goal_trials": FAULT_GOAL_TRIALS, "met": faults["goal_met"],
                                                      "over_goal": faults["over_goal"]},
               "dynamics": None if dynamics is None else dynamics_goal(dynamics, opts.dynamics_trials),
               "wall": {k: wall[k] for k in ("this_run_s", "all_runs_s", "target_s", "met", "line")}}

    head = f"suite {opts.suite}, {opts.trials} trials, seed {opts.seed}"
    omni = targets["omni_stops"]
    omni_line = (f"Omni's stops target (>= {100 * OMNI_STOPS_GOAL:.0f} % of its contact-free trials end recovered): "
                 + ("not checked (no figures)." if omni["met"] is None else
                    f"{'met' if omni['met'] else 'NOT met'} ({omni['recovered']} of {omni['contact_free']}, "
                    f"{pct(omni['share'])})."))
    files = {
        "table1.md": table_markdown("Table I: methods", table1, f"Simulated, {head}. " + ordering["line"] + ". "
                                    + omni_line),
        "table2.md": table_markdown("Table II: ablations", table2, f"Simulated, {head}. `full` is the `aprebot` "
                                                                     "campaign."),
        "paired.md": paired_markdown(paired),
        "table1.csv": table_csv(table1), "table2.csv": table_csv(table2), "paired.csv": paired_csv(paired),
        "table1.json": json.dumps({"rows": table1, "ordering": ordering}, indent=2) + "\n",
        "table2.json": json.dumps({"rows": table2, "ordering": ordering["ablations"]}, indent=2) + "\n",
        "paired.json": json.dumps(json_safe(paired), indent=2) + "\n",
    }
    if faults is not None:
        files.update({"faults.md": faults_markdown(faults), "faults.csv": faults_csv(faults),
                      "faults.json": json.dumps(json_safe(faults), indent=2) + "\n"})
    if dynamics is not None:
        files.update({"dynamics.md": dynamics_markdown(dynamics, targets["dynamics"]),
                      "dynamics.csv": dynamics_csv(dynamics),
                      "dynamics.json": json.dumps(json_safe({"dynamics": dynamics}), indent=2) + "\n"})
    files["wall.md"] = wall_markdown(wall)
    for name, text in files.items():
        (out_dir / name).write_text(text, encoding="utf-8")
    written = list(files)
    values = {key: {n: _values(outcomes[ROW[n].campaign], key) for n in ROW} for key in ("tnl", "d_min_m")}
    figures = [p.name for p in write_figures(out_dir, table1, table2, values)]
    written += figures

    selected_rows = [r for r in ROWS if r.campaign in run_folders]
    failed = any(entries[r.name]["status"] != "ok" or entries[r.name]["flags"] for r in selected_rows)
    if faults is not None:
        for block in faults["methods"].values():
            failed |= any(f["status"] != "ok" or f["flags"] for f in [block["reference"], *block["faults"].values()])
    if dynamics is not None:
        failed |= any(d["status"] != "ok" or d["flags"] for block in dynamics.values() for d in block.values())
    print(wall["line"], file=stream, flush=True)
    result = {"suite": opts.suite, "trials": opts.trials, "seed": opts.seed, "fault_trials": opts.fault_trials,
              "dynamics_trials": opts.dynamics_trials, "only": list(opts.only), "config": list(opts.config_files),
              "sets": list(opts.sets), "out": str(out_dir), "table1": table1, "table2": table2, "paired": paired,
              "ordering": ordering, "targets": targets, "faults": faults, "dynamics": dynamics, "figures": figures,
              "wall_s": {"rows": {c: round(o.wall_s, 3) for c, o in outcomes.items()},
                         "rows_all_runs": {c: round(o.run_wall_s, 3) for c, o in outcomes.items()},
                         "campaigns": wall["campaigns"], "total": wall["this_run_s"],
                         "all_runs": wall["all_runs_s"], "target": WALL_TARGET_S, "met": wall["met"]},
              "files": written + ["paper.json"], "exit_code": 1 if failed else 0}
    result = json_safe(result)
    (out_dir / "paper.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result
