"""The dodgeability oracle (aprebot_sim.oracle.feasibility, ``aprebot eval --feasibility``): when each
kind of threat forks, snapshots that replay to the bit, a ball that standing still does not
survive but a step does, a trial whose figures do not depend on the oracle, the delays' parsing,
the rows' check, the campaign's files and the summary."""

from __future__ import annotations

import io
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from aprebot.cli.main import main
from aprebot.cli.missions import parse_delays
from aprebot.cli.common import UsageError
from aprebot.eval.missions.campaign import CampaignError, check_trial_row
from aprebot.eval.missions.metrics import format_feasibility, summarize, summarize_feasibility
from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial
from aprebot_sim.oracle import feasibility as F
from aprebot_sim.actors.obstacles import Ball, Human, Static, Stick

from testkit import DEFAULT_TREE


# ---------------------------------------------------------------- when a threat forks


def test_scripted_onsets_per_obstacle_kind():
    ball = Ball(id=1, start_m=(4, 0, 1.2), aim_m=(0, 0, 0.3), speed_m_s=5.0, start_s=1.37)
    stick = Stick(id=1, start_xy_m=(1.5, 0), aim_xy_m=(0, 0), height_m=0.3, speed_m_s=2.0, start_s=1.2)
    accel = Human(id=1, start_xy_m=(5, 0), aim_xy_m=(0, 0), speed_m_s=0.8, start_s=0.5, accel_s=3.1,
                  speed2_m_s=2.5)
    pause = Human(id=1, start_xy_m=(5, 0), aim_xy_m=(0, 0), speed_m_s=0.9, start_s=0.5, pause_at_m=3.0,
                  pause_s=2.0, resume_speed_m_s=2.0)
    steady = Human(id=1, start_xy_m=(5, 0), aim_xy_m=(0, 0), speed_m_s=1.0)
    assert F.fixed_onset(ball, 6.0) == F.Onset(1.37, "release")
    assert F.fixed_onset(stick, 6.0) == F.Onset(1.2, "poke")
    assert F.fixed_onset(accel, 12.0) == F.Onset(3.1, "acceleration")
    assert F.fixed_onset(pause, 16.0) == F.Onset(pause.pause_window_s[1], "pause_end")
    # a pause or a speed-up past the trial's end is no onset: the walker is steady within it
    assert F.fixed_onset(pause, pause.pause_window_s[1] - 0.1) is None
    assert F.fixed_onset(accel, 3.0) is None
    assert F.fixed_onset(steady, 14.0) is None
    assert F.fixed_onset(Static(id=1, center_m=(1, 0, 0.5), size_m=(1, 1, 1)), 6.0) is None


@pytest.mark.parametrize("scenario, rule", [("thrown_ball_any", "release"), ("rear_ball", "release"),
                                            ("stick_leg", "poke"), ("stick_body", "poke"),
                                            ("accelerating_human", "acceleration"),
                                            ("pause_and_lunge", "pause_end"), ("front_human", None)])
def test_generated_trials_fork_by_their_primarys_kind(scenario, rule):
    for seed in range(3):
        trial = load_trial(scenario, None, seed)
        onset = F.fixed_onset(trial.primary, trial.duration_s)
        assert (onset and onset.rule) == rule, (scenario, seed)
        if onset is not None:
            assert 0.0 <= onset.t_s < trial.duration_s


def test_ttc_is_the_surface_distance_over_the_persons_own_closing_speed():
    h = Human(id=1, start_xy_m=(5, 0), aim_xy_m=(0, 0), speed_m_s=1.0, start_s=0.0, ramp_s=0.0)
    base = np.array([0.0, 0.0, 0.3])
    assert F.ttc_s(h, 1.0, base) == pytest.approx((4.0 - 0.25) / 1.0)
    assert F.ttc_s(h, 0.5, base) == pytest.approx(4.25)  # ramp 0: full speed once it starts
    assert F.ttc_s(h, 0.0, base) == math.inf  # still standing: not closing in
    away = Human(id=1, start_xy_m=(1, 0), aim_xy_m=(5, 0), speed_m_s=1.0)
    assert F.ttc_s(away, 1.0, base) == math.inf


class _FakeRobot(SimpleNamespace):
    def true_base_position(self):
        return np.array([0.0, 0.0, 0.3])


def _tap(monkeypatch, obstacle, duration_s, delays=(0.0, 0.1, 0.2)):
    monkeypatch.setattr(F.Snapshot, "capture", classmethod(lambda cls, robot, command=None, skill=None: robot.t))
    robot = _FakeRobot(primary_index=0, obstacles=[obstacle], control_period_s=0.02, t=0.0,
                       skills=SimpleNamespace(plan=None), loco=SimpleNamespace(command=np.zeros(3)))
    tap = F.ForkTap(robot, SimpleNamespace(duration_s=duration_s), delays)
    for k in range(int(round(duration_s / 0.02))):
        robot.t = round(0.02 * k, 10)
        tap.on_mission_tick(SimpleNamespace(t_s=robot.t, started=None, command=None, skill_before=False))
    assert tap.error is None
    return tap


def test_a_steady_walker_forks_the_tick_its_ttc_drops_below_2_s(monkeypatch):
    h = Human(id=1, start_xy_m=(5, 0), aim_xy_m=(0, 0), speed_m_s=1.0, start_s=0.5, ramp_s=0.0)
    tap = _tap(monkeypatch, h, 8.0)
    # surface at 2 m from the base when the walker has covered 2.75 m: t = 0.5 + 2.75 = 3.25 s
    assert tap.onset.rule == "ttc" and tap.onset.threat
    assert tap.onset.t_s == pytest.approx(3.26, abs=0.011)
    snaps = {d: tap.snapshots[("ttc", d)] for d in (0.0, 0.1, 0.2)}
    assert [round(snaps[d] - tap.onset.t_s, 6) for d in (0.0, 0.1, 0.2)] == [0.0, 0.1, 0.2]


def test_a_walker_that_stops_short_is_no_threat_forked_2_s_before_its_closest_approach(monkeypatch):
    h = Human(id=1, start_xy_m=(4.5, 0), aim_xy_m=(0, 0), speed_m_s=0.3, start_s=0.5, pause_at_m=3.0,
              pause_s=30.0)
    tap = _tap(monkeypatch, h, 20.0)
    assert tap.ttc is None
    onset = tap.onset
    assert onset.rule == "closest_approach-2s" and onset.threat is False
    stop = h.pause_window_s[0]  # where it stands: its closest approach (the first moment counts)
    assert onset.t_s == pytest.approx(stop - 2.0, abs=0.15)  # within 1 mm of standing
    assert tap.snapshots[("closest_approach-2s", 0.1)] == pytest.approx(onset.t_s + 0.1, abs=0.021)


def test_scripted_onsets_snapshot_at_the_first_tick_at_or_after_onset_plus_delay(monkeypatch):
    ball = Ball(id=1, start_m=(4, 0, 1.2), aim_m=(0, 0, 0.3), speed_m_s=5.0, start_s=1.37)
    tap = _tap(monkeypatch, ball, 6.0)
    assert [tap.snapshots[("release", d)] for d in (0.0, 0.1, 0.2)] == pytest.approx([1.38, 1.48, 1.58])
    late = _tap(monkeypatch, ball, 1.5)  # the trial ends before the later forks: none taken
    assert set(late.snapshots) == {("release", 0.0), ("release", 0.1)}


def test_the_controllers_response_is_named_as_a_reference_motion_is():
    pset = F.reference_set("ref-v1")
    skills = [(0.5, "crouch", 1.0, 1.0), (2.1, "hop", -1.0, 0.6), (2.9, "jump", 1.0, 1.0)]
    walking_back = [(2.0 + 0.02 * k, -0.6, -0.5) for k in range(40)]
    assert F.response_family(skills, walking_back, 2.4, pset) == (
        "hop_right", {"t_s": 2.1, "skill": "hop", "direction": -1.0, "intensity": 0.6})
    assert F.response_family([], walking_back, 2.4, pset) == ("walk_rear_right", None)
    assert F.response_family([], [(2.4, 0.1, 0.05)], 2.4, pset) == ("stand", None)
    prims = {p.name: p for p in pset.primitives}
    assert [F.primitive_family(prims[n]) for n in ("hop_left_i1_t0.1", "backoff_i0.6_t0", "walk_left", "stand")] \
        == ["hop_left", "backoff", "walk_left", "stand"]
    row = {"dodgeable": True, "by_family": ["hop_right", "walk_left"]}
    assert [F.outcome(row, c, False) for c in ("hop_right", "walk_rear", "stand")] == \
        ["execution", "wrong_choice", "wrong_choice"]
    assert F.outcome(row, "stand", True) == "won"
    assert F.outcome({"dodgeable": False, "by": []}, "hop_right", False) == "not_dodgeable"


# ---------------------------------------------------------------- snapshots and rollouts


@pytest.fixture(scope="module")
def ball_robot(cfg):
    """A front ball (thrown_ball_any seed 1) with the robot standing until the release: standing
    on is hit, a step to the left is not."""
    import aprebot_sim.backend as backend

    trial = load_trial("thrown_ball_any", None, 1)
    robot = backend.SimRobot(trial, cfg)
    ball = robot.obstacles[robot.primary_index]
    while robot.world.t_s < ball.start_s - 1e-9:
        robot.loco.update(robot.world.data)
        robot.world.step_tick()
    yield trial, robot, F.Snapshot.capture(robot)
    robot.close()


def _base_trace(robot, ticks, skill_plan=None, at=5):
    rows = []
    for k in range(ticks):
        if k == at and skill_plan is not None:
            robot.skills.start_plan(skill_plan, robot.world.t_s)
        robot.skills.drive(robot.world.data, robot.world.t_s, robot.loco, (0.3, 0.0, 0.0))
        robot.world.step_tick()
        rows.append(robot.world.data.qpos[:7].copy())
    return np.array(rows)


def test_restoring_a_snapshot_replays_the_same_trajectory(ball_robot):
    _, robot, snap = ball_robot
    plan = next(p for p in F.reference_set("ref-v1").primitives if p.kind == "skill").plan
    robot.loco.set_command(0.4, 0.1, 0.0)
    first = _base_trace(robot, 40, plan)
    contacts, t_end = robot.world.contact_since.copy(), robot.world.t_s
    snap.restore(robot)
    robot.loco.set_command(0.4, 0.1, 0.0)
    again = _base_trace(robot, 40, plan)
    assert np.max(np.abs(first - again)) < 1e-9
    assert robot.world.t_s == t_end and np.array_equal(robot.world.contact_since, contacts)
    assert np.max(np.abs(first[-1, :2] - first[0, :2])) > 0.05  # it did move
    snap.restore(robot)


def test_a_ball_that_hits_the_standing_robot_is_dodged_by_a_step_aside(ball_robot):
    trial, robot, snap = ball_robot
    prims = {p.name: p for p in F.reference_set("ref-v1").primitives}
    ball = robot.obstacles[robot.primary_index]
    base = snap.data.xpos[robot.go2.base_body_id]
    t_pass = F.closest_approach_s(ball, base, snap.t_s, trial.duration_s, 0.02) + F.TAIL_S
    out = {n: F.rollout(robot, snap, prims[n], robot.primary_index, t_pass, trial.duration_s)
           for n in ("stand", "walk_left", "hop_left_i1_t0")}
    assert out["stand"].hit and out["stand"].clearance_m == 0.0
    assert out["walk_left"].dodged and out["walk_left"].clearance_m > 0.3
    assert out["hop_left_i1_t0"].dodged
    # from the same snapshot, the same primitive gives the same result
    again = F.rollout(robot, snap, prims["walk_left"], robot.primary_index, t_pass, trial.duration_s)
    assert again == out["walk_left"]
    snap.restore(robot)


def test_a_rollout_on_a_robot_with_its_lidar_leaves_the_scan_clock_alone(cfg):
    """With the MID-360 firing every substep (``--perception lidar``), a rollout from a snapshot
    taken before the scan's newest point casts no rays (it would go back in time), and the LiDAR
    fires again afterwards."""
    import aprebot_sim.backend as backend

    trial = load_trial("thrown_ball_any", None, 1)
    robot = backend.SimRobot(trial, cfg)
    try:
        robot.enable_sensors(lidar=True, camera=False)
        hook = robot.world.substep_hook
        ball = robot.obstacles[robot.primary_index]
        while robot.world.t_s < ball.start_s - 1e-9:
            robot.loco.update(robot.world.data)
            robot.world.step_tick()
        snap = F.Snapshot.capture(robot)
        for _ in range(10):  # the LiDAR scans on past the snapshot
            robot.wait_tick()
        assert robot.lidar() is not None
        stand = next(p for p in F.reference_set("ref-v2").primitives if p.kind == "stand")
        out = F.rollout(robot, snap, stand, robot.primary_index, snap.t_s + 0.5, trial.duration_s)
        assert out.ticks >= 20 and robot.world.substep_hook is hook
        for _ in range(5):  # on from where the rollout ended, past the scan's newest point
            robot.wait_tick()
        assert robot.lidar() is not None  # the scan goes on
    finally:
        robot.close()


@pytest.mark.integration
def test_the_trials_figures_are_the_same_with_and_without_the_oracle(cfg):
    trial = load_trial("thrown_ball_any", None, 1)
    base = dict(tree=str(DEFAULT_TREE), perception="privileged", plot=False, log_ticks=False)
    plain = run_trial(trial, cfg, TrialOptions(**base))
    with_oracle = run_trial(trial, cfg, TrialOptions(**base, feasibility=(0.0,)))
    feas = with_oracle.pop("feasibility")
    plain.pop("rtf"), with_oracle.pop("rtf")  # wall-clock speed
    assert with_oracle == plain
    assert feas["primitives"] == "ref-v2" and len(feas["set_sha256"]) == 12
    assert feas["onset"] == "release" and feas["fork_s"] == pytest.approx(trial.primary.start_s, abs=1e-4)
    row = feas["delays"]["0"]
    assert row["t_s"] >= feas["fork_s"] and isinstance(row["dodgeable"], bool)
    assert row["outcome"] in ("won", "not_dodgeable", "wrong_choice", "execution")
    names = {p.name for p in F.reference_set("ref-v2").primitives}
    assert row["dodgeable"] == bool(row["by"]) and set(row["by"]) <= names
    assert check_trial_row({"index": 0, **with_oracle, "feasibility": feas}, feasibility=True) is None


# ---------------------------------------------------------------- the command line and the rows


def test_delays_parse_sorted_and_a_bad_one_is_named():
    assert parse_delays("0.2, 0,0.1,0.10") == (0.0, 0.1, 0.2)
    assert parse_delays("-0") == (0.0,)
    for bad, shown in (("0,abc", "'abc'"), ("0,-0.1", "'-0.1'"), ("nan", "'nan'"), ("0,,1", "''"), ("11", "'11'")):
        with pytest.raises(UsageError, match=shown):
            parse_delays(bad)


def test_cli_eval_refuses_a_bad_delay_before_any_folder_is_made(capsys, tmp_path):
    rc = main(["eval", "--suite", "paper", "--trials", "1", "--feasibility", "0,0.1,fast", "--out",
               str(tmp_path / "eval"), "--json"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and "'fast'" in err and "Traceback" not in err
    assert not (tmp_path / "eval").exists()


def _feas(dodge: dict, outcome: dict, applicable=True, threat=True) -> dict:
    return {"primitives": "ref-v1", "set_sha256": "f2bfe61f16cc", "applicable": applicable, "threat": threat,
            "delays": {k: {"dodgeable": v, "by": ["walk_left"] if v else [], "by_family": ["walk"] if v else [],
                           "outcome": outcome[k], "best_clearance_m": 0.2 if v else None} for k, v in dodge.items()}}


def _row(i, scenario, success, dodge, outcome, **kw):
    return {"index": i, "scenario": scenario, "direction": "front", "seed": i, "success": success,
            "collision": not success, "fell": False, "recovered": True, "feasibility": _feas(dodge, outcome, **kw)}


ROWS = [
    _row(0, "ball", True, {"0": True, "0.1": True}, {"0": "won", "0.1": "won"}),
    _row(1, "ball", False, {"0": True, "0.1": False}, {"0": "wrong_choice", "0.1": "not_dodgeable"}),
    _row(2, "stick", False, {"0": True, "0.1": True}, {"0": "execution", "0.1": "execution"}),
    _row(3, "stick", False, {"0": False, "0.1": False}, {"0": "not_dodgeable", "0.1": "not_dodgeable"}),
    _row(4, "human", True, {"0": True, "0.1": True}, {"0": "won", "0.1": "won"}, threat=False),
    _row(5, "wall", False, {"0": False, "0.1": False}, {"0": "not_dodgeable", "0.1": "not_dodgeable"},
         applicable=False),
]


def test_the_summary_gives_the_ceiling_per_delay_and_scenario_and_splits_the_losses():
    s = summarize(ROWS)["feasibility"]
    assert s["primitives"] == "ref-v1" and s["delays_s"] == [0.0, 0.1]
    assert s["trials"] == 5 and s["not_applicable"] == 1 and s["no_threat"] == 1
    assert s["dodgeable"] == {"0": 4 / 5, "0.1": 3 / 5}
    assert s["by_scenario"] == {"ball": {"0": 1.0, "0.1": 0.5}, "stick": {"0": 0.5, "0.1": 0.5},
                                "human": {"0": 1.0, "0.1": 1.0}}
    assert s["won_of_dodgeable"] == {"0": 2 / 4, "0.1": 2 / 3}
    assert s["lost"]["0"] == {"not_dodgeable": 1, "dodgeable": 2, "wrong_choice": 1, "execution": 1}
    assert s["lost"]["0.1"] == {"not_dodgeable": 2, "dodgeable": 1, "wrong_choice": 0, "execution": 1}
    text = format_feasibility(s)
    assert "ref-v1" in text and "0.1 s" in text and "stick" in text
    # no trials yet: the keys are there, the shares None
    empty = summarize_feasibility([], primitives="ref-v1", delays_s=[0.2, 0])
    assert empty["dodgeable"] == {"0": None, "0.2": None} and empty["primitives"] == "ref-v1"
    assert "feasibility" not in summarize([{k: v for k, v in r.items() if k != "feasibility"} for r in ROWS])


def test_a_rows_feasibility_entry_is_checked():
    good = ROWS[1]
    assert check_trial_row(good) is None and check_trial_row(good, feasibility=True) is None
    bare = {k: v for k, v in good.items() if k != "feasibility"}
    assert check_trial_row(bare) is None
    assert "'feasibility' must be an object" in check_trial_row(bare, feasibility=True)
    bad = json.loads(json.dumps(good))
    bad["feasibility"]["delays"]["0"]["outcome"] = "unlucky"
    assert "'outcome'" in check_trial_row(bad)
    bad["feasibility"]["delays"]["0"] = {"dodgeable": "yes", "by": []}
    assert "'dodgeable'" in check_trial_row(bad)


@pytest.mark.integration
def test_a_feasibility_campaign_writes_its_file_and_names_its_set(tmp_path, monkeypatch, cfg):
    import aprebot.eval.missions.campaign as ev

    seen = []

    def fake(job):
        seen.append(job["feasibility"])
        r = ROWS[job["index"]]
        return {**r, "index": job["index"], "t_trig_s": None}

    monkeypatch.setattr(ev, "_run_one", fake)
    kw = dict(suite="quick", base_seed=0, workers=1, perception="privileged", tree=str(DEFAULT_TREE),
              config=cfg, out_dir=str(tmp_path / "eval"), stream=io.StringIO())
    summary = ev.run_campaign(trials=4, feasibility=(0.1, 0.0), **kw)
    assert seen == [[0.0, 0.1]] * 4
    assert summary["feasibility"]["primitives"] == "ref-v2" and summary["feasibility"]["delays_s"] == [0.0, 0.1]
    rows = [json.loads(x) for x in (tmp_path / "eval" / "feasibility.jsonl").read_text().splitlines()]
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert set(rows[1]) == {"index", "scenario", "seed", "direction", "success", "collision", "fell", "feasibility"}
    ident = json.loads((tmp_path / "eval" / "campaign.json").read_text())["feasibility"]
    assert ident["primitives"] == "ref-v2" and ident["delays_s"] == [0.0, 0.1] and len(ident["set_sha256"]) == 16
    again = ev.run_campaign(trials=4, feasibility=(0.0, 0.1), **kw)  # resumed: every row checks, none runs
    assert len(seen) == 4 and again["feasibility"] == summary["feasibility"]
    with pytest.raises(CampaignError, match="feasibility"):
        ev.run_campaign(trials=4, feasibility=(0.0,), **kw)  # other delays: another campaign
    with pytest.raises(CampaignError, match="feasibility"):
        ev.run_campaign(trials=4, **kw)  # without the oracle: another campaign too


def test_the_oracle_leaves_the_robot_as_it_found_it(ball_robot):
    trial, robot, snap = ball_robot
    snap.restore(robot)
    for _ in range(3):  # somewhere else than the fork: the state after the mission
        robot.loco.update(robot.world.data)
        robot.world.step_tick()
    tap = F.ForkTap(robot, trial, (0.0, 5.9))
    tap.snapshots[("release", 0.0)] = snap
    full = F.reference_set("ref-v1")
    mini = tuple(p for p in full.primitives if p.name in ("stand", "walk_left"))
    pset = F.PrimitiveSet("mini", "", mini, full.sha256)
    m, ids = robot.model, robot.go2.actuator_ids
    before = (robot.world.data.qpos.copy(), robot.world.data.qvel.copy(), robot.world.t_s, robot.loco.command.copy(),
              m.actuator_gainprm[ids].copy(), m.geom_conaffinity.copy(), robot.loco.policy.last_action.copy())
    out = F.evaluate(robot, tap, pset, contact_s=None, fallen_s=None)
    after = (robot.world.data.qpos, robot.world.data.qvel, robot.world.t_s, robot.loco.command,
             m.actuator_gainprm[ids], m.geom_conaffinity, robot.loco.policy.last_action)
    assert all(np.array_equal(a, b) for a, b in zip(before, after))
    assert out["delays"]["0"]["by"] == ["walk_left"] and out["delays"]["0"]["best"] == "walk_left"
    assert out["delays"]["5.9"]["dodgeable"] is False and "before the fork" in out["delays"]["5.9"]["reason"]
    late = F.evaluate(robot, tap, pset, contact_s=snap.t_s - 0.5, fallen_s=None)["delays"]["0"]
    assert late == {"t_s": round(snap.t_s, 4), "dodgeable": False, "by": [], "reason": late["reason"]}
    assert "contact before the fork" in late["reason"]


def test_cli_eval_prints_a_feasibility_block_naming_the_set(capsys, tmp_path, monkeypatch):
    import aprebot.eval.missions.campaign as ev

    got = {}

    def fake_campaign(**kw):
        got.update(kw)
        return {**summarize(ROWS[:5]), "errors": 0, "not_run": 0}

    monkeypatch.setattr(ev, "run_campaign", fake_campaign)
    rc = main(["eval", "--suite", "paper", "--trials", "5", "--workers", "1", "--feasibility", "0.1,0",
               "--out", str(tmp_path / "eval")])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert got["feasibility"] == (0.0, 0.1)
    assert "reference set ref-v1" in out and "lost at 0.1 s" in out and "feasibility.jsonl" in out


def test_a_failing_fork_tap_never_stops_the_mission_and_fails_the_figure(monkeypatch, ball_robot):
    trial, robot, _ = ball_robot
    tap = F.ForkTap(robot, trial, (0.0,))
    tap.on_mission_tick(SimpleNamespace(t_s=0.0, started="hop", command=None, skill_before=False))  # no skill
    assert tap.error and "AttributeError" in tap.error
    with pytest.raises(RuntimeError, match="fork tap failed"):
        F.evaluate(robot, tap, F.reference_set("ref-v1"))
