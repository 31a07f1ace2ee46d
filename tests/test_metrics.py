"""Metrics on constructed trajectories with hand-computed answers (docs/design.md §5)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aprebot.config import ConfigError, load_config
from aprebot.eval.missions.metrics import (
    METRIC_KEYS,
    TrialRecord,
    compute_metrics,
    format_summary,
    format_trial,
    safety_gap_m,
    summarize,
)

DT = 0.1
K = 61  # t = 0.0 .. 6.0 s
T = np.arange(K) * DT
Z = 0.3  # robot base and obstacle axis at the same height, so 3-D distance = planar distance
CFG = load_config()
EPS = CFG.threat.ttc_epsilon_m_s  # the paper's ε in TTC = ‖Δp‖/(max(0, c) + ε), m/s


def ttc(dist, closing):
    return dist / (closing + EPS)


def record(obs_p=None, obs_v=None, radius=(0.2,), dynamic=(True,), robot_p=None, robot_v=None,
           behaviour=None, energy=None, contact=None, fallen=None, primary=0, **kw) -> TrialRecord:
    """A K-tick record: robot at rest at the origin and no reaction unless told otherwise."""
    m = len(radius)
    return TrialRecord(
        t_s=kw.pop("t_s", T),
        robot_p=np.tile([0.0, 0.0, Z], (K, 1)) if robot_p is None else robot_p,
        robot_v=np.zeros((K, 3)) if robot_v is None else robot_v,
        robot_yaw=kw.pop("robot_yaw", np.zeros(K)),
        obstacle_closest=np.zeros((K, m, 3)) if obs_p is None else obs_p,
        obstacle_v=np.zeros((K, m, 3)) if obs_v is None else obs_v,
        obstacle_radius_m=radius,
        obstacle_dynamic=dynamic,
        contact=np.zeros((K, m), bool) if contact is None else contact,
        fallen=np.zeros(K, bool) if fallen is None else fallen,
        energy_increment_j=np.ones(K) if energy is None else energy,
        behaviour=["scan"] * K if behaviour is None else behaviour,
        robot_radius_m=kw.pop("robot_radius_m", 0.3),
        primary=primary,
        direction=kw.pop("direction", "front"),
        scenario=kw.pop("scenario", "constructed"),
        seed=kw.pop("seed", 7),
        body_clearance_m=kw.pop("body_clearance_m", None),
    )


def linear(p0, v, t=T):
    """(K, 1, 3) positions and velocities of a constant-velocity obstacle."""
    p0, v = np.asarray(p0, float), np.asarray(v, float)
    return (p0 + t[:, None] * v)[:, None, :], np.tile(v, (len(t), 1))[:, None, :]


def triggered_at(k, then="reorient"):
    return ["scan"] * k + [then] * (K - k)


# ----------------------------------------------------------------------------- d_min


def test_d_min_of_a_passing_obstacle_is_its_miss_distance():
    # Along y = 1 m at 1 m/s from x = −3 m: centre distance 1 m at t = 3 s, radii 0.2 + 0.3 m.
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])
    m = compute_metrics(record(p, v), CFG)
    assert m["d_min_m"] == pytest.approx(0.5, abs=1e-12)
    assert m["t_closest_s"] == pytest.approx(3.0, abs=1e-12)


def test_d_min_uses_dynamic_obstacles_only_and_3d_distance():
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])
    clutter = np.tile([0.5, 0.0, Z], (K, 1))[:, None, :]  # 0.5 m away: clearance 0.5 − 0.4 = 0.1 m
    rec = record(np.concatenate([p, clutter], 1), np.concatenate([v, np.zeros((K, 1, 3))], 1),
                 radius=(0.2, 0.1), dynamic=(True, False))
    assert compute_metrics(rec, CFG)["d_min_m"] == pytest.approx(0.5, abs=1e-12)
    assert safety_gap_m(rec)[0, 1] == pytest.approx(0.1, abs=1e-12)
    # 0.6 m above and 0.8 m beside the base: a 1.0 m distance.
    high, hv = linear([-3.0, 0.8, Z + 0.6], [1.0, 0.0, 0.0])
    assert compute_metrics(record(high, hv), CFG)["d_min_m"] == pytest.approx(0.5, abs=1e-12)


def test_no_obstacle_at_all():
    m = compute_metrics(record(radius=(), dynamic=(), primary=None, behaviour=triggered_at(10)), CFG)
    assert m["d_min_m"] is None and m["t_closest_s"] is None and m["tnl"] is None
    assert m["success"] and m["t_trig_s"] == pytest.approx(1.0)
    assert m["energy_j"] == pytest.approx(0.0)  # at rest: recovered at the trigger tick


# ----------------------------------------------------------------------------- TNL


def test_tnl_head_on_obstacle_that_stops():
    # From x = 5 m at −1 m/s, stopping at x = 1 m (t = 4 s, then at rest: first tick of the minimum).
    x = np.maximum(5.0 - T, 1.0)
    p = np.stack([x, np.zeros(K), np.full(K, Z)], 1)[:, None, :]
    v = np.zeros((K, 1, 3))
    v[x > 1.0, 0, 0] = -1.0
    m = compute_metrics(record(p, v, behaviour=triggered_at(10)), CFG)
    # At t_trig = 1 s: ‖Δp‖ = 4 m, c = 1 m/s, TTC = 4/(1 + ε) s; t_closest = 4 s; TNL = 3/TTC.
    assert m["t_trig_s"] == pytest.approx(1.0)
    assert m["ttc_trig_s"] == pytest.approx(ttc(4.0, 1.0)) and m["ttc_trig_s"] == pytest.approx(4.0, rel=2e-3)
    assert m["t_closest_s"] == pytest.approx(4.0)
    assert m["tnl"] == pytest.approx(3.0 / ttc(4.0, 1.0)) and m["late_trigger"] is False


def test_tnl_oblique_pass():
    # From (5, 0.8) at −1 m/s in x. At t = 1 s: Δp = (4, 0.8), c = 4/‖Δp‖, TTC = ‖Δp‖²/4 = 4.16 s.
    p, v = linear([5.0, 0.8, Z], [-1.0, 0.0, 0.0])
    m = compute_metrics(record(p, v, behaviour=triggered_at(10, "retreat")), CFG)
    d = math.sqrt(16.64)
    assert m["ttc_trig_s"] == pytest.approx(ttc(d, 4.0 / d))
    assert m["t_closest_s"] == pytest.approx(5.0)
    assert m["tnl"] == pytest.approx(4.0 / ttc(d, 4.0 / d))


def test_ttc_uses_the_relative_velocity():
    # Obstacle at 1 m/s toward the robot, robot backing away at 0.5 m/s: c = 0.5 m/s, TTC = 8 s.
    x = np.maximum(5.0 - T, 1.0)
    p = np.stack([x, np.zeros(K), np.full(K, Z)], 1)[:, None, :]
    v = np.zeros((K, 1, 3))
    v[:, 0, 0] = -1.0
    rv = np.zeros((K, 3))
    rv[:, 0] = -0.5
    m = compute_metrics(record(p, v, robot_v=rv, behaviour=triggered_at(10, "reflex")), CFG)
    assert m["ttc_trig_s"] == pytest.approx(ttc(4.0, 0.5))
    assert m["tnl"] == pytest.approx((4.0 - 1.0) / ttc(4.0, 0.5))


def test_a_receding_obstacle_at_trigger_has_the_papers_regularised_ttc():
    # Moving away from the robot from the start: closest at t = 0, trigger at t = 1 s, 2 m away.
    p, v = linear([1.0, 0.0, Z], [1.0, 0.0, 0.0])
    m = compute_metrics(record(p, v, behaviour=triggered_at(10)), CFG)
    assert m["t_trig_s"] == pytest.approx(1.0) and m["t_closest_s"] == 0.0
    assert m["ttc_trig_s"] == pytest.approx(2.0 / EPS)  # c = 0: TTC = ‖Δp‖/ε
    assert m["tnl"] == pytest.approx(-1.0 * EPS / 2.0) and m["tnl"] < 0.0
    assert m["late_trigger"] is True and m["energy_j"] is not None


def test_trigger_shortly_before_the_closest_approach():
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])  # closest at t = 3 s
    # Trigger at t = 2.5 s, still approaching: Δp = (−0.5, 1), c = 0.5/√1.25, TTC ≈ 2.5 s.
    m = compute_metrics(record(p, v, behaviour=triggered_at(25)), CFG)
    d = math.sqrt(1.25)
    assert m["tnl"] == pytest.approx(0.5 / ttc(d, 0.5 / d)) and m["tnl"] == pytest.approx(0.2, rel=1e-2)
    assert m["late_trigger"] is False


def test_late_trigger_gives_a_defined_tnl_at_most_zero():
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])  # closest at t = 3 s, then receding
    # Track is no trigger; the reflex at t = 4 s comes a second after the closest approach, the
    # obstacle receding (Δp = (1, 1), c = 0): TTC = √2/ε, TNL = −1 s/TTC ≤ 0, and it is counted.
    late = compute_metrics(record(p, v, behaviour=["track"] * 20 + ["scan"] * 20 + ["reflex"] * 21), CFG)
    assert late["t_trig_s"] == pytest.approx(4.0) and late["late_trigger"] is True
    assert late["ttc_trig_s"] == pytest.approx(math.sqrt(2.0) / EPS)
    assert late["tnl"] == pytest.approx(-1.0 / (math.sqrt(2.0) / EPS)) and late["tnl"] <= 0.0
    # reacting exactly at the closest approach is late too, with TNL = 0
    at = compute_metrics(record(p, v, behaviour=triggered_at(30)), CFG)
    assert at["late_trigger"] is True and at["tnl"] == 0.0
    # a late trial stays in the TNL mean, counted
    on_time = compute_metrics(record(p, v, behaviour=triggered_at(10)), CFG)
    s = summarize([late, on_time])
    assert s["tnl"]["n"] == 2 and s["tnl"]["late"] == 1
    assert s["tnl"]["mean"] == pytest.approx(0.5 * (late["tnl"] + on_time["tnl"]))
    assert "1 late (TNL <= 0)" in format_summary(s)
    assert "late: at or after the closest approach" in format_trial(late)


def test_no_trigger_means_no_tnl_and_no_energy():
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])
    m = compute_metrics(record(p, v, behaviour=["scan"] * 30 + ["track"] * 31), CFG)
    assert m["t_trig_s"] is None and m["tnl"] is None and m["energy_j"] is None
    assert m["late_trigger"] is None
    assert m["success"]  # reacting is not required to succeed


# ----------------------------------------------------------------------------- energy, recovery


def moving_until(k_stop, speed=1.0, k_start=10):
    rv = np.zeros((K, 3))
    rv[k_start:k_stop, 1] = speed
    return rv


def test_energy_sums_from_trigger_to_recovery():
    p, v = linear([-2.0, 1.5, Z], [1.0, 0.0, 0.0])  # closest at t = 2 s (k = 20)
    inc = 0.1 * np.arange(K)
    # Trigger at k = 10, moving until k = 30, settled from k = 30 on (and before k = 10, which
    # does not count: the recovery is sought from the closest approach on).
    m = compute_metrics(record(p, v, robot_v=moving_until(30), behaviour=triggered_at(10), energy=inc), CFG)
    assert m["t_closest_s"] == pytest.approx(2.0)
    assert m["t_recover_s"] == pytest.approx(3.0)
    assert m["energy_j"] == pytest.approx(0.1 * sum(range(10, 30)))  # 39.0 J
    assert m["success"] and m["recovered"]


def test_energy_runs_to_the_end_without_recovery():
    inc = 0.1 * np.arange(K)
    p, v = linear([-2.0, 1.5, Z], [1.0, 0.0, 0.0])
    m = compute_metrics(record(p, v, robot_v=moving_until(K), behaviour=triggered_at(10), energy=inc), CFG)
    assert m["t_recover_s"] is None
    assert m["energy_j"] == pytest.approx(0.1 * sum(range(10, K)))
    assert not m["recovered"] and not m["success"]


def test_recovery_hold_boundary():
    p, v = linear([-2.0, 1.5, Z], [1.0, 0.0, 0.0])
    # Settled for the last 0.5 s (ticks 55..60): recovered. Last 0.4 s only (56..60): not.
    assert compute_metrics(record(p, v, robot_v=moving_until(55)), CFG)["success"]
    m = compute_metrics(record(p, v, robot_v=moving_until(56)), CFG)
    assert not m["recovered"] and not m["success"] and not m["collision"] and not m["fell"]
    # Just at the threshold is not below it.
    at = compute_metrics(record(p, v, robot_v=moving_until(K, speed=0.3, k_start=0)), CFG)
    assert not at["success"]
    below = compute_metrics(record(p, v, robot_v=moving_until(K, speed=0.29, k_start=0)), CFG)
    assert below["success"]
    # A longer hold asks for more.
    strict = CFG.with_sets(["mission.recover_hold_s=1.0"])
    assert not compute_metrics(record(p, v, robot_v=moving_until(55)), strict)["success"]


def test_contact_is_a_collision_and_not_a_success():
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])
    contact = np.zeros((K, 1), bool)
    contact[30, 0] = True
    m = compute_metrics(record(p, v, contact=contact), CFG)
    assert m["collision"] and not m["success"] and m["recovered"]


def test_contact_with_static_clutter_counts():
    clutter = np.tile([0.5, 0.0, Z], (K, 1))[:, None, :]
    contact = np.zeros((K, 1), bool)
    contact[5, 0] = True
    m = compute_metrics(record(clutter, radius=(0.1,), dynamic=(False,), contact=contact), CFG)
    assert m["collision"] and not m["success"] and m["d_min_m"] is None


def test_fall():
    fallen = np.zeros(K, bool)
    fallen[40:] = True
    m = compute_metrics(record(fallen=fallen), CFG)
    assert m["fell"] and not m["recovered"] and not m["success"]
    # Fallen ticks never count as settled, even at zero speed: no recovery after the trigger.
    m = compute_metrics(record(fallen=fallen, behaviour=triggered_at(45)), CFG)
    assert m["t_recover_s"] is None and m["energy_j"] == pytest.approx(K - 45)


# ----------------------------------------------------------------------------- output, shapes


def test_output_keys_and_json_safety():
    p, v = linear([5.0, 0.8, Z], [-1.0, 0.0, 0.0])
    for rec in (record(p, v, behaviour=triggered_at(10)), record(p, v), record(radius=(), dynamic=(), primary=None)):
        m = compute_metrics(rec, CFG)
        assert tuple(m) == METRIC_KEYS
        json.dumps(m, allow_nan=False)
        for val in m.values():
            assert val is None or type(val) in (bool, int, float, str)
    assert compute_metrics(record(p, v, seed=None), CFG)["seed"] is None


def test_save_and_load_round_trip(tmp_path):
    p, v = linear([5.0, 0.8, Z], [-1.0, 0.0, 0.0])
    rec = record(p, v, behaviour=triggered_at(10), energy=0.1 * np.arange(K))
    back = TrialRecord.load_npz(rec.save_npz(tmp_path / "trial.npz"))
    assert compute_metrics(back, CFG) == compute_metrics(rec, CFG)
    assert back.behaviour == rec.behaviour and back.direction == "front" and back.seed == 7
    empty = record(radius=(), dynamic=(), primary=None, seed=None)
    back = TrialRecord.load_npz(empty.save_npz(tmp_path / "empty.npz"))
    assert back.primary is None and back.seed is None and back.n_obstacles == 0


@pytest.mark.parametrize(
    "change, field",
    [
        (dict(robot_p=np.zeros((K, 2))), "robot_p"),
        (dict(robot_v=np.zeros((K - 1, 3))), "robot_v"),
        (dict(obs_p=np.zeros((K, 2, 3))), "obstacle_closest"),
        (dict(obs_v=np.zeros((K, 1, 2))), "obstacle_v"),
        (dict(contact=np.zeros((K, 2), bool)), "contact"),
        (dict(fallen=np.zeros(K - 1, bool)), "fallen"),
        (dict(fallen=np.full(K, 2)), "fallen"),
        (dict(energy=np.ones(K - 1)), "energy_increment_j"),
        (dict(energy=-np.ones(K)), "energy_increment_j"),
        (dict(behaviour=["scan"] * (K - 1)), "behaviour"),
        (dict(dynamic=(True, False)), "obstacle_dynamic"),
        (dict(primary=1), "primary"),
        (dict(t_s=T[::-1]), "t_s"),
        (dict(t_s=np.zeros((K, 1))), "t_s"),
        (dict(robot_yaw=np.full(K, np.nan)), "robot_yaw"),
        (dict(robot_radius_m=-0.1), "robot_radius_m"),
        (dict(radius=(-0.2,)), "obstacle_radius_m"),
    ],
)
def test_malformed_records_are_refused(change, field):
    with pytest.raises(ValueError, match=field):
        record(**change)


def test_bad_thresholds_are_refused():
    with pytest.raises(ConfigError, match="recover_hold_s"):
        CFG.with_sets(["mission.recover_hold_s=-1.0"])
    with pytest.raises(ConfigError, match="ttc_epsilon_m_s"):
        CFG.with_sets(["threat.ttc_epsilon_m_s=0.0"])


# ----------------------------------------------------------------------------- campaign


def trial(success, direction, d, tnl, e, collision=False, scenario=None, clearance=None, late=False):
    row = {"success": success, "collision": collision, "fell": False, "recovered": True,
           "d_min_m": d, "clearance_m": clearance, "tnl": tnl, "late_trigger": late, "energy_j": e,
           "direction": direction}
    return row if scenario is None else {**row, "scenario": scenario}


def test_summarize_averages_successful_trials_only():
    results = [
        trial(True, "front", 0.5, 1.0, 10.0),
        trial(True, "front", 0.3, None, 20.0),
        trial(True, "left", 0.1, 0.5, None),
        trial(False, "rear", -0.1, 2.0, 100.0, collision=True),
    ]
    s = summarize(results)
    assert s["asr"] == pytest.approx(0.75) and s["trials"] == 4 and s["successes"] == 3
    assert s["collisions"] == 1 and s["falls"] == 0
    assert s["d_min_m"]["mean"] == pytest.approx(0.3)
    assert s["d_min_m"]["std"] == pytest.approx(math.sqrt(0.08 / 3))  # population std
    assert s["d_min_m"]["n"] == 3
    assert s["tnl"] == {"mean": pytest.approx(0.75), "std": pytest.approx(0.25), "n": 2, "late": 0, "no_trigger": 1}
    assert s["energy_j"] == {"mean": pytest.approx(15.0), "std": pytest.approx(5.0), "n": 2}
    assert list(s["asr_by_direction"]) == ["front", "left", "rear"]  # 'right' absent
    assert s["asr_by_direction"] == {"front": 1.0, "left": 1.0, "rear": 0.0}
    assert s["trials_by_direction"] == {"front": 2, "left": 1, "rear": 1}
    json.dumps(s, allow_nan=False)
    text = format_summary(s, "APREBot, sim")
    assert text.startswith("APREBot, sim")
    for piece in ("75.0 %", "0.300 ± 0.163 m", "0.750 ± 0.250", "15.0 ± 5.0 J", "ASR rear", "  0.0 %", "4",
                  "1 success(es) without a trigger"):
        assert piece in text


def test_summarize_with_nothing_to_average():
    s = summarize([trial(False, "right", 0.2, 0.4, 5.0)])
    assert s["asr"] == 0.0 and s["d_min_m"] == {"mean": None, "std": None, "n": 0}
    assert s["clearance_m"] == {"mean": None, "std": None, "n": 0, "min": None}
    assert s["asr_by_direction"] == {"right": 0.0}
    json.dumps(s, allow_nan=False)
    empty = summarize([])
    assert empty["asr"] is None and empty["trials"] == 0 and empty["asr_by_direction"] == {}
    json.dumps(empty, allow_nan=False)
    assert "—" in format_summary(empty)


def test_summarize_end_to_end_from_records():
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])
    contact = np.zeros((K, 1), bool)
    contact[30] = True
    results = [compute_metrics(record(p, v, direction="left"), CFG),
               compute_metrics(record(p, v, direction="left", contact=contact), CFG)]
    s = summarize(results)
    assert s["asr"] == 0.5 and s["asr_by_direction"] == {"left": 0.5}
    assert s["d_min_m"] == {"mean": pytest.approx(0.5), "std": 0.0, "n": 1}


def test_format_trial():
    p, v = linear([5.0, 0.8, Z], [-1.0, 0.0, 0.0])
    m = compute_metrics(record(p, v, behaviour=triggered_at(10), direction="rear", scenario="rear_ball"), CFG)
    m["perception"] = "oracle"  # extra keys (added by the app) are ignored
    text = format_trial(m)
    assert text.splitlines()[0] == "rear_ball seed 7, from the rear"
    d = math.sqrt(16.64)
    assert "SUCCESS" in text and "t = 1.00 s, TTC = 4.16 s" in text and f"{4.0 / ttc(d, 4.0 / d):.3f}" in text
    contact = np.zeros((K, 1), bool)
    contact[50] = True
    text = format_trial(compute_metrics(record(p, v, contact=contact, robot_v=moving_until(K)), CFG))
    assert "FAILED (collision, not recovered)" in text and "none" in text


def test_format_summary_reports_errors():
    s = summarize([trial(True, "front", 0.5, 1.0, 10.0)])
    s["errors"] = 2
    assert "2 trial(s) raised an error" in format_summary(s)


# ----------------------------------------------------------------------------- body clearance, per scenario


def test_clearance_is_the_smallest_distance_to_the_real_body_over_moving_obstacles():
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])
    clutter = np.tile([0.5, 0.0, Z], (K, 1))[:, None, :]
    body = np.full((K, 2), 1.0)
    body[30, 0] = 0.07  # the passing obstacle's closest approach to the body
    body[:, 1] = 0.02  # clutter nearer still: not a moving obstacle, as for d_min
    rec = record(np.concatenate([p, clutter], 1), np.concatenate([v, np.zeros((K, 1, 3))], 1),
                 radius=(0.2, 0.1), dynamic=(True, False), body_clearance_m=body)
    m = compute_metrics(rec, CFG)
    assert m["clearance_m"] == pytest.approx(0.07) and m["d_min_m"] == pytest.approx(0.5)
    assert "0.070 m  (to the real-size body)" in format_trial(m)
    assert compute_metrics(record(p, v), CFG)["clearance_m"] is None  # not measured
    with pytest.raises(ValueError, match="body_clearance_m"):
        record(p, v, body_clearance_m=-np.ones((K, 1)))
    with pytest.raises(ValueError, match="body_clearance_m"):
        record(p, v, body_clearance_m=np.ones((K, 2)))


def test_clearance_round_trips_and_is_summarised_with_its_minimum(tmp_path):
    p, v = linear([-3.0, 1.0, Z], [1.0, 0.0, 0.0])
    rec = record(p, v, body_clearance_m=np.linspace(1.0, 0.1, K)[:, None])
    back = TrialRecord.load_npz(rec.save_npz(tmp_path / "trial.npz"))
    assert np.array_equal(back.body_clearance_m, rec.body_clearance_m)
    assert compute_metrics(back, CFG) == compute_metrics(rec, CFG)
    s = summarize([trial(True, "front", 0.5, 1.0, 10.0, clearance=0.3),
                   trial(True, "front", 0.5, 1.0, 10.0, clearance=0.1),
                   trial(False, "front", 0.5, 1.0, 10.0, clearance=0.0, collision=True)])
    assert s["clearance_m"] == {"mean": pytest.approx(0.2), "std": pytest.approx(0.1), "n": 2,
                                "min": pytest.approx(0.1)}
    assert "0.200 ± 0.100 m  (n=2), min 0.100 m" in format_summary(s)


def test_asr_by_scenario_in_suite_order():
    results = [trial(True, "front", 0.5, 1.0, 10.0, scenario="rear_human"),
               trial(False, "rear", 0.5, 1.0, 10.0, scenario="rear_ball"),
               trial(True, "front", 0.5, 1.0, 10.0, scenario="rear_human"),
               trial(True, "left", 0.5, 1.0, 10.0, scenario="rear_ball"),
               trial(False, "left", 0.5, 1.0, 10.0, scenario="rear_ball")]
    s = summarize(results)
    assert list(s["asr_by_scenario"]) == ["rear_human", "rear_ball"]
    assert s["asr_by_scenario"] == {"rear_human": 1.0, "rear_ball": pytest.approx(1 / 3)}
    assert s["trials_by_scenario"] == {"rear_human": 2, "rear_ball": 3}
    json.dumps(s, allow_nan=False)
    text = format_summary(s)
    assert "ASR rear_human  100.0 %  (n=2)" in text and "ASR rear_ball    33.3 %  (n=3)" in text
    assert summarize([])["asr_by_scenario"] == {}
