"""``aprebot paper``: the intervals (Wilson, bootstrap), McNemar's exact test, pairing by trial,
per-class, stops and won / dodgeable counts, the table and JSON builders on synthetic rows, and
the command end to end on a fake trial runner (no simulator): files, JSON shape, resume,
``--only``, a row that cannot start, crashed trials, the fault table, the dynamics section."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

import aprebot.eval.missions.campaign as campaign
import aprebot.methods as methods
from aprebot.eval.paper import tables as paper
from aprebot.eval.paper.stats import (bootstrap_mean_ci, campaign_stats, describe, dodgeable_trials, mcnemar_exact,
                                      paired_comparison, paired_verdict, stops, wilson_interval, won_of_dodgeable)

# --------------------------------------------------------------------------- statistics


@pytest.mark.parametrize("k, n, lo, hi", [
    (5, 10, 0.2366, 0.7634),   # the textbook values (e.g. statsmodels proportion_confint, method='wilson')
    (8, 10, 0.4902, 0.9433),
    (0, 10, 0.0, 0.2775),
    (10, 10, 0.7225, 1.0),
    (81, 263, 0.2553, 0.3662),  # Newcombe (1998), Stat. Med. 17:857, Table I
])
def test_wilson_interval_matches_known_values(k, n, lo, hi):
    got = wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=5e-4)
    assert 0.0 <= got[0] <= k / n <= got[1] <= 1.0


def test_wilson_interval_edges():
    assert wilson_interval(0, 0) is None
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(3, 2)
    # narrower with more trials at the same rate
    a, b = wilson_interval(5, 10), wilson_interval(50, 100)
    assert b[1] - b[0] < a[1] - a[0]


def test_bootstrap_interval_contains_the_mean_and_is_reproducible():
    values = np.random.default_rng(3).normal(0.2, 0.05, size=40)
    ci = bootstrap_mean_ci(values)
    assert ci[0] < float(np.mean(values)) < ci[1]
    assert ci == bootstrap_mean_ci(values)  # the fixed seed: a rerun prints the same
    assert ci != bootstrap_mean_ci(values, seed=1)
    # roughly mean ± 1.96 σ/√n
    half = 1.96 * float(np.std(values)) / math.sqrt(values.size)
    assert (ci[1] - ci[0]) / 2 == pytest.approx(half, rel=0.25)
    assert bootstrap_mean_ci([]) is None
    assert bootstrap_mean_ci([0.5]) == (0.5, 0.5)
    with pytest.raises(ValueError, match="finite"):
        bootstrap_mean_ci([1.0, float("nan")])


def test_describe_is_population_std():
    d = describe([1.0, 3.0])
    assert d["mean"] == 2.0 and d["std"] == 1.0 and d["n"] == 2 and d["ci"][0] <= 2.0 <= d["ci"][1]
    assert describe([]) == {"mean": None, "std": None, "ci": None, "n": 0}


def _row(i: int, success: bool, direction: str, **kw) -> dict:
    base = {"index": i, "success": success, "collision": not success, "fell": False, "direction": direction,
            "scenario": "s", "d_min_m": 0.1 * (i + 1), "tnl": 0.3, "energy_j": 500.0 + i, "clearance_m": 0.2,
            "late_trigger": False}
    return {**base, **kw}


def test_campaign_stats_sets_crashes_apart_and_scores_successes_only():
    rows = [_row(0, True, "front"), _row(1, False, "rear"), _row(2, True, "rear", tnl=None),
            {"index": 3, "error": "RuntimeError: boom"}, _row(4, True, "left", late_trigger=True, tnl=-0.01)]
    s = campaign_stats(rows)
    assert (s["trials"], s["successes"], s["errors"], s["collisions"]) == (4, 3, 1, 1)
    assert s["asr"] == 0.75 and s["asr_ci"] == pytest.approx(list(wilson_interval(3, 4)))
    assert s["d_min_m"]["n"] == 3 and s["d_min_m"]["mean"] == pytest.approx((0.1 + 0.3 + 0.5) / 3)
    assert s["tnl"]["n"] == 2 and s["late_triggers"] == 1  # the success without a TNL is not averaged
    assert list(s["asr_by_direction"]) == ["front", "left", "rear"]
    assert s["asr_by_direction"]["rear"] == {"asr": 0.5, "ci": pytest.approx(list(wilson_interval(1, 2))),
                                             "successes": 1, "trials": 2}


@pytest.mark.parametrize("b, c, p", [
    (1, 9, 0.021484375),  # 2 * (1 + 10) / 2**10
    (9, 1, 0.021484375),  # two-sided: symmetric
    (5, 5, 1.0), (0, 0, 1.0), (0, 6, 0.03125), (0, 5, 0.0625), (3, 8, 0.2265625),
])
def test_mcnemar_exact_known_values(b, c, p):
    assert mcnemar_exact(b, c) == pytest.approx(p, abs=1e-12)
    if b + c:  # the same as scipy's exact binomial test on the discordant pairs
        from scipy.stats import binomtest

        assert mcnemar_exact(b, c) == pytest.approx(binomtest(b, b + c, 0.5).pvalue, rel=1e-9)
    with pytest.raises(ValueError, match="counts"):
        mcnemar_exact(-1, 2)


def test_paired_verdicts():
    assert paired_verdict(8, 0.0215) == "better, p < 0.05"
    assert paired_verdict(-8, 0.0215) == "worse, p < 0.05"
    assert paired_verdict(3, 0.25) == "not separated" and paired_verdict(0, 1.0) == "not separated"
    assert paired_verdict(0, None) == "not run"


def test_pairing_is_by_trial_index_and_skips_missing_and_crashed_trials():
    a = [_row(i, ok, "front") for i, ok in enumerate([True, True, False, True, True])]
    b = [_row(i, ok, "front") for i, ok in enumerate([True, False, False, False])]  # trial 4 missing
    b[3] = {"index": 3, "error": "RuntimeError: boom"}  # trial 3 crashed: no pair
    b = list(reversed(b))  # order does not matter, the index does
    got = paired_comparison(a, b)
    assert (got["pairs"], got["both_won"], got["both_lost"], got["only_first"], got["only_second"]) == (3, 1, 1, 1, 0)
    assert got["net"] == 1 and got["unpaired"] == 2 and got["p_value"] == 1.0 and got["verdict"] == "not separated"
    ten = [_row(i, True, "front") for i in range(10)]
    one = [_row(i, i == 0 or i == 9, "front") for i in range(10)]
    flip = paired_comparison(one, ten)
    assert (flip["only_first"], flip["only_second"], flip["net"]) == (0, 8, -8)
    assert flip["p_value"] == pytest.approx(mcnemar_exact(0, 8)) and flip["verdict"] == "worse, p < 0.05"
    assert paired_comparison([], ten)["p_value"] is None and paired_comparison([], ten)["verdict"] == "not run"


def test_per_class_stops_and_won_of_dodgeable_on_scripted_rows():
    kinds = {"front_human": "human", "rear_ball": "ball", "stick_leg": "stick"}
    rows = [_row(0, True, "front", scenario="front_human", recovered=True),
            _row(1, False, "rear", scenario="rear_ball", recovered=False),  # a collision
            _row(2, False, "left", scenario="stick_leg", collision=False, recovered=False),  # contact-free, moving
            _row(3, True, "right", scenario="front_human", recovered=True),
            _row(4, False, "front", scenario="unknown_scene", collision=False, fell=True, recovered=False),
            {"index": 5, "error": "RuntimeError: boom", "scenario": "rear_ball"}]
    s = campaign_stats(rows, kinds=kinds)
    assert list(s["asr_by_class"]) == ["people", "balls", "sticks", "other"]
    assert s["asr_by_class"]["people"] == {"asr": 1.0, "ci": pytest.approx(list(wilson_interval(2, 2))),
                                           "successes": 2, "trials": 2}
    assert (s["asr_by_class"]["balls"]["trials"], s["asr_by_class"]["sticks"]["successes"]) == (1, 0)
    assert s["stops"] == {"contact_free": 3, "recovered": 2, "share": pytest.approx(2 / 3)}
    assert campaign_stats(rows)["asr_by_class"] == {}  # no catalog: no classes
    assert stops([]) == {"contact_free": 0, "recovered": 0, "share": None}
    # the oracle's trials come from one campaign, every row is counted on the same indices
    full = [dict(_row(i, i != 2, "front"), feasibility=_oracle_entry(i, i != 2, [0.1])) for i in range(6)]
    full[4]["feasibility"]["applicable"] = False  # a primary that does not move: left out
    dodge = dodgeable_trials(full, 0.1)
    assert dodge == {0, 2}
    assert dodgeable_trials(full, 0.2) == set()  # no such delay in the entries
    assert won_of_dodgeable(full, dodge) == {"won": 1, "dodgeable": 2, "share": 0.5}
    other = [_row(0, False, "front"), {"index": 2, "error": "x"}]  # won none; trial 2 crashed: not counted
    assert won_of_dodgeable(other, dodge) == {"won": 0, "dodgeable": 1, "share": 0.0}
    assert won_of_dodgeable(other, None) == {"won": None, "dodgeable": None, "share": None}


# --------------------------------------------------------------------------- builders


def _entry(name: str, rows: list[dict], status: str = "ok", reason: str = "") -> dict:
    out = paper._Outcome(status, f"/x/{name}", reason, results=rows, trials_wanted=len(rows) if rows else 4)
    return paper._entry(paper.ROW[name], out, 200)


def _rows(k: int, n: int = 4) -> list[dict]:
    return [_row(i, i < k, ("front", "left", "right", "rear")[i % 4]) for i in range(n)]


def test_rows_are_defined_once_with_the_papers_figures():
    assert paper.TABLE1 == ("raycast", "fapp", "omni", "aprebot_paper", "aprebot", "privileged")
    assert paper.TABLE2 == ("no_prediction", "no_reorient", "no_threat", "full")
    assert paper.ROW["privileged"].paper is None and paper.ROW["privileged"].extra
    assert paper.ROW["aprebot"].paper == paper.ROW["aprebot_paper"].paper == paper.ROW["full"].paper
    assert paper.ROW["aprebot"].paper.asr_pct == (78.7, 8.1) and paper.ROW["raycast"].paper.energy_j == (1250.0, 220.0)
    full, ours = paper.ROW["full"], paper.ROW["aprebot"]
    assert full.campaign == ours.campaign == "aprebot"
    assert (full.method, full.perception, full.config, full.tree) == (ours.method, ours.perception, ours.config,
                                                                      ours.tree)
    assert len({r.campaign for r in paper.ROWS}) == len(paper.ROWS) - 1
    assert dict(paper.FAULTS)["all"].count(",") == len(paper.FAULTS) - 2


def test_markdown_and_csv_show_ours_beside_the_papers():
    table = {"raycast": _entry("raycast", _rows(1)), "omni": _entry("omni", [], "not run", "MethodError: no model"),
             "aprebot": _entry("aprebot", _rows(3) + [{"index": 4, "error": "RuntimeError: x"}]),
             "privileged": _entry("privileged", _rows(4))}
    md = paper.table_markdown("Table I", table)
    assert "75 % [30, 95] (paper 78.7 ± 8.1)" in md
    assert "not run: MethodError: no model" in md
    assert "(paper 0.186 ± 0.035)" in md and "(paper 640 ± 140)" in md
    assert "1 trial(s) crashed" in md and "oracle upper bound" in md
    assert "| APREBot (ours) | 1/1 (100 %) |" in md  # per direction: front, left, right, rear
    rows = list(csv.DictReader(io.StringIO(paper.table_csv(table))))
    assert [r["row"] for r in rows] == ["raycast", "omni", "aprebot", "privileged"]
    assert float(rows[2]["asr"]) == 0.75 and rows[2]["errors"] == "1" and rows[2]["paper_asr_pct"] == "78.7"
    assert rows[1]["status"] == "not run" and rows[1]["asr"] == "" and rows[3]["paper_asr_pct"] == ""
    assert rows[0]["trials_rear"] == "1"


def test_ordering_check_reports_and_never_enforces():
    t1 = {"raycast": _entry("raycast", _rows(1)), "fapp": _entry("fapp", _rows(2)),
          "omni": _entry("omni", _rows(3)), "aprebot": _entry("aprebot", _rows(4)),
          "aprebot_paper": _entry("aprebot_paper", [], "not run", "x")}
    t2 = {"full": _entry("full", _rows(4)), "no_prediction": _entry("no_prediction", _rows(3)),
          "no_reorient": _entry("no_reorient", _rows(4)), "no_threat": _entry("no_threat", _rows(2))}
    res = paper.ordering_check(t1, t2)
    assert res["methods"]["holds"] is True
    assert res["methods_paper_config"]["holds"] is None  # the paper's design did not run
    assert res["ablations"]["holds"] is False and res["ablations"]["below_full"]["no_reorient"] is False
    assert "APREBot > Omni > FAPP > Raycast holds" in res["line"]
    t1["omni"] = _entry("omni", _rows(4, 4))
    assert paper.ordering_check(t1, t2)["methods"]["holds"] is False


# --------------------------------------------------------------------------- the command


CALLS: list[dict] = []
STRENGTH = {"raycast": 1, "fapp": 2}  # successes out of every 4 trials, per method ...
TREE_STRENGTH = {"ablation_no_reorient.yaml": 2, "ablation_no_threat.yaml": 2}  # ... and per aprebot variant


#: The paper suite's scenarios in order (trial i runs scenario i mod 9).
PAPER_SCENARIOS = ("front_human", "rear_human", "lateral_human", "accelerating_human", "thrown_ball_any", "rear_ball",
                   "lateral_ball", "stick_leg", "stick_body")


def _oracle_entry(i: int, ok: bool, delays) -> dict:
    """A dodgeability oracle's entry: even trials are dodgeable at every delay."""
    dodge = i % 2 == 0
    return {"primitives": "ref-v2", "applicable": True, "threat": True,
            "delays": {f"{float(d):g}": {"dodgeable": dodge, "by": ["hop"] if dodge else [],
                                         "outcome": "won" if ok else ("execution" if dodge else "not_dodgeable"),
                                         "best_clearance_m": 0.2 if dodge else None} for d in delays}}


def fake_trial(job: dict) -> dict:
    """A synthetic trial result: trial i comes from direction i % 4 and the paper suite's scenario
    i % 9, and succeeds when i % 4 is under the variant's strength (module level, as the
    campaign's worker would look it up); a perturbation of the dynamics costs as its spec says."""
    CALLS.append(job)
    i = job["index"]
    cfg = campaign.worker_config()
    if job["method"] != "aprebot":
        k = STRENGTH[job["method"]]
    elif job["perception"] == "privileged":
        k = 4
    elif not cfg.prediction.enabled:
        k = 2
    else:
        k = TREE_STRENGTH.get(job["tree"].rsplit("/", 1)[-1], 3)
    faults = job.get("faults") or ""
    if "latency_s" in faults:
        k -= 2
    dynamics = job.get("dynamics") or ""
    if "motor_strength=0.8" in dynamics:
        k -= 1
    ok = i % 4 < k
    fell = "payload_kg=3" in dynamics and i % 4 == 3  # a fall where it lost anyway
    row = {"index": i, "success": ok, "collision": not ok and not fell, "fell": fell, "recovered": ok,
           "d_min_m": 0.05 * k + 0.01 * i, "clearance_m": 0.1, "tnl": 0.1 * k, "late_trigger": False,
           "energy_j": 1000.0 - 100 * k, "direction": ("front", "left", "right", "rear")[i % 4],
           "scenario": PAPER_SCENARIOS[i % 9], "seed": job["base_seed"] + i, "method": job["method"],
           "perception": job["perception"]}
    if job.get("feasibility") is not None:
        row["feasibility"] = _oracle_entry(i, ok, job["feasibility"])
    return row


def crashing_trial(job: dict) -> dict:
    if job["index"] == 1:
        return {"index": 1, "error": "RuntimeError: simulated crash", "trace": ""}
    return fake_trial(job)


@pytest.fixture
def fake(monkeypatch):
    """Trials by :func:`fake_trial` in this process, and a method registry of aprebot, raycast
    and fapp only: omni is missing, so its row cannot start."""
    methods.available_methods()
    fake_info = {n: methods.MethodInfo(n, "fake baseline", lambda cfg, rig: None, methods.RAW_LIDAR)
                 for n in ("raycast", "fapp")}
    monkeypatch.setattr(methods, "METHODS", {"aprebot": methods.METHODS["aprebot"], **fake_info})
    monkeypatch.setattr(methods, "_loaded", True)
    monkeypatch.setattr(campaign, "_run_one", fake_trial)
    CALLS.clear()
    return CALLS


def _strip_times(view: dict) -> dict:
    """The JSON view without what changes between runs (times, what ran now)."""
    def strip(v):
        if isinstance(v, dict):
            return {k: strip(x) for k, x in v.items() if k not in ("wall_s", "trials_run_now", "this_run_s", "line")}
        return [strip(x) for x in v] if isinstance(v, list) else v

    return strip(json.loads(json.dumps(view)))


@pytest.mark.integration
def test_paper_end_to_end_files_json_resume(run_cli, tmp_path, fake):
    """One command runs everything: both tables, the paired tests, the faults and the dynamics."""
    out = tmp_path / "paper"
    args = ["paper", "--trials", 4, "--fault-trials", 2, "--dynamics-trials", 2, "--workers", 1, "--out", out,
            "--json"]
    rc, printed, err = run_cli(*args)
    assert rc == 1  # omni did not run
    view = json.loads(printed)
    assert set(view) == {"table1", "table2", "paired", "ordering", "targets", "faults", "dynamics"}
    assert list(view["table1"]) == ["raycast", "fapp", "omni", "aprebot_paper", "aprebot", "privileged"]
    assert list(view["table2"]) == ["no_prediction", "no_reorient", "no_threat", "full"]
    omni = view["table1"]["omni"]
    assert omni["status"] == "not run" and "omni" in omni["reason"] and omni["asr"] is None
    ours = view["table1"]["aprebot"]
    assert ours["asr"] == 0.75 and ours["trials"] == 4 and len(ours["asr_ci"]) == 2
    assert set(ours["d_min_m"]) >= {"mean", "std", "ci", "n"} and ours["tnl"]["mean"] == pytest.approx(0.3)
    assert ours["energy_j"]["ci"][0] <= ours["energy_j"]["mean"] <= ours["energy_j"]["ci"][1]
    assert ours["asr_by_direction"]["rear"] == {"asr": 0.0, "ci": pytest.approx(list(wilson_interval(0, 1))),
                                                "successes": 0, "trials": 1}
    # trials 0..3 are the paper suite's four people scenarios (the catalog says so, not the names)
    assert list(ours["asr_by_class"]) == ["people"] and ours["asr_by_class"]["people"]["successes"] == 3
    # the oracle ran in the aprebot campaign alone: trials 0 and 2 dodgeable; every row counted on them
    assert ours["won_dodgeable"] == {"won": 2, "dodgeable": 2, "share": 1.0}
    assert view["table1"]["raycast"]["won_dodgeable"] == {"won": 1, "dodgeable": 2, "share": 0.5}
    assert view["table2"]["full"]["won_dodgeable"] == ours["won_dodgeable"]
    assert ours["stops"] == {"contact_free": 3, "recovered": 3, "share": 1.0}
    assert {j["method"] for j in fake if j.get("feasibility")} == {"aprebot"}
    assert sum(1 for j in fake if j.get("feasibility")) == 4  # the aprebot campaign only, never the faults'
    assert (out / "aprebot" / "feasibility.jsonl").read_text().count("\n") == 4
    assert view["table1"]["privileged"]["asr"] == 1.0 and view["table1"]["raycast"]["asr"] == 0.25
    assert view["table2"]["no_prediction"]["asr"] == 0.5 and view["table2"]["no_threat"]["asr"] == 0.5
    full = view["table2"]["full"]
    assert full["asr"] == ours["asr"] and full["folder"] == ours["folder"] == str(out / "aprebot")
    assert view["ordering"]["methods"]["holds"] is None  # omni has no figure
    assert view["ordering"]["ablations"]["holds"] is True
    # paired on the same trials: aprebot wins 0, 1, 2; raycast 0
    pair = view["paired"]["aprebot vs raycast"]
    assert (pair["pairs"], pair["both_won"], pair["only_first"], pair["only_second"], pair["net"]) == (4, 1, 2, 0, 2)
    assert pair["p_value"] == pytest.approx(0.5) and pair["verdict"] == "not separated"
    assert view["paired"]["aprebot vs omni"]["status"] == "not run" and view["paired"]["aprebot vs omni"]["verdict"] \
        == "not run"
    assert list(view["paired"]) == [f"{a} vs {b}" for a, b in paper.PAIRED]
    assert view["targets"]["omni_stops"]["met"] is None
    assert view["targets"]["baselines_better"]["aprebot vs fapp"] == "not separated"
    # the dynamics: one key per perturbation as its spec reads, each with both methods
    assert list(view["dynamics"]) == ["none"] + [k for k, _ in paper.DYNAMICS]
    for key, block in view["dynamics"].items():
        assert list(block) == ["aprebot", "fapp"], key
        for e in block.values():
            assert {"asr", "asr_ci", "falls", "trials"} <= set(e) and e["status"] == "ok" and e["trials"] == 2
    assert view["dynamics"]["none"]["aprebot"]["folder"] == str(out / "aprebot")
    # 8 table campaigns of 4 trials (full is the aprebot one; omni never started), 14 fault and 20 dynamics
    # campaigns of 2 (their references are the Table I campaigns' trials)
    assert len(fake) == 8 * 4 + 14 * 2 + 20 * 2
    assert {j["dynamics"] for j in fake if j.get("dynamics")} >= {"friction=0.4"}
    assert "[1/47] raycast: 4/4 trials done (4 run now)" in err and "omni: not run: MethodError" in err
    assert "dynamics/fapp-all: 2/2 trials done (2 run now)" in err and "wall time:" in err
    for name in ("table1.md", "table1.csv", "table1.json", "table2.md", "table2.csv", "table2.json", "paired.md",
                 "paired.csv", "faults.md", "dynamics.md", "dynamics.csv", "dynamics.json", "wall.md", "paper.json",
                 "fig_direction_asr.png", "fig_tnl.png", "fig_dmin.png"):
        assert (out / name).is_file(), name
    assert (out / "dynamics" / "aprebot-friction0.4" / "results.jsonl").is_file()
    assert json.loads((out / "dynamics" / "fapp-all" / "campaign.json").read_text())["dynamics"]
    assert json.loads((out / "dynamics.json").read_text()) == {"dynamics": view["dynamics"]}
    saved = json.loads((out / "paper.json").read_text())
    assert saved["exit_code"] == 1 and saved["wall_s"]["total"] >= 0 and set(saved["wall_s"]["rows"]) >= {"aprebot"}
    assert saved["wall_s"]["target"] == 75 * 60 and saved["targets"]["wall"]["met"] is None  # omni did not run
    assert saved["figures"] == ["fig_direction_asr.png", "fig_tnl.png", "fig_dmin.png"]
    table1 = (out / "table1.md").read_text()
    assert "75 % [30, 95] (paper 78.7 ± 8.1) | 2/2 (100 %) | 3/3 (100 %) |" in table1
    assert "forked the FULL SYSTEM's own trials" in table1 and "| APREBot (ours) | 3/4 (75 %) |" in table1
    assert "| APREBot (ours) (`aprebot`) vs Raycast (`raycast`) | 4 | 1 | 2 | 0 | +2 | 0.500 | not separated |" \
        in (out / "paired.md").read_text()
    assert ours["run_wall_s"] > 0 and json.loads((out / "aprebot" / "wall.json").read_text())["trials_run"] == 4

    # resume: everything is read, nothing runs, the same figures come out
    fake.clear()
    rc2, printed2, err2 = run_cli(*args)
    assert rc2 == 1 and fake == []
    assert _strip_times(json.loads(printed2)) == _strip_times(view)
    assert "(read, nothing to run)" in err2
    assert json.loads(printed2)["table1"]["aprebot"]["run_wall_s"] == ours["run_wall_s"]  # kept, not reset

    # the Markdown output names the row that did not run and the files
    rc3, text, _ = run_cli(*args[:-1])
    assert rc3 == 1 and fake == []
    assert "not run: MethodError" in text and "## Table II: ablations" in text and "## Paired comparisons" in text
    assert "## Dynamics of the simulated robot (2 trials each)" in text and "## Wall time" in text
    assert "ordering on ASR" in text and f"wrote {out}/" in text


@pytest.mark.integration
def test_only_runs_those_rows_and_reads_the_rest(run_cli, tmp_path, fake):
    out = tmp_path / "p"
    rc, printed, err = run_cli("paper", "--trials", 2, "--workers", 1, "--out", out, "--json",
                               "--only", "aprebot", "--only", "privileged")
    assert rc == 0  # omni was not asked for
    view = json.loads(printed)
    assert sorted({j["perception"] for j in fake}) == ["lidar+camera", "privileged"] and len(fake) == 4
    assert view["table1"]["raycast"]["status"] == "skipped" and view["table1"]["omni"]["status"] == "skipped"
    assert view["table2"]["full"]["status"] == "ok" and view["table2"]["full"]["asr"] == 1.0
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["aprebot", "privileged"]
    assert "[2/2]" in err and "[3/" not in err

    fake.clear()
    rc, printed, _ = run_cli("paper", "--trials", 2, "--workers", 1, "--out", out, "--json", "--only", "no_threat")
    view = json.loads(printed)
    assert rc == 0 and len(fake) == 2 and {j["tree"].rsplit("/", 1)[-1] for j in fake} == {"ablation_no_threat.yaml"}
    assert view["table1"]["aprebot"]["read_only"] is True and view["table1"]["aprebot"]["asr"] == 1.0
    assert view["table1"]["privileged"]["status"] == "ok" and view["table2"]["no_threat"]["status"] == "ok"
    assert view["ordering"]["ablations"]["below_full"] == {"no_prediction": None, "no_reorient": None,
                                                           "no_threat": False}


@pytest.mark.integration
def test_a_row_with_crashed_trials_is_flagged(run_cli, tmp_path, fake, monkeypatch):
    monkeypatch.setattr(campaign, "_run_one", crashing_trial)
    rc, printed, _ = run_cli("paper", "--trials", 4, "--workers", 1, "--out", tmp_path / "c", "--json",
                             "--only", "raycast")
    e = json.loads(printed)["table1"]["raycast"]
    assert rc == 1 and e["status"] == "ok" and e["errors"] == 1 and e["trials"] == 3
    assert e["flags"] == ["1 trial(s) crashed"]


@pytest.mark.integration
def test_faults_reuse_the_reference_and_flag_net_losses(run_cli, tmp_path, fake):
    out = tmp_path / "f"
    run_cli("paper", "--trials", 8, "--workers", 1, "--out", out, "--json", "--only", "aprebot", "--only", "fapp")
    fake.clear()
    rc, printed, err = run_cli("paper", "--trials", 8, "--workers", 1, "--out", out, "--json", "--only", "faults",
                               "--fault-trials", 8)
    assert rc == 0
    view = json.loads(printed)
    faults = view["faults"]
    assert "dynamics" not in view  # not asked for
    assert len(fake) == 2 * len(paper.FAULTS) * 8  # the references are the Table I campaigns' trials
    ours = faults["methods"]["aprebot"]
    assert ours["reference"]["asr"] == 0.75 and ours["reference"]["folder"] == str(out / "aprebot")
    lat = ours["faults"]["latency_s0.1"]  # wins 2 of 8 against 6 of 8 on the same trials
    assert lat["drop_pts"] == pytest.approx(50.0) and lat["net_trials"] == -4
    assert lat["p_value"] == pytest.approx(mcnemar_exact(0, 4)) and lat["over_goal"] is True
    assert ours["faults"]["all"]["over_goal"] is True
    noise = ours["faults"]["noise_scale2"]
    assert noise["drop_pts"] == 0.0 and noise["net_trials"] == 0 and noise["over_goal"] is False
    assert faults["methods"]["fapp"]["faults"]["latency_s0.1"]["net_trials"] == -4
    assert faults["methods"]["fapp"]["faults"]["latency_s0.1"]["over_goal"] is False  # the goal is APREBot's
    assert faults["goal_trials"] == 3 and faults["goal_met"] is False and faults["over_goal"] == ["latency_s0.1", "all"]
    assert view["targets"]["faults"] == {"goal_trials": 3, "met": False, "over_goal": ["latency_s0.1", "all"]}
    assert (out / "faults" / "aprebot-lidar_drop0.2" / "results.jsonl").is_file()
    assert "feasibility" not in json.loads((out / "faults" / "aprebot-all" / "campaign.json").read_text())
    md = (out / "faults.md").read_text()
    assert "latency_s=0.1" in md and "-50 pts, -4 trials net (p 0.125) **over the goal**" in md
    assert "loses at most 3 trials net under every fault: NOT met: latency_s0.1, all" in md
    assert "faults/aprebot-reference: 8/8 trials done (read, nothing to run)" in err
    assert (out / "aprebot" / "feasibility.jsonl").read_text().count("\n") == 8  # the reference kept it whole
    rows = list(csv.DictReader(io.StringIO((out / "faults.csv").read_text())))
    assert len(rows) == 2 * (len(paper.FAULTS) + 1) and {r["net_trials"] for r in rows if r["fault"] == "all"} == {"-4"}


@pytest.mark.integration
def test_dynamics_section_json_and_targets(run_cli, tmp_path, fake):
    out = tmp_path / "d"
    run_cli("paper", "--trials", 8, "--workers", 1, "--out", out, "--json", "--only", "aprebot", "--only", "fapp")
    fake.clear()
    rc, printed, err = run_cli("paper", "--trials", 8, "--workers", 1, "--out", out, "--json", "--only", "dynamics",
                               "--dynamics-trials", 8)
    assert rc == 0, err
    view = json.loads(printed)
    assert "faults" not in view
    dyn = view["dynamics"]
    assert list(dyn) == ["none", "friction=0.4", "friction=1.2", "payload_kg=3", "motor_strength=0.8",
                         "motor_strength=1.1", "action_delay_s=0.02", "action_delay_s=0.04", "camera_latency_s=0.14",
                         "odom_latency_s=0.045", "all"]
    assert len(fake) == 2 * 10 * 8 and {j["dynamics"] for j in fake} >= {d for _, d in paper.DYNAMICS[:-1]}
    none = dyn["none"]["aprebot"]
    assert (none["asr"], none["falls"], none["trials"]) == (0.75, 0, 8) and len(none["asr_ci"]) == 2
    assert "net_vs_none" not in none
    motor = dyn["motor_strength=0.8"]["aprebot"]  # wins 4 of 8 against 6 of 8
    assert (motor["asr"], motor["net_vs_none"], motor["falls"]) == (0.5, -2, 0)
    assert motor["p_vs_none"] == pytest.approx(mcnemar_exact(0, 2))
    assert dyn["payload_kg=3"]["aprebot"]["falls"] == 2 and dyn["payload_kg=3"]["aprebot"]["net_vs_none"] == 0
    assert dyn["friction=0.4"]["fapp"]["net_vs_none"] == 0
    goal = view["targets"]["dynamics"]
    assert goal["per"]["motor_strength=0.8"] == {"net": -2, "falls": 0, "met": True,
                                                 "verdict": "met (-2 trials net, 0 fall(s))"}
    assert goal["per"]["payload_kg=3"]["met"] is False and goal["per"]["all"]["met"] is False
    assert goal["met"] is False and goal["failing"] == ["payload_kg=3", "all"]
    assert "dynamics/aprebot-none: 8/8 trials done (read, nothing to run)" in err
    md = (out / "dynamics.md").read_text()
    assert "| `motor_strength=0.8` | 50 % [22, 78], 0 fall(s), -2 trials net (p 0.500)" in md
    assert "NOT met (+0 trials net, 2 fall(s))" in md and "every perturbation: NOT met: payload_kg=3, all" in md


def test_dynamics_goal_on_scripted_entries():
    def e(net, falls, status="ok"):
        return {"status": status, "net_vs_none": net, "falls": falls}

    block = {"none": {"aprebot": e(None, 0)}, "friction=0.4": {"aprebot": e(-3, 1)},
             "payload_kg=3": {"aprebot": e(-4, 0)}, "all": {"aprebot": e(None, None, "not run")}}
    goal = paper.dynamics_goal(block, 36)
    assert goal["per"]["friction=0.4"]["met"] is True  # at the limit: -3 trials, 1 fall
    assert goal["per"]["payload_kg=3"]["met"] is False and goal["per"]["all"]["met"] is None
    assert goal["met"] is False and goal["failing"] == ["payload_kg=3"]
    del block["payload_kg=3"]
    assert paper.dynamics_goal(block, 36)["met"] is None  # a campaign did not run: not checked
    del block["all"]
    assert paper.dynamics_goal(block, 36)["met"] is True


@pytest.mark.parametrize("argv, words", [
    (["--trials", 0], "--trials must be >= 1"),
    (["--seed", -1], "--seed must be >= 0"),
    (["--workers", 0], "--workers must be >= 1"),
    (["--fault-trials", 0], "--fault-trials must be >= 1"),
    (["--dynamics-trials", 0], "--dynamics-trials must be >= 1"),
    (["--only", "bogus"], "--only bogus: no such row"),
    (["--suite", "nope"], "unknown suite"),
])
def test_bad_arguments_are_one_line_exit_2(run_cli, tmp_path, argv, words):
    rc, out, err = run_cli("paper", "--out", tmp_path / "bad", *argv)
    assert rc == 2 and out == "" and words in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()


def test_cli_defaults_and_sections():
    from aprebot.cli.main import _parser

    args = _parser().parse_args(["paper"])
    assert (args.trials, args.fault_trials, args.dynamics_trials, args.only) == (100, 36, 36, [])
    assert not hasattr(args, "faults")  # everything runs by default: --only picks
    args = _parser().parse_args(["paper", "--only", "dynamics", "--only", "faults"])
    assert args.only == ["dynamics", "faults"]
    assert paper.row_names()[-2:] == ("faults", "dynamics")
    opts = paper.PaperOptions()
    assert (opts.trials, opts.fault_trials, opts.dynamics_trials) == (100, 36, 36)
    assert paper._selected(opts)[1:] == (True, True)
    assert paper._selected(paper.PaperOptions(only=("dynamics",))) == (set(), False, True)
