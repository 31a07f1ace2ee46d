"""A person who stops near the robot and then lunges, in the closed loop with the real
LiDAR perception (``--perception lidar``: MID-360 → Alg. 1 → predictor → tree; no oracle):

- through the pause the person keeps one track id and a threat > 0 (Eq. 1's proximity prior sees
  them: the static map and the motion filter do not swallow them), and stays the target when close;
- the robot settles during the pause: it stands off (at least ``retreat.standoff_m`` away) and holds
  still instead of retreating without end;
- the lunge that follows is evaded (the trial succeeds: no contact, no fall, recovered).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from aprebot.eval.missions.trial import TrialOptions, run_trial
from aprebot_sim.scenarios.catalog import load_scenario

REPO = Path(__file__).resolve().parents[2]
TREE = REPO / "trees" / "aprebot.yaml"
LUNGE_FROM_3M = REPO / "tests" / "data" / "scenarios" / "lunge_from_3m.yaml"


def _run(config, scenario, seed: int, tmp_path: Path):
    trial = load_scenario(scenario).sample(seed)
    metrics = run_trial(trial, config, TrialOptions(tree=str(TREE), perception="lidar", out_dir=str(tmp_path),
                                                    plot=False))
    rows = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    return trial, metrics, rows


def _pause_ticks(rows, obstacle: int) -> list[int]:
    """Ticks at which the person stands (their true position did not move since the last tick),
    after they set off."""
    p = [r["truth"]["obstacle_p"][obstacle] for r in rows]
    moved = [k for k in range(1, len(rows)) if math.dist(p[k][:2], p[k - 1][:2]) > 1e-4]
    first = moved[0]
    return [k for k in range(first, len(rows)) if math.dist(p[k][:2], p[k - 1][:2]) <= 1e-4
            and k < moved[-1]]


@pytest.mark.integration
@pytest.mark.parametrize("scenario, seed", [("pause_and_lunge", 1), (str(LUNGE_FROM_3M), 0)],
                         ids=["pause_and_lunge-s1", "lunge_from_3m-s0"])
def test_a_person_who_pauses_stays_the_target_the_robot_settles_and_the_lunge_is_evaded(scenario, seed, tmp_path, cfg):
    trial, metrics, rows = _run(cfg, scenario, seed, tmp_path)
    pause = _pause_ticks(rows, trial.primary_id - 1)
    assert len(pause) * 0.02 >= 1.9, "the scenario's person must stand for about 2 s or more"
    # the LiDAR still reports them under the one id they had when they stopped, and T^L_max > 0
    # all along (Eq. 1's proximity prior sees a still person); whenever the tree has a target
    # it is that track (a person standing 3 m off may fall under the engage threshold)
    (person,) = set(rows[pause[0]]["tracks"]["lidar"])
    assert all(person in rows[k]["tracks"]["lidar"] for k in pause)
    assert min(rows[k]["decision"]["threat_lidar"] for k in pause) > 0.0
    assert {rows[k]["decision"]["target_id"] for k in pause} <= {person, None}
    # in the second half of the pause the robot stands off and holds (no retreat without end)
    settled = pause[len(pause) // 2:]
    for k in settled:
        r = rows[k]
        gap = math.dist(r["truth"]["robot_p"][:2], r["truth"]["obstacle_p"][trial.primary_id - 1][:2])
        assert gap >= cfg.retreat.standoff_m - 0.1, (r["t"], gap)
        assert math.hypot(*r["decision"]["v_cmd"]) < 0.05, (r["t"], r["decision"])
        assert math.hypot(*r["odom"]["v"][:2]) < 0.2, (r["t"], r["odom"])
    # ... and the lunge that follows is evaded
    assert metrics["success"], metrics
    assert metrics["clearance_m"] > 0.0
