"""``--perception lidar`` in the closed loop: a person walks at the robot from its rear blind zone
(scenario ``rear_human``, seed 0) and the simulated MID-360 → Alg. 1 pipeline alone (no oracle,
no camera tracks) must find them while they are still behind the robot, and the tree must react
on that track; so must a person walking at it from behind at 0.3 m/s, whom the 0.5 s motion test
alone cannot tell from clutter; and the static clutter of ``clutter_walk``, seen by a robot
standing still, must never become a reported track."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial
from aprebot.config import load_config
from aprebot.core.messages import Decision
from aprebot.robot.mission import run_mission
from aprebot.perception.base import PerceptionSource
from aprebot.perception.modes import build_perception
from aprebot_sim.backend import SimRobot
from aprebot_sim.actors.obstacles import Human, Static
from aprebot_sim.scenarios.catalog import RobotStart, Trial

REPO = Path(__file__).resolve().parents[2]
TREE = REPO / "trees" / "aprebot.yaml"
DURATION_S = 5.0  # the person (4 m behind, 1.3 m/s from 0.5 s) reaches the robot at ~3.6 s
MATCH_M = 0.5     # a LiDAR track this close (xy) to the person's true centre is the person


class Recorder(PerceptionSource):
    """Passes the LiDAR mode's output through unchanged and keeps each tick's tracks (positions
    included, which the run log leaves out)."""

    def __init__(self, inner: PerceptionSource):
        self.inner = inner
        self.name, self.needs_lidar, self.needs_camera = inner.name, inner.needs_lidar, inner.needs_camera
        self.ticks: list[tuple[float, list[int], np.ndarray]] = []

    def update(self, t_s, odometry, lidar, rgbd):
        out = self.inner.update(t_s, odometry, lidar, rgbd)
        self.ticks.append((float(t_s), out.lidar.ids.tolist(), out.lidar.p.copy()))
        return out

    def stats(self) -> dict:
        return self.inner.stats()


@pytest.fixture(scope="module")
def rear_run(tmp_path_factory):
    # the LiDAR mode's own states: with the short-horizon predictor on (the default) the tap would
    # see every track predicted ahead by prediction.latency_s (0.5 m at the person's 1.3 m/s)
    config = load_config(sets=["prediction.enabled=false"])
    trial = dataclasses.replace(load_trial("rear_human", None, 0, 0), duration_s=DURATION_S)
    assert trial.direction == "rear"
    return (trial, *_run_lidar(trial, config, tmp_path_factory.mktemp("rear_human_lidar")))


def _run_lidar(trial, config, out):
    """(metrics, log rows, the LiDAR source's ticks) of ``trial`` run with ``--perception lidar``."""
    taps: list[Recorder] = []

    def tap(source, robot):
        taps.append(Recorder(source))
        return taps[-1]

    metrics = run_trial(trial, config, TrialOptions(tree=str(TREE), perception="lidar", out_dir=str(out),
                                                    plot=False, perception_tap=tap))
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert len(taps) == 1 and len(taps[0].ticks) == len(rows)
    return metrics, rows, taps[0].ticks


def person_bearing_deg(row: dict, index: int) -> float:
    """Bearing of obstacle ``index`` from the robot's true heading at a logged tick (deg, ±180)."""
    tr = row["truth"]
    p, o = tr["robot_p"], tr["obstacle_p"][index]
    return math.degrees(math.remainder(math.atan2(o[1] - p[1], o[0] - p[0]) - tr["robot_yaw"], 2 * math.pi))


def person_track(rows, ticks, index: int) -> tuple[int, int]:
    """(tick, id) of the first reported LiDAR track within MATCH_M of the true person."""
    for k, ((t, ids, p), row) in enumerate(zip(ticks, rows)):
        assert t == pytest.approx(row["t"], abs=1e-3)
        o = np.asarray(row["truth"]["obstacle_p"][index])
        for i, pi in zip(ids, p):
            if math.hypot(pi[0] - o[0], pi[1] - o[1]) < MATCH_M:
                return k, int(i)
    raise AssertionError("no LiDAR track ever came near the person")


@pytest.mark.integration
def test_lidar_only_run_uses_its_own_frames_and_no_camera_tracks(rear_run):
    trial, metrics, rows, _ = rear_run
    assert metrics["perception"] == "lidar" and metrics["end"] == "duration"
    n_ticks = round(DURATION_S / 0.02)
    assert metrics["ticks"] == len(rows) == n_ticks
    assert metrics["lidar_frames_used"] == metrics["lidar_frames"] > 0  # every simulated frame was usable
    assert not metrics.get("lidar_frames_bad") and not metrics.get("perception_errors")
    assert all(row["tracks"]["camera"] == [] for row in rows)  # T^C = 0 in this mode
    assert not metrics["fell"]


@pytest.mark.integration
def test_the_person_is_tracked_while_still_behind_the_robot(rear_run):
    trial, _, rows, ticks = rear_run
    index = [o.id for o in trial.obstacles].index(trial.primary_id)
    k0, track_id = person_track(rows, ticks, index)
    assert abs(person_bearing_deg(rows[k0], index)) > 120, "first seen only once in front"
    # what the tree saw: the id is in the perception output while the person is behind
    behind = [k for k, row in enumerate(rows) if abs(person_bearing_deg(row, index)) > 120]
    assert any(track_id in rows[k]["tracks"]["lidar"] for k in behind)
    # and it stays on the person during the approach (until within 1 m, where the robot dodges)
    near, on = 0, 0
    for (t, ids, p), row in zip(ticks[k0:], rows[k0:]):
        o, r = np.asarray(row["truth"]["obstacle_p"][index]), np.asarray(row["truth"]["robot_p"])
        if math.hypot(o[0] - r[0], o[1] - r[1]) < 1.0:
            break
        near += 1
        if track_id in ids:
            pi = p[ids.index(track_id)]
            on += math.hypot(pi[0] - o[0], pi[1] - o[1]) < MATCH_M
    assert near > 50 and on >= 0.9 * near, f"on the person {on} of {near} ticks"


@pytest.mark.integration
def test_the_tree_reacts_on_the_lidar_track(rear_run):
    trial, metrics, rows, ticks = rear_run
    index = [o.id for o in trial.obstacles].index(trial.primary_id)
    k0, track_id = person_track(rows, ticks, index)
    reacting = [k for k, row in enumerate(rows) if row["decision"]["behaviour"] in ("reorient", "retreat", "reflex")]
    assert reacting, "the tree never reacted"
    k1 = reacting[0]
    # its first reaction is on the person's track (not on a phantom), once that track exists
    assert k1 >= k0 and rows[k1]["decision"]["target_id"] == track_id, rows[k1]["decision"]
    assert track_id in rows[k1]["tracks"]["lidar"]
    assert "reorient" in {rows[k]["decision"]["behaviour"] for k in reacting}  # the camera cannot see behind
    assert metrics["t_trig_s"] is not None


SLOW_M_S = 0.3  # a slow rear walker
SLOW_START_M = 4.4  # straight behind the robot; within 4 m once it has walked 0.4 m


@pytest.fixture(scope="module")
def slow_rear_run(tmp_path_factory):
    """A person 4.4 m straight behind the robot walks at it at 0.3 m/s from 0.5 s (within 4 m at
    ~2 s), 5.5 s in all."""
    config = load_config(sets=["prediction.enabled=false"])
    person = Human(id=1, role="threat", start_s=0.5, start_xy_m=(-SLOW_START_M, 0.1), aim_xy_m=(0.0, 0.1),
                   speed_m_s=SLOW_M_S)
    trial = Trial("slow_rear", 0, 5.5, RobotStart(0.0, 0.0, 0.0), [person], 1, "rear", math.pi, {1: {}})
    return (trial, *_run_lidar(trial, config, tmp_path_factory.mktemp("slow_rear_lidar")))


@pytest.mark.integration
def test_a_slow_walker_from_behind_is_tracked_and_the_robot_turns_to_it(slow_rear_run):
    """Without slow-mover tracking the tree stays in scan for 20 s and the person walks into the robot."""
    trial, metrics, rows, ticks = slow_rear_run
    assert metrics["end"] == "duration" and not metrics["fell"]
    dist = [math.hypot(o[0] - r[0], o[1] - r[1]) for o, r in
            ((row["truth"]["obstacle_p"][0], row["truth"]["robot_p"]) for row in rows)]
    near_t = next(row["t"] for row, d in zip(rows, dist) if d <= 4.0)
    k0, track_id = person_track(rows, ticks, 0)
    assert abs(person_bearing_deg(rows[k0], 0)) > 120, "first seen only once in front"
    assert ticks[k0][0] <= near_t + 1.5, f"tracked at {ticks[k0][0]:.2f} s, within 4 m at {near_t:.2f} s"
    # never dropped from then on
    missing = [round(t, 2) for t, ids, _ in ticks[k0:] if track_id not in ids]
    assert not missing, f"dropped at {missing[:5]} ({len(missing)} ticks)"
    # the tree reacted on it, and the robot turned toward the person (it stood facing away)
    reacting = [k for k, row in enumerate(rows) if row["decision"]["behaviour"] in ("reorient", "retreat", "reflex")]
    assert reacting and reacting[0] >= k0 and rows[reacting[0]]["decision"]["target_id"] == track_id
    assert abs(person_bearing_deg(rows[-1], 0)) < abs(person_bearing_deg(rows[k0], 0)) - 20.0


class Frozen:
    """A controller that never moves the robot (so nothing but the obstacles could move)."""

    def step(self, frame):
        return Decision.hold_still(frame.t)


@pytest.mark.integration
def test_static_clutter_seen_by_the_simulated_lidar_is_never_reported(cfg):
    """``clutter_walk``'s wall and boxes (seed 0) without its person, the robot standing still:
    the simulated MID-360 sees them every frame, and none may become a reported track (the
    scenario's own promise: "the boxes must not become tracks")."""
    clutter = [o for o in load_trial("clutter_walk", None, 0, 0).obstacles if isinstance(o, Static)]
    assert len(clutter) >= 3
    trial = Trial("static_clutter", 0, 4.0, RobotStart(0.0, 0.0, 0.0), clutter, clutter[0].id, "front", 0.0,
                  {o.id: {} for o in clutter})
    with SimRobot(trial, cfg) as robot:
        perception = build_perception("lidar", cfg, robot.rig)
        robot.enable_sensors(lidar=True, camera=False)
        recorder = Recorder(perception)
        result = run_mission(robot, recorder, Frozen(), trial.duration_s, truth=robot)
    assert result.end == "duration"
    reported = [(round(t, 2), ids, np.round(p[:, :2], 2).tolist()) for t, ids, p in recorder.ticks if ids]
    assert not reported, f"static clutter reported on {len(reported)} ticks, first {reported[:3]}"
    stats = perception.stats()
    assert stats["lidar_frames_used"] > 0 and stats["tracks_confirmed"] >= 1  # seen and tracked, then dropped
