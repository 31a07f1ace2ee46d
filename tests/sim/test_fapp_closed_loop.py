"""``--method fapp`` in the closed loop: a person walks at the robot from in front (scenario
``front_human``, seed 0) and the FAPP baseline, on the simulated MID-360 alone, must track them
and trigger its sidestep before they reach it. The trial is cut short once the person has passed
(seed 0: trigger ~2.7 s, closest approach ~3.5 s)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial

REPO = Path(__file__).resolve().parents[2]
TREE = REPO / "trees" / "aprebot.yaml"  # unused by a baseline, but a trial names one
DURATION_S = 5.0


@pytest.mark.integration
def test_fapp_triggers_on_a_person_walking_at_the_robot(cfg):
    trial = dataclasses.replace(load_trial("front_human", None, 0), duration_s=DURATION_S)
    metrics = run_trial(trial, cfg, TrialOptions(tree=str(TREE), method="fapp", perception=None,
                                                 out_dir=None))
    assert metrics["method"] == "fapp" and metrics["perception"] == "lidar-raw"
    assert metrics["ticks"] == round(DURATION_S * 50)
    assert metrics["lidar_frames_used"] > 0.8 * DURATION_S * cfg.lidar.rate_hz
    assert metrics["fapp_tracks_born"] >= 1 and metrics["fapp_engagements"] >= 1
    assert metrics["t_trig_s"] is not None
    assert metrics["t_trig_s"] < metrics["t_closest_s"]  # it reacted before the person was nearest
