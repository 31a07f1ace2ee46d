"""``aprebot eval-perception``: scoring of recorded frames (MOTA, IDF1, state errors, false tracks,
detection delay), the recording wrapper, and one closed-loop campaign with the oracle."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aprebot.eval.missions.campaign import read_results
from aprebot.core.messages import Perception, RobotState, TrackSet
from aprebot.perception.base import PerceptionSource
from aprebot.eval.perception.tracks import SPEED_BANDS_M_S, RecordingPerception, band_label, format_score, score

DT = 0.1  # s between the frames of these scripted rows (format-2 rows, as recorded at 10 Hz)
TOP_KEYS = ("pos_rmse_m", "vel_rmse_m_s", "radius_err_m", "mota", "idf1", "false_tracks_per_min",
            "detect_delay_s")


def tracks_json(rows) -> list:
    """The codec's track rows from (id, p, v, r) tuples."""
    return [{"id": r[0], "p": list(r[1]), "v": list(r[2]), "r": r[3]} for r in rows]


def walker(i: int, t: float, y: float = 0.0, speed: float = 1.0, r: float = 0.3):
    """Obstacle ``i`` walking along +x at ``speed`` m/s from (2, y) m: (id, p, v, r) at time ``t``."""
    return (i, (2.0 + speed * t, y, 0.9), (speed, 0.0, 0.0), r)


def trial_row(n_frames: int, gt, hyp, *, index: int = 0, kinds=None, moving=None, clutter=False,
              robot=(0.0, 0.0, 0.3), scenario="test") -> dict:
    """A ``frames.jsonl`` line: ``gt(t)`` and ``hyp(t)`` give each frame's (id, p, v, r) rows."""
    frames = [{"t": round(k * DT, 4), "k": 5 * k, "robot": list(robot),
               "gt": tracks_json(gt(k * DT)), "hyp": tracks_json(hyp(k * DT))} for k in range(n_frames)]
    ids = sorted({tr["id"] for f in frames for tr in f["gt"]})
    row = {"index": index, "scenario": scenario, "seed": index, "clutter": clutter, "frame_period_s": DT,
           "kinds": {str(i): (kinds or {}).get(i, "human") for i in ids}, "frames": frames}
    row["moving_since"] = {str(i): 0.0 for i in ids} if moving is None else {str(i): t for i, t in moving.items()}
    return row


def relabel(rows, new_id):
    return [(new_id(i), p, v, r) for i, p, v, r in rows]


# ------------------------------------------------------------------------------------------ scoring


def test_perfect_hypotheses_score_perfectly():
    gt = lambda t: [walker(1, t), walker(2, t, y=2.0)]
    s = score([trial_row(30, gt, lambda t: relabel(gt(t), lambda i: 100 + i))])
    for k in TOP_KEYS:
        assert k in s, k
    assert s["mota"] == pytest.approx(1.0) and s["idf1"] == pytest.approx(1.0)
    assert s["pos_rmse_m"] == pytest.approx(0.0) and s["vel_rmse_m_s"] == pytest.approx(0.0)
    assert s["radius_err_m"] == pytest.approx(0.0)
    assert s["false_tracks_per_min"] == 0.0 and s["false_tracks"] == 0
    assert s["detect_delay_s"] == pytest.approx(0.0) and s["never_detected"] == 0
    assert s["matches"] == 60 and s["frames"] == 30 and s["trials"] == 1
    assert s["mot"]["num_switches"] == 0 and s["mot"]["num_false_positives"] == 0
    json.dumps(s, allow_nan=False)


def test_an_id_switch_lowers_idf1():
    gt = lambda t: [walker(1, t)]
    hyp = lambda t: relabel(gt(t), lambda i: 7 if t < 1.45 else 8)
    s = score([trial_row(30, gt, hyp)])
    assert s["mot"]["num_switches"] == 1
    assert s["idf1"] < 0.9
    assert s["mota"] < 1.0
    assert s["pos_rmse_m"] == pytest.approx(0.0)  # the switched pair is still a match
    assert s["false_tracks"] == 0  # both ids matched the object at some tick


def test_a_hypothesis_that_never_matches_is_a_false_track():
    gt = lambda t: [walker(1, t)]
    hyp = lambda t: gt(t) + [(50, (3.0, -3.0, 0.5), (0.0, 0.0, 0.0), 0.2)]  # 3 m from anything
    s = score([trial_row(30, gt, hyp)])
    assert s["false_tracks"] == 1
    assert s["false_tracks_per_min"] == pytest.approx(1 / (30 * DT / 60))
    assert s["mot"]["num_false_positives"] == 30
    assert s["mota"] == pytest.approx(0.0)  # 30 objects, 30 false positives
    assert s["idf1"] < 1.0 and s["pos_rmse_m"] == pytest.approx(0.0)


def test_a_constant_offset_is_the_position_rmse():
    gt = lambda t: [walker(1, t), walker(2, t, y=2.0)]
    hyp = lambda t: [(i, (p[0] + 0.03, p[1] - 0.04, p[2]), v, r + 0.02) for i, p, v, r in gt(t)]
    s = score([trial_row(20, gt, hyp)])
    assert s["pos_rmse_m"] == pytest.approx(0.05)
    assert s["pos_rmse_xy_m"] == pytest.approx(0.05)
    assert s["radius_err_m"] == pytest.approx(0.02)
    assert s["vel_rmse_m_s"] == pytest.approx(0.0)
    assert s["mota"] == pytest.approx(1.0)
    hyp_z = lambda t: [(i, (p[0], p[1], p[2] + 0.05), (v[0], v[1] + 0.1, v[2]), r) for i, p, v, r in gt(t)]
    s = score([trial_row(20, gt, hyp_z)])
    assert s["pos_rmse_m"] == pytest.approx(0.05) and s["pos_rmse_xy_m"] == pytest.approx(0.0)
    assert s["vel_rmse_m_s"] == pytest.approx(0.1) and s["vel_rmse_xy_m_s"] == pytest.approx(0.1)


def test_detection_delay_and_never_detected():
    # object 1 counts from t = 0 and is first tracked at t = 0.3 s; object 2 is never tracked
    gt = lambda t: [walker(1, t), walker(2, t, y=2.0)]
    hyp = lambda t: [walker(1, t)] if t > 0.25 else []
    s = score([trial_row(20, gt, hyp)])
    assert s["detect_delay_s"] == pytest.approx(0.3)
    st = s["detect_delay_stats"]
    assert st["mean"] == pytest.approx(0.3) and st["median"] == pytest.approx(0.3) and st["max"] == pytest.approx(0.3)
    assert st["detected"] == 1 and st["never_detected"] == 1 and s["never_detected"] == 1
    # a second trial where the object only starts moving at t = 0.5 s and is tracked from 0.8 s
    late = trial_row(20, lambda t: [walker(1, t)], lambda t: [walker(1, t)] if t > 0.75 else [], index=1,
                     moving={1: 0.5})
    s = score([trial_row(20, gt, hyp), late])
    assert s["detect_delay_stats"]["detected"] == 2
    assert s["detect_delay_s"] == pytest.approx(0.3)  # (0.3 + 0.3) / 2
    assert s["detect_delay_stats"]["median"] == pytest.approx(0.3)


def test_an_object_that_does_not_count_yet_is_dont_care():
    """A track on an obstacle that is not moving yet, or out of range, is neither hit nor false."""
    still = lambda t: (3, (4.0, 1.0, 0.9), (0.0, 0.0, 0.0), 0.3)
    far = lambda t: (4, (12.0, 0.0, 0.9), (1.0, 0.0, 0.0), 0.3)
    gt = lambda t: [walker(1, t), still(t), far(t)]
    s = score([trial_row(20, gt, gt, moving={1: 0.0, 4: 0.0})])  # 3 never moves, 4 is beyond 8 m
    assert s["mota"] == pytest.approx(1.0) and s["mot"]["num_false_positives"] == 0
    assert s["false_tracks"] == 0 and s["gt_objects"] == 1
    s = score([trial_row(20, gt, gt, moving={1: 0.0, 4: 0.0})], range_m=20.0)  # now 4 counts
    assert s["gt_objects"] == 2 and s["mota"] == pytest.approx(1.0)


def test_match_threshold_and_per_kind():
    gt = lambda t: [walker(1, t), walker(2, t, y=3.0)]
    hyp = lambda t: [walker(1, t), (2, (2.0 + t + 0.6, 3.0, 0.9), (1.0, 0.0, 0.0), 0.3)]  # 2 is 0.6 m off
    row = trial_row(10, gt, hyp, kinds={1: "ball", 2: "human"})
    s = score([row])
    assert s["per_kind"]["ball"]["matches"] == 10 and s["per_kind"]["human"]["matches"] == 0
    assert s["per_kind"]["human"]["never_detected"] == 1 and s["false_tracks"] == 1
    s = score([row], match_m=0.7)
    assert s["per_kind"]["human"]["pos_rmse_m"] == pytest.approx(0.6)
    assert s["per_kind"]["ball"]["pos_rmse_m"] == pytest.approx(0.0)
    assert s["pos_rmse_m"] == pytest.approx(math.sqrt(0.36 / 2))


def test_false_tracks_of_clutter_scenes_are_reported_apart():
    gt = lambda t: [walker(1, t)]
    clutter = lambda t: gt(t) + [(60, (1.0, -2.0, 0.5), (0.0, 0.0, 0.0), 0.4)]  # a box seen as a track
    s = score([trial_row(30, gt, gt), trial_row(30, gt, clutter, index=1, clutter=True)])
    assert s["clutter_trials"] == 1 and s["false_tracks"] == 1
    assert s["false_tracks_per_min_clutter"] == pytest.approx(1 / (30 * DT / 60))
    assert s["false_tracks_per_min_no_clutter"] == 0.0
    assert s["false_tracks_per_min"] == pytest.approx(1 / (60 * DT / 60))
    assert score([trial_row(30, gt, gt)])["false_tracks_per_min_clutter"] is None


def test_track_ids_of_different_trials_are_kept_apart():
    """The same ids in two trials are two objects and two tracks (one accumulator per trial)."""
    gt = lambda t: [walker(1, t)]
    s = score([trial_row(10, gt, gt, index=0), trial_row(10, gt, gt, index=1)])
    assert s["mot"]["num_unique_objects"] == 2 and s["mot"]["num_switches"] == 0
    assert s["mota"] == pytest.approx(1.0) and s["idf1"] == pytest.approx(1.0)


def test_camera_rows_compare_the_fused_state_with_the_lidar_state_of_the_same_pairs():
    gt = lambda t: [walker(1, t), walker(2, t, y=2.0, r=0.11)]
    hyp = lambda t: [(100 + i, (p[0] + 0.10, p[1], p[2]), (v[0] + 0.3, v[1], v[2]), r) for i, p, v, r in gt(t)]
    row = trial_row(20, gt, hyp, kinds={1: "human", 2: "ball"})
    for k, f in enumerate(row["frames"]):  # the camera has track 101 (walker 1) in the second half only
        g = gt(k * DT)[0]
        cam = [(101, (g[1][0] + 0.02, g[1][1], g[1][2]), (g[2][0] + 0.1, 0.0, 0.0), g[3])] if k >= 10 else []
        f["cam"] = tracks_json(cam)
    s = score([row])
    c = s["camera"]
    assert c["pairs"] == 10 and c["share_of_matches"] == pytest.approx(10 / 40)
    assert s["fused_pos_rmse_m"] == pytest.approx(0.02) and c["lidar_pos_rmse_m"] == pytest.approx(0.10)
    assert s["fused_vel_rmse_m_s"] == pytest.approx(0.1) and c["lidar_vel_rmse_m_s"] == pytest.approx(0.3)
    assert c["pos_ratio"] == pytest.approx(0.2)
    assert list(c["per_kind"]) == ["human"]
    # the fused state over all matches: the camera's on 10 of 40, the LiDAR's on the rest
    assert c["all_matches"]["pos_rmse_m"] == pytest.approx(math.sqrt((10 * 0.02 ** 2 + 30 * 0.1 ** 2) / 40))
    assert s["pos_rmse_m"] == pytest.approx(0.10)  # the LiDAR rows are unchanged
    s0 = score([trial_row(20, gt, hyp)])  # no camera list: no camera rows
    assert s0["fused_pos_rmse_m"] is None and s0["camera"]["pairs"] == 0


def test_people_are_scored_by_speed_band_from_within_4_m():
    """Per speed band: the delay from coming within 4 m to the first match, and the share of the
    moving time within 4 m after it that was not matched. A 0.2 m/s walker within 4 m at 2.5 s,
    tracked from 3.5 s, missed over [5.0, 5.5) s; a 0.4 m/s one within 4 m from the start and never
    tracked; a 1.2 m/s passer-by that never comes within 4 m; and a slow ball (not a person)."""
    slow = lambda t: (1, (-4.5 + 0.2 * t, 0.0, 0.9), (0.2, 0.0, 0.0), 0.3)
    lost = lambda t: (2, (3.0 - 0.4 * t, 1.0, 0.9), (-0.4, 0.0, 0.0), 0.3)
    fast = lambda t: (3, (-6.0 + 1.2 * t, 5.0, 0.9), (1.2, 0.0, 0.0), 0.3)
    ball = lambda t: (4, (0.0, -2.0 + 0.2 * t, 0.3), (0.0, 0.2, 0.0), 0.1)
    gt = lambda t: [slow(t), lost(t), fast(t), ball(t)]

    def hyp(t):
        rows = [fast(t)]
        if t > 3.45 and not 4.95 < t < 5.45:
            rows.append(slow(t))
        return rows

    s = score([trial_row(100, gt, hyp, kinds={4: "ball"})])
    bands = s["per_speed_band"]
    assert list(bands) == [band_label(lo, hi) for lo, hi in SPEED_BANDS_M_S]
    assert list(bands) == ["0-0.15", "0.15-0.3", "0.3-0.5", "0.5-1", ">=1"]
    b = bands["0.15-0.3"]
    assert b["people"] == 1 and b["near"] == 1 and b["tracked"] == 1 and b["never_tracked"] == 0
    assert b["track_delay_s"]["mean"] == pytest.approx(1.0) and b["track_delay_s"]["max"] == pytest.approx(1.0)
    assert b["moving_s"] == pytest.approx(6.5) and b["dropped_s"] == pytest.approx(0.5)
    assert b["dropped_share"] == pytest.approx(0.5 / 6.5) and b["objects_dropped"] == 1
    b = bands["0.3-0.5"]
    assert b["people"] == 1 and b["near"] == 1 and b["tracked"] == 0 and b["never_tracked"] == 1
    assert b["track_delay_s"]["mean"] is None and b["dropped_share"] is None
    b = bands[">=1"]
    assert b["people"] == 1 and b["near"] == 0 and b["tracked"] == 0  # passed 5 m away: not judged
    assert bands["0-0.15"]["people"] == 0 and bands["0.5-1"]["people"] == 0  # the ball is no person
    assert s["near_m"] == 4.0
    # tracked already when it comes within 4 m: no delay; a nearer limit moves the clock
    s = score([trial_row(100, gt, lambda t: [slow(t)], kinds={4: "ball"})])
    assert s["per_speed_band"]["0.15-0.3"]["track_delay_s"]["max"] == pytest.approx(0.0)
    assert s["per_speed_band"]["0.15-0.3"]["dropped_share"] == pytest.approx(0.0)
    s = score([trial_row(100, gt, hyp, kinds={4: "ball"})], near_m=2.0)  # within 2 m at 12.5 s: beyond the trial
    assert s["per_speed_band"]["0.15-0.3"]["near"] == 0
    text = format_score(score([trial_row(100, gt, hyp, kinds={4: "ball"})]), "test")
    assert "people by speed (m/s), from within 4 m" in text
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("0.15-0.3"))
    assert line.split()[:4] == ["0.15-0.3", "1", "1", "0"] and "7.7 %" in line
    json.dumps(s, allow_nan=False)


def test_nothing_to_score():
    s = score([])
    assert s["mota"] is None and s["pos_rmse_m"] is None and s["detect_delay_s"] is None
    assert s["false_tracks_per_min"] is None
    json.dumps(s, allow_nan=False)


# ---------------------------------------------------------------------------------------- recording


class FakeRobot:
    """What the recorder reads of a SimRobot: the oracle, the true base position, the obstacles."""

    control_period_s = 0.02
    obstacle_ids = np.array([1, 2])
    obstacle_kinds = ("human", "static")
    obstacle_dynamic = np.array([True, False])

    def __init__(self):
        self.x, self.t = 0.0, 0.0

    def true_base_position(self):
        return np.array([self.x, 0.0, 0.3])

    def oracle_tracks(self):
        v = 0.0 if self.t < 0.1 else 1.0
        return TrackSet.from_arrays([1], [[3.0, 0.0, 0.9]], [[v, 0.0, 0.0]], [0.3], ["human"]), np.zeros((1, 3))


class Source(PerceptionSource):
    name = "fake"
    needs_lidar = True

    def __init__(self):
        self.calls = 0

    def update(self, t_s, odometry, lidar, rgbd):
        self.calls += 1
        if t_s > 0.35:
            raise RuntimeError("tracker broke")
        return Perception(t_s, RobotState.at_rest(),
                          TrackSet.from_arrays([9], [[3.1, 0.0, 0.9]], [[1.0, 0.0, 0.0]], [0.3]))

    def stats(self):
        return {"calls": self.calls}


def run_recorder(every=None):
    robot, src = FakeRobot(), Source()
    rec = RecordingPerception(src, robot) if every is None else RecordingPerception(src, robot, every)
    outs = []
    for k in range(25):
        robot.t = t = k * 0.02
        robot.x = t
        try:
            outs.append(rec.update(t, None, None, None))
        except RuntimeError:
            outs.append(None)
    return rec, outs


def test_the_recorder_forwards_the_source_and_records_every_tick():
    rec, outs = run_recorder()
    assert (rec.name, rec.needs_lidar, rec.needs_camera, rec.oracle) == ("fake", True, False, False)
    assert rec.kinds == {1: "human"} and rec.calls == 25  # unknown names go to the source
    assert rec.stats() == {"calls": 25}
    assert [f["k"] for f in rec.frames] == list(range(25))
    assert rec.frame_period_s == pytest.approx(0.02)
    assert outs[5].lidar.ids.tolist() == [9]  # the controller gets the source's tracks, not the truth
    f = rec.frames[5]
    assert f["t"] == pytest.approx(0.1) and f["robot"] == pytest.approx([0.1, 0.0, 0.3])
    assert f["gt"] == [[1, 3.0, 0.0, 0.9, 1.0, 0.0, 0.0, 0.3]]  # [id, x, y, z, vx, vy, vz, r]
    assert f["hyp"] == [[9, 3.1, 0.0, 0.9, 1.0, 0.0, 0.0, 0.3]]
    assert "cam" not in f  # no camera tracks: left out
    assert rec.frames[18]["hyp"] == []  # the source raised (t > 0.35 s): no tracks that tick
    assert rec.moving_since == {1: pytest.approx(0.1)}


def test_the_recorder_can_record_every_fifth_tick():
    rec, _ = run_recorder(5)
    assert [f["k"] for f in rec.frames] == [0, 5, 10, 15, 20]
    assert rec.frame_period_s == pytest.approx(0.1)
    assert rec.moving_since == {1: pytest.approx(0.1)}  # still checked at every tick


# --------------------------------------------------------------------------------- the command


@pytest.mark.integration
def test_cli_eval_perception_with_the_oracle_is_perfect(run_cli, tmp_path):
    out = tmp_path / "evalperc"
    args = ["eval-perception", "--suite", "quick", "--trials", 1, "--perception", "privileged",
            "--workers", 1, "--out", out, "--json"]
    rc, printed, err = run_cli(*args)
    assert rc == 0, err
    s = json.loads(printed)
    for k in TOP_KEYS:
        assert k in s, k
    assert s["trials"] == 1 and s["errors"] == 0 and s["frames"] > 0 and s["gt_objects"] >= 1
    assert s["mota"] == pytest.approx(1.0) and s["idf1"] == pytest.approx(1.0)
    assert s["pos_rmse_m"] == pytest.approx(0.0, abs=1e-4) and s["vel_rmse_m_s"] == pytest.approx(0.0, abs=1e-4)
    assert s["radius_err_m"] == pytest.approx(0.0, abs=1e-4)
    assert s["false_tracks_per_min"] == 0.0 and s["detect_delay_s"] == pytest.approx(0.0)
    done, bad = read_results(out / "frames.jsonl")
    assert bad == 0 and list(done) == [0] and done[0]["scenario"] == "front_human" and done[0]["seed"] == 0
    assert json.loads((out / "campaign.json").read_text())["command"] == "eval-perception"
    # resumed: nothing runs again; other thresholds rescore the same frames
    before = (out / "frames.jsonl").read_text()
    rc, printed2, err = run_cli(*args, "--match-m", 0.3)
    assert rc == 0 and "resuming: 1 of 1" in err
    assert (out / "frames.jsonl").read_text() == before
    assert json.loads(printed2)["match_m"] == 0.3 and json.loads(printed2)["mota"] == pytest.approx(1.0)
    rc, table, err = run_cli(*args[:-1])  # without --json: a table
    assert rc == 0 and "MOTA 1.000" in table and "frames.jsonl" in table


def test_cli_eval_perception_records_a_trial_that_raises(run_cli, tmp_path, monkeypatch):
    import aprebot.eval.missions.trial

    def broken(*a, **k):
        raise RuntimeError("simulator broke")

    monkeypatch.setattr(aprebot.eval.missions.trial, "run_trial", broken)
    out = tmp_path / "evalperc"
    rc, printed, err = run_cli("eval-perception", "--suite", "quick", "--trials", 1, "--workers", 1,
                               "--out", out, "--json")
    assert rc == 1 and "simulator broke" in err
    assert json.loads(printed)["errors"] == 1 and json.loads(printed)["trials"] == 0
    assert "error" in read_results(out / "frames.jsonl")[0][0]


@pytest.mark.parametrize("extra, needle", [
    (("--range-m", 0), "--range-m"), (("--match-m", "nan"), "--match-m"), (("--trials", 0), "--trials"),
    (("--workers", 0), "--workers"), (("--seed", -1), "--seed"), (("--perception", "nope"), "privileged"),
    (("--every-ticks", 0), "--every-ticks"),
    (("--suite", "nope"), "nope"),
])
def test_cli_eval_perception_refuses_bad_options(run_cli, tmp_path, extra, needle):
    opts = {"--suite": "quick", "--trials": 1, "--out": tmp_path / "out", extra[0]: extra[1]}
    rc, out, err = run_cli("eval-perception", *[x for kv in opts.items() for x in kv])
    assert rc == 2 and needle in err, err
    assert "internal error" not in err
    assert not (tmp_path / "out" / "frames.jsonl").exists()
