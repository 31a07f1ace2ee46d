"""The pages of ``aprebot paper``: its tables as Markdown and CSV, from the JSON entries that
:mod:`aprebot.eval.paper.tables` builds.

- :func:`table_markdown` / :func:`table_csv`: a table (ASR with its Wilson interval, won /
  dodgeable, stops, d_min, TNL, E beside the paper's, then ASR per obstacle class and per
  approach direction with counts).
- :func:`paired_markdown` / :func:`paired_csv`: the paired comparisons (McNemar's exact test).
- :func:`faults_markdown` / :func:`faults_csv`, :func:`dynamics_markdown` / :func:`dynamics_csv`:
  the sensor faults and the dynamics perturbations, each against its reference on the same trials.
- :func:`wall_markdown`: the wall time per campaign and in all, against the target.
"""

from __future__ import annotations

import csv
import io

from aprebot.eval.missions.metrics import DIRECTIONS
from aprebot.eval.paper.rows import (DYNAMICS, DYNAMICS_NONE, FAULTS, FEASIBILITY_DELAY_S, OMNI_STOPS_GOAL, ROW,
                                     WALL_TARGET_S)
from aprebot.eval.paper.stats import CLASS_NAMES

__all__ = ["PAGES", "table_markdown", "table_csv", "paired_markdown", "paired_csv", "faults_markdown", "faults_csv",
           "dynamics_markdown", "dynamics_csv", "wall_markdown", "wall_line", "clock", "pct", "WON_DODGEABLE_CAPTION",
           "STOPS_CAPTION", "PAIRED_CAPTION"]

#: The Markdown pages ``aprebot paper`` writes into OUT, in the order it prints them (and its results
#: section holds them).
PAGES = ("table1.md", "table2.md", "paired.md", "faults.md", "dynamics.md", "wall.md")

#: What the "won / dodgeable" column means (every table's caption says it).
WON_DODGEABLE_CAPTION = (
    f"won / dodgeable: the dodgeability oracle (its reference set of motions) forked the FULL SYSTEM's own trials "
    f"(the `aprebot` campaign) at the threat's onset + {FEASIBILITY_DELAY_S:g} s and found a motion that avoids "
    "contact in the trials counted as dodgeable; each row shows how many of those same trials (by index, the ones "
    "it scored) it won. The trials are forked from the full system's runs, not from each row's own, so for another "
    "row the ceiling is approximate.")
#: What the "stops" column means.
STOPS_CAPTION = ("stops: of the contact-free trials (no collision, no fall), how many ended recovered (the robot "
                 f"settled, `recovered`); Omni's target is >= {100 * OMNI_STOPS_GOAL:.0f} %.")
#: What the paired table means.
PAIRED_CAPTION = ("Paired on the same trials (trial i uses seed + i in both rows; pairs: the trials both scored). "
                  "only first / only second: trials won by that row alone; net = only first - only second; p: "
                  "McNemar's exact test, two-sided (binomial on the discordant trials); the verdict at p < 0.05.")


def pct(x, digits: int = 0) -> str:
    return "—" if x is None else f"{100.0 * x:.{digits}f} %"


def clock(seconds: float | None) -> str:
    """``h:mm:ss`` of a duration in s (— for None)."""
    if seconds is None:
        return "—"
    s = int(round(seconds))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}"


def _esc(text: str) -> str:
    return str(text).replace("|", "\\|")


def _asr_cell(e: dict) -> str:
    paper = f" (paper {e['paper']['asr'][0]:.1f} ± {e['paper']['asr'][1]:.1f})" if e.get("paper") else ""
    if e["status"] != "ok":
        return ("not run: " if e["status"] == "not run" else "") + _esc(e.get("reason", "")) + paper
    if e["asr"] is None:
        return "—" + paper
    lo, hi = e["asr_ci"]
    return f"{100 * e['asr']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]" + paper


_DIGITS = {"d_min_m": 3, "tnl": 2, "energy_j": 0, "clearance_m": 3}


def _metric_cell(e: dict, key: str) -> str:
    d = _DIGITS[key]
    s = e[key] if e["status"] == "ok" else {"mean": None}
    txt = "—" if s["mean"] is None else (f"{s['mean']:.{d}f} ± {s['std']:.{d}f} "
                                         f"[{s['ci'][0]:.{d}f}, {s['ci'][1]:.{d}f}]")
    if e.get("paper") and key in e["paper"]:
        m, sd = e["paper"][key]
        txt += f" (paper {m:.{d}f} ± {sd:.{d}f})"
    return txt


def _count_cell(k, n, share) -> str:
    return "—" if k is None or not n else f"{k}/{n} ({pct(share)})"


def _won_cell(e: dict) -> str:
    w = e.get("won_dodgeable") or {}
    return "—" if e["status"] != "ok" else _count_cell(w.get("won"), w.get("dodgeable"), w.get("share"))


def _stops_cell(e: dict) -> str:
    s = e.get("stops") or {}
    return "—" if e["status"] != "ok" else _count_cell(s.get("recovered"), s.get("contact_free"), s.get("share"))


def _notes(e: dict) -> str:
    notes = list(e.get("flags") or [])
    if e.get("extra"):
        notes.append("extra row: oracle upper bound, not a competitor")
    if e.get("read_only"):
        notes.append("read from an earlier run")
    if e.get("paper_row") and e.get("paper"):
        notes.append(f"paper: {e['paper_row']}")
    return "; ".join(notes)


def _labels(entries: dict, key: str, first: tuple[str, ...]) -> list[str]:
    """The breakdown's columns: ``first`` (each shown, even with no trial), then any other label."""
    present = {d for e in entries.values() for d in (e.get(key) or {})}
    return (list(first) + sorted(present - set(first))) if present else []


def _breakdown(entries: dict, key: str, first: tuple[str, ...], what: str) -> list[str]:
    cols = _labels(entries, key, first)
    if not cols:
        return []
    out = ["", f"ASR per {what} (successes/trials):", "", "| Row | " + " | ".join(cols) + " |",
           "|---" * (len(cols) + 1) + "|"]
    for e in entries.values():
        by = e.get(key) or {}
        cells = [f"{by[c]['successes']}/{by[c]['trials']} ({pct(by[c]['asr'])})" if c in by else "—" for c in cols]
        out.append(f"| {e['label']} | " + " | ".join(cells) + " |")
    return out


def table_markdown(title: str, entries: dict, caption: str = "") -> str:
    """A table's Markdown: one line per row (ASR with its Wilson interval, won / dodgeable, stops;
    d_min, TNL, E as mean ± std [bootstrap interval of the mean], each with the paper's figure),
    then ASR per obstacle class and per approach direction with counts."""
    out = [f"## {title}", ""]
    if caption:
        out += [caption, ""]
    out += ["| Row | ASR (95 % CI) | won / dodgeable | stops | d_min [m] | TNL | E [J] | trials | notes |",
            "|---|---|---|---|---|---|---|---|---|"]
    for name, e in entries.items():
        n = "—"
        if e["status"] == "ok":
            n = f"{e['trials']}" + (f" (+{e['errors']} crashed)" if e.get("errors") else "")
        out.append(f"| {e['label']} (`{name}`) | {_asr_cell(e)} | {_won_cell(e)} | {_stops_cell(e)} | "
                   f"{_metric_cell(e, 'd_min_m')} | {_metric_cell(e, 'tnl')} | {_metric_cell(e, 'energy_j')} | {n} | "
                   f"{_notes(e)} |")
    out += _breakdown(entries, "asr_by_class", tuple(CLASS_NAMES.values()),
                      "obstacle class (the kind of the scenario's primary obstacle)")
    out += _breakdown(entries, "asr_by_direction", tuple(DIRECTIONS), "approach direction")
    out += ["", "ASR: successes/trials with its 95 % Wilson interval; d_min, TNL, E: mean ± population std over "
                "successful trials [bootstrap 95 % interval of the mean]. Paper figures: real robot, 50 trials.",
            "", WON_DODGEABLE_CAPTION, "", STOPS_CAPTION]
    return "\n".join(out) + "\n"


def _csv_text(header: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([["" if v is None else v for v in r] for r in rows])
    return buf.getvalue()


def table_csv(entries: dict) -> str:
    """A table as CSV: one line per row, every figure in its own column (empty: none)."""
    header = ["row", "label", "status", "reason", "paper_row", "extra", "trials", "successes", "errors", "not_run",
              "asr", "asr_lo", "asr_hi", "paper_asr_pct", "paper_asr_pm", "won_dodgeable", "dodgeable",
              "contact_free", "recovered"]
    for key in ("d_min_m", "tnl", "energy_j"):
        header += [f"{key}_mean", f"{key}_std", f"{key}_lo", f"{key}_hi", f"{key}_n", f"paper_{key}",
                   f"paper_{key}_pm"]
    classes = tuple(CLASS_NAMES.values())
    for c in classes:
        header += [f"asr_{c}", f"trials_{c}"]
    for d in DIRECTIONS:
        header += [f"asr_{d}", f"trials_{d}"]
    header += ["flags", "wall_s", "run_wall_s"]
    rows = []
    for name, e in entries.items():
        paper = e.get("paper") or {}
        ci = e.get("asr_ci") or [None, None]
        won, st = e.get("won_dodgeable") or {}, e.get("stops") or {}
        r = [name, e["label"], e["status"], e.get("reason", ""), e.get("paper_row"), e.get("extra"), e["trials"],
             e["successes"], e["errors"], e["not_run"], e["asr"], ci[0], ci[1], *(paper.get("asr") or [None, None]),
             won.get("won"), won.get("dodgeable"), st.get("contact_free"), st.get("recovered")]
        for key in ("d_min_m", "tnl", "energy_j"):
            s = e[key]
            sci = s.get("ci") or [None, None]
            r += [s["mean"], s["std"], sci[0], sci[1], s["n"], *(paper.get(key) or [None, None])]
        for key, labels in (("asr_by_class", classes), ("asr_by_direction", DIRECTIONS)):
            by = e.get(key) or {}
            for d in labels:
                r += [by[d]["asr"], by[d]["trials"]] if d in by else [None, 0]
        r += ["; ".join(e.get("flags") or []), e.get("wall_s"), e.get("run_wall_s")]
        rows.append(r)
    return _csv_text(header, rows)


# --------------------------------------------------------------------------- paired


def _label(name: str) -> str:
    return f"{ROW[name].label} (`{name}`)" if name in ROW else f"`{name}`"


def _p(p) -> str:
    return "—" if p is None else (f"{p:.2g}" if p < 0.001 else f"{p:.3f}")


def paired_markdown(paired: dict) -> str:
    """The paired comparisons, one line each: pairs, both won, only the first, only the second,
    net, McNemar's p and the verdict."""
    out = ["## Paired comparisons (McNemar's exact test)", "", PAIRED_CAPTION, "",
           "| Comparison | pairs | both won | only first | only second | net | p | verdict |",
           "|---|---|---|---|---|---|---|---|"]
    for c in paired.values():
        what = f"{_label(c['first'])} vs {_label(c['second'])}"
        if c.get("status") != "ok":
            out.append(f"| {what} | — | — | — | — | — | — | not run: {_esc(c.get('reason', ''))} |")
            continue
        out.append(f"| {what} | {c['pairs']} | {c['both_won']} | {c['only_first']} | {c['only_second']} | "
                   f"{c['net']:+d} | {_p(c['p_value'])} | {c['verdict']} |")
    return "\n".join(out) + "\n"


def paired_csv(paired: dict) -> str:
    header = ["first", "second", "status", "reason", "pairs", "both_won", "both_lost", "only_first", "only_second",
              "net", "p_value", "verdict", "unpaired"]
    return _csv_text(header, [[c.get(k, "") if k in ("status", "reason") else c.get(k) for k in header]
                              for c in paired.values()])


# --------------------------------------------------------------------------- faults, dynamics


def _net_text(f: dict) -> str:
    if f.get("net_trials") is None:
        return ""
    return f", {f['net_trials']:+d} trials net (p {_p(f.get('p_value'))})"


def _rate_cell(f: dict) -> str:
    if f["status"] != "ok":
        return "not run: " + _esc(f.get("reason", ""))
    ci = f["asr_ci"]
    return "—" if f["asr"] is None else f"{100 * f['asr']:.0f} % [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"


def faults_markdown(faults: dict) -> str:
    """The fault table: ASR per fault and method, its change in points from the no-fault reference
    on the same trials, and the paired net change in trials with its McNemar p; a loss beyond the
    goal is flagged for APREBot."""
    methods = list(faults["methods"])
    goal = faults["goal_trials"]
    out = [f"## Sensor faults ({faults['trials']} trials each)", "",
           f"Goal: APREBot loses at most {goal} trials net under each fault (paired with the no-fault reference on "
           "the same trials).", "",
           "| Fault | " + " | ".join(ROW[m].label for m in methods) + " |", "|---" * (len(methods) + 1) + "|"]
    for slug in ["reference"] + [s for s, _ in FAULTS]:
        cells = []
        for m in methods:
            f = faults["methods"][m]["reference"] if slug == "reference" else faults["methods"][m]["faults"][slug]
            txt = _rate_cell(f)
            if f["status"] == "ok" and slug != "reference":
                if f.get("drop_pts") is not None:
                    txt += f", {0.0 - f['drop_pts'] + 0.0:+.0f} pts"
                txt += _net_text(f) + (" **over the goal**" if f.get("over_goal") else "")
            txt += "".join(f" ({flag})" for flag in f.get("flags") or [])
            cells.append(txt)
        spec = {"reference": "no fault (reference)", "all": "all of the above at once"}.get(slug) or dict(FAULTS)[slug]
        out.append(f"| {spec} | " + " | ".join(cells) + " |")
    verdict = {True: "met", None: "not checked (a campaign did not run)",
               False: "NOT met: " + ", ".join(faults.get("over_goal") or [])}[faults.get("goal_met")]
    out += ["", f"Target, APREBot loses at most {goal} trials net under every fault: {verdict}.",
            "", "ASR with its 95 % Wilson interval; pts: change from the no-fault reference on the same trials; "
                "trials net: trials won under the fault minus the reference's on the same trials (McNemar's exact p)."]
    return "\n".join(out) + "\n"


def faults_csv(faults: dict) -> str:
    header = ["method", "fault", "spec", "status", "reason", "trials", "successes", "errors", "not_run", "asr",
              "asr_lo", "asr_hi", "reference_asr", "drop_pts", "net_trials", "p_value", "over_goal", "flags"]
    rows = []
    for m, block in faults["methods"].items():
        ref = block["reference"]
        for slug, f in [("reference", ref)] + list(block["faults"].items()):
            ci = f.get("asr_ci") or [None, None]
            rows.append([m, slug, f.get("spec", ""), f["status"], f.get("reason", ""), f["trials"], f["successes"],
                         f["errors"], f["not_run"], f["asr"], ci[0], ci[1], ref.get("asr"), f.get("drop_pts"),
                         f.get("net_trials"), f.get("p_value"), f.get("over_goal"), "; ".join(f.get("flags") or [])])
    return _csv_text(header, rows)


def dynamics_markdown(dynamics: dict, goal: dict) -> str:
    """The dynamics section: per perturbation and method ASR with its interval, falls, and the
    paired net change in trials against no perturbation with its McNemar p; then APREBot's target
    per perturbation with a verdict."""
    methods = list(next(iter(dynamics.values()), {}))
    n = goal.get("trials")
    out = [f"## Dynamics of the simulated robot ({n} trials each)", "",
           f"Goal: under each perturbation APREBot loses at most {goal['max_net_loss']} trials net against no "
           f"perturbation on the same trials, and falls at most {goal['max_falls']} time(s).", "",
           "| Perturbation | " + " | ".join(f"{ROW[m].label}" for m in methods) + " | APREBot's target |",
           "|---" * (len(methods) + 2) + "|"]
    specs = dict(DYNAMICS)
    for key, block in dynamics.items():
        cells = []
        for m in methods:
            d = block[m]
            txt = _rate_cell(d)
            if d["status"] == "ok":
                txt += f", {d['falls']} fall(s)"
                if d.get("net_vs_none") is not None:
                    txt += f", {d['net_vs_none']:+d} trials net (p {_p(d.get('p_vs_none'))})"
            txt += "".join(f" ({flag})" for flag in d.get("flags") or [])
            cells.append(txt)
        target = "—" if key == DYNAMICS_NONE else (goal["per"].get(key) or {}).get("verdict", "not checked")
        what = {DYNAMICS_NONE: "none (reference: the Table I campaign)"}.get(key) or (
            f"all at once ({specs[key]})" if key == "all" else f"`{key}`")
        out.append(f"| {what} | " + " | ".join(cells) + f" | {target} |")
    verdict = {True: "met", None: "not checked (a campaign did not run)",
               False: "NOT met: " + ", ".join(goal.get("failing") or [])}[goal.get("met")]
    out += ["", f"Target, APREBot within {goal['max_net_loss']} trials net and at most {goal['max_falls']} fall(s) "
                f"under every perturbation: {verdict}.",
            "", "ASR with its 95 % Wilson interval; trials net: trials won under the perturbation minus those won "
                "without it on the same trials (McNemar's exact p)."]
    return "\n".join(out) + "\n"


def dynamics_csv(dynamics: dict) -> str:
    header = ["perturbation", "spec", "method", "status", "reason", "trials", "successes", "falls", "errors", "not_run",
              "asr", "asr_lo", "asr_hi", "net_vs_none", "p_vs_none", "flags"]
    rows = []
    for key, block in dynamics.items():
        for m, d in block.items():
            ci = d.get("asr_ci") or [None, None]
            rows.append([key, d.get("spec", ""), m, d["status"], d.get("reason", ""), d["trials"], d["successes"],
                         d["falls"], d["errors"], d["not_run"], d["asr"], ci[0], ci[1], d.get("net_vs_none"),
                         d.get("p_vs_none"), "; ".join(d.get("flags") or [])])
    return _csv_text(header, rows)


# --------------------------------------------------------------------------- wall time


def wall_markdown(wall: dict) -> str:
    """The wall time: per table row's campaign, and for the faults and the dynamics in all (each of
    their campaigns is in ``paper.json``), this invocation's and summed over every invocation that
    ran its trials; then the total against the target."""
    groups: dict[str, dict] = {}
    for name, w in wall["campaigns"].items():
        g = groups.setdefault(name.split("/", 1)[0] if "/" in name else name,
                              {"n": 0, "this_run_s": 0.0, "all_runs_s": 0.0, "section": "/" in name})
        g["n"] += 1
        g["this_run_s"] += w["this_run_s"]
        g["all_runs_s"] += w["all_runs_s"]
    out = ["## Wall time", "", "| Campaign | this run | all runs |", "|---|---|---|"]
    for name, g in groups.items():
        what = f"{name} ({g['n']} campaigns)" if g["section"] else f"`{name}`"
        out.append(f"| {what} | {clock(g['this_run_s'])} | {clock(g['all_runs_s'])} |")
    out += ["", wall["line"]]
    return "\n".join(out) + "\n"


def wall_line(wall: dict) -> str:
    """One line: the total wall time against the target."""
    met = {True: "met", False: "NOT met", None: "not checked: " + wall.get("why_unchecked", "")}[wall["met"]]
    return (f"wall time: {clock(wall['this_run_s'])} this run; {clock(wall['all_runs_s'])} summed over the campaigns' "
            f"runs; target <= {WALL_TARGET_S / 60:.0f} min for both tables + faults + dynamics: {met}")
