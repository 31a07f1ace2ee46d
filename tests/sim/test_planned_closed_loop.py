"""Closed loop in the simulator: the planned reflex (the default) against a rear ball with the
oracle's perception — it commits a motion by its predicted clearance, logs the plan every
engaged tick, and the ball misses. Seed 2001 is outside the campaigns' seeds (1000+, 3000+)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial

TREE = Path(__file__).resolve().parents[2] / "trees" / "aprebot.yaml"


@pytest.mark.integration
def test_the_planned_reflex_commits_by_clearance_and_the_rear_ball_misses(tmp_path, cfg):
    assert cfg.reflex.policy == "planned"
    trial = load_trial("rear_ball", None, 2001)
    metrics = run_trial(trial, cfg, TrialOptions(tree=str(TREE), perception="privileged", out_dir=str(tmp_path),
                                                 plot=False))
    assert metrics["success"] and not metrics["collision"] and not metrics["fell"]
    plans = [json.loads(line)["decision"].get("reflex_plan") for line in open(tmp_path / "log.jsonl")]
    plans = [p for p in plans if p]
    commits = [p for p in plans if p["mode"] in ("commit", "walk")]
    assert commits, "the planner never committed a motion"
    first = commits[0]
    # the choice is the best predicted clearance, or within plan_tie_m of it (then the least energy)
    assert first["clear_m"] >= max(first["candidates"].values()) - cfg.reflex.plan_tie_m - 1e-9
    assert first["carry_on_m"] < 0.08  # it commits only when carrying on would not clear by the margin
    # every engaged tick says what the planner saw: a mode, and the clearances when it planned
    assert all("mode" in p for p in plans)
    assert any(p.get("candidates") for p in plans)
