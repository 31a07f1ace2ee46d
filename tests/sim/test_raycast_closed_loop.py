"""``--method raycast`` in the closed loop: a person walks at the standing robot from the front
(scenario ``front_human``, seed 0: 4.0 m ahead, 1.3 m/s from 0.5 s) and the Raycast baseline, on
the simulated MID-360's raw points alone, must back the robot away once the person is within
its 2.4 m radius."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial
from aprebot.perception.base import PerceptionSource

REPO = Path(__file__).resolve().parents[2]
TREE = REPO / "trees" / "aprebot.yaml"  # unused by a baseline, but TrialOptions names one
DURATION_S = 5.0  # the person enters the 2.4 m radius at ~2 s; by 5 s the robot has backed off


class OdometryTap(PerceptionSource):
    """Passes the baseline's perception through unchanged and keeps each tick's odometry position
    (W, m) and the baseline's command."""

    def __init__(self, inner):
        self.inner = inner
        self.name, self.needs_lidar, self.needs_camera = inner.name, inner.needs_lidar, inner.needs_camera
        self.p: list[np.ndarray] = []

    def update(self, t_s, odometry, lidar, rgbd):
        self.p.append(np.asarray(odometry.p, dtype=float).copy())
        return self.inner.update(t_s, odometry, lidar, rgbd)

    def stats(self) -> dict:
        return self.inner.stats()


@pytest.mark.integration
def test_raycast_backs_away_from_a_person_walking_at_it(cfg):
    trial = dataclasses.replace(load_trial("front_human", None, 0), duration_s=DURATION_S)
    assert trial.direction == "front"
    taps: list[OdometryTap] = []

    def tap(source, robot):
        taps.append(OdometryTap(source))
        return taps[-1]

    options = TrialOptions(tree=str(TREE), method="raycast", perception=None, out_dir=None,
                           perception_tap=tap)
    metrics = run_trial(trial, cfg, options)
    assert metrics["method"] == "raycast" and metrics["perception"] == "lidar-raw"
    assert metrics["end"] == "duration" and not metrics["fell"]
    assert metrics["lidar_frames_used"] > 0.5 * DURATION_S * cfg.lidar.rate_hz  # it read the raw frames
    assert metrics["t_trig_s"] is not None and 1.0 < metrics["t_trig_s"] < 3.5  # it reacted, not at once
    p = np.array(taps[0].p)
    assert np.allclose(p[:10, :2], p[0, :2], atol=0.1)  # standing still while nobody is near
    moved = p[-1, :2] - p[0, :2]
    assert np.hypot(*moved) > 0.5 and moved[0] < -0.3  # it backed away from the person in front
