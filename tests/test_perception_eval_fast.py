"""``aprebot eval-perception``: the fast-obstacle figures (release to track, early velocity error,
forecast error at closest approach, per direction), throwers and fast false tracks, on scripted
frames recorded at every 20 ms tick (no simulator run)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from aprebot.eval.perception.tracks import format_score, score
from aprebot_sim.actors.obstacles import Ball, Stick

TICK = 0.02  # s: every control tick is recorded
ROBOT = (0.0, 0.0, 0.3)  # the true robot base, standing at the origin (m, W)


def flat(rows) -> list:
    """``[id, x, y, z, vx, vy, vz, r]`` rows from (id, p, v, r) tuples."""
    return [[int(i), *map(float, p), *map(float, v), float(r)] for i, p, v, r in rows]


def state(o, t: float):
    """(id, p, v, r) of a simulator obstacle at ``t`` s."""
    p, v = o.state(t)
    return (o.id, p, v, o.radius_m)


def entry(o=None, direction=None, **params) -> dict:
    """A row's obstacle record: a simulator obstacle's kind, role and params, or hand-made ones."""
    rec = ({"kind": o.kind, "role": o.role, "params": o.to_json()} if o is not None
           else {"kind": "human", "role": "distractor", "params": params})
    if direction:
        rec["direction"] = direction
    return rec


def trial_row(duration_s: float, gt, hyp, *, obstacles: dict, kinds: dict, index: int = 0,
              robot_start=(0.0, 0.0, 0.0)) -> dict:
    """A ``frames.jsonl`` line with a frame at every tick: ``gt(t)`` and ``hyp(t)`` give (id, p, v, r)."""
    frames, moving = [], {}
    for k in range(int(round(duration_s / TICK))):
        t = round(k * TICK, 4)
        g = gt(t)
        for i, _, v, _ in g:
            if np.linalg.norm(v) > 0.05:
                moving.setdefault(str(i), t)
        frames.append({"t": t, "k": k, "robot": list(ROBOT), "gt": flat(g), "hyp": flat(hyp(t))})
    return {"index": index, "scenario": "fast", "seed": index, "clutter": False, "frame_period_s": TICK,
            "every_ticks": 1, "robot_start": dict(zip(("x_m", "y_m", "yaw_rad"), robot_start)),
            "obstacles": {str(i): o for i, o in obstacles.items()},
            "kinds": {str(i): k for i, k in kinds.items()}, "moving_since": moving, "frames": frames}


def ball(i=2, start=(4.0, 0.0, 1.0), start_s=1.0, speed=5.0):
    """A ball thrown from ``start`` at the robot (aim 0.5 m above its position), released at ``start_s``."""
    return Ball(id=i, start_m=start, aim_m=(0.0, 0.0, 0.5), speed_m_s=speed, start_s=start_s, restitution=0.6)


def tracked(o, tid: int, t0: float, t1: float = math.inf, dv=(0.0, 0.0, 0.0)):
    """A track ``tid`` exactly on ``o`` over [t0, t1) s, its velocity off by ``dv`` (m/s)."""
    def rows(t):
        if not t0 - 1e-9 <= t < t1 - 1e-9:
            return []
        i, p, v, r = state(o, t)
        return [(tid, p, v + np.asarray(dv), r)]
    return rows


# ------------------------------------------------------------------------------------- from release


def test_release_to_track_and_a_perfect_ballistic_forecast():
    """A ball released at 1.0 s, tracked exactly from 1.08 s: 0.08 s; the forecast of a perfect
    ballistic track 0.3 s before its closest approach (about 1.8 s, as it passes over the base) is exact."""
    b = ball()
    row = trial_row(2.5, lambda t: [state(b, t)], tracked(b, 50, 1.08), obstacles={2: entry(b)}, kinds={2: "ball"})
    s = score([row])
    k = s["per_kind"]["ball"]
    assert k["release_to_track_s"]["median"] == pytest.approx(0.08)
    assert k["release_to_track_s"]["p90"] == pytest.approx(0.08) and k["release_to_track_s"]["max"] == pytest.approx(0.08)
    assert k["detect_delay_s"] == pytest.approx(0.06)  # from its first moving tick (1.02 s), as before
    assert k["gt_objects"] == 1 and k["never_detected"] == 0
    assert k["vel_rmse_first_0_3s_m_s"] == pytest.approx(0.0)
    assert k["forecast_err_at_closest_m"] == pytest.approx(0.0, abs=1e-3) and k["forecast_missing"] == 0
    (o,) = k["per_object"]
    ts = np.round(np.arange(1.0, 2.5, TICK), 4)
    d = [np.linalg.norm(b.state(t)[0] - ROBOT) for t in ts]  # 3-D, to the base
    assert o["t_closest_s"] == pytest.approx(ts[int(np.argmin(d))]) and o["closest_m"] == pytest.approx(min(d), abs=1e-3)
    assert 1.78 < o["t_closest_s"] < 1.86
    assert o["release_s"] == 1.0 and o["first_match_s"] == pytest.approx(1.08) and o["direction"] == "front"
    assert o["trial"] == 0 and o["id"] == 2
    assert k["per_direction"]["front"]["release_to_track_s"]["median"] == pytest.approx(0.08)
    assert s["false_tracks"] == 0 and s["false_fast_tracks"] == 0
    json.dumps(s, allow_nan=False)


def test_early_velocity_error_and_the_forecast_error_it_makes():
    """Velocity off by (0.3, 0.4, 0) m/s: RMSE 0.5 m/s over the first 0.3 s; the 0.3 s forecast is
    off by 0.5 · 0.3 = 0.15 m (horizontal: the ballistic height is the same)."""
    b = ball()
    row = trial_row(2.5, lambda t: [state(b, t)], tracked(b, 50, 1.08, dv=(0.3, 0.4, 0.0)),
                    obstacles={2: entry(b)}, kinds={2: "ball"})
    k = score([row])["per_kind"]["ball"]
    assert k["vel_rmse_first_0_3s_m_s"] == pytest.approx(0.5)
    assert k["forecast_err_at_closest_m"] == pytest.approx(0.15, abs=1e-3)


def test_a_track_lost_before_the_forecast_tick_is_forecast_missing():
    b = ball()
    row = trial_row(2.5, lambda t: [state(b, t)], tracked(b, 50, 1.08, 1.3), obstacles={2: entry(b)},
                    kinds={2: "ball"})
    k = score([row])["per_kind"]["ball"]
    assert k["forecast_missing"] == 1 and k["forecast_err_at_closest_m"] is None
    assert k["per_object"][0]["forecast_err_m"] is None
    assert k["release_to_track_s"]["median"] == pytest.approx(0.08)  # it was tracked, for a while
    # only the matched ticks within 0.3 s of the first match: [1.08, 1.28]
    assert k["vel_rmse_first_0_3s_m_s"] == pytest.approx(0.0)


def test_a_stick_tip_forecast_is_straight():
    """A stick poked at 2 m/s from 1.0 s, its tip passing 0.3 m from the robot at about 2.58 s:
    the straight forecast of a perfect track is exact (it only slows down after that)."""
    st = Stick(id=3, start_xy_m=(3.0, 0.3), aim_xy_m=(0.0, 0.3), height_m=0.4, speed_m_s=2.0, start_s=1.0)
    row = trial_row(3.2, lambda t: [state(st, t)], tracked(st, 7, 1.2), obstacles={3: entry(st)},
                    kinds={3: "stick"})
    k = score([row])["per_kind"]["stick"]
    assert k["release_to_track_s"]["max"] == pytest.approx(0.2)
    assert k["per_object"][0]["t_closest_s"] == pytest.approx(st.aim_time_s, abs=0.011)
    assert k["forecast_err_at_closest_m"] == pytest.approx(0.0, abs=2e-3)


# -------------------------------------------------------------------------------------------- throwers


THROWER = {1: entry(xy_m=[4.3, 0.0], yaw_rad=math.pi, holds_id=2)}  # as aprebot_sim.actors.obstacles.Thrower.to_json
THROWER_GT = (1, (4.3, 0.0, 0.9), (0.0, 0.0, 0.0), 0.25)


@pytest.mark.parametrize("in_truth", [True, False], ids=["thrower-in-truth", "thrower-from-params"])
def test_a_track_on_the_thrower_is_neither_a_match_nor_a_false_track(in_truth):
    """The ball leaves the hand of a standing thrower 0.3 m from its axis. Track 60 sits on the
    thrower, track 61 between them, nearer the thrower once the ball flies (0.22 m from the ball
    at 1.02 s, 0.18 m from the thrower): both are the thrower's, don't care. The ball's own track
    starts at 1.08 s. Without the thrower in the truth (a static body) its standing point is used."""
    b = ball()
    gt = lambda t: ([THROWER_GT] if in_truth else []) + [state(b, t)]
    on_thrower = [(60, (4.28, 0.0, 0.9), (0.0, 0.0, 0.0), 0.25), (61, (4.12, 0.0, 1.0), (0.0, 0.0, 0.0), 0.2)]
    hyp = lambda t: on_thrower + tracked(b, 50, 1.08)(t)
    row = trial_row(2.5, gt, hyp, obstacles={**THROWER, 2: entry(b)}, kinds={1: "human", 2: "ball"})
    s = score([row])
    k = s["per_kind"]["ball"]
    assert k["release_to_track_s"]["median"] == pytest.approx(0.08)
    assert s["false_tracks"] == 0 and s["mot"]["num_false_positives"] == 0
    assert s["gt_objects"] == 1 and "human" not in s["per_kind"]  # the thrower never counts
    assert k["matches"] == 71 and s["mot"]["num_misses"] == 3  # 1.08 .. 2.48 s matched; 1.02 .. 1.06 s missed
    assert s["per_speed_band"]["0-0.15"]["people"] == 0  # nor is it a person walking
    # a track nearer the ball than the thrower right after the release is the ball's
    hyp2 = lambda t: on_thrower[:1] + tracked(b, 50, 1.02)(t)
    s = score([trial_row(2.5, gt, hyp2, obstacles={**THROWER, 2: entry(b)}, kinds={1: "human", 2: "ball"})])
    assert s["per_kind"]["ball"]["release_to_track_s"]["median"] == pytest.approx(0.02)


def test_without_the_thrower_rule_the_cluster_track_would_be_credited():
    """The same scene with the thrower recorded as an ordinary moving person that is out of the
    truth: track 61 (0.22 m from the ball at 1.02 s) then matches the ball at once."""
    b = ball()
    hyp = lambda t: [(61, (4.12, 0.0, 1.0), (0.0, 0.0, 0.0), 0.2)] + tracked(b, 50, 1.08)(t)
    row = trial_row(2.5, lambda t: [state(b, t)], hyp, obstacles={2: entry(b)}, kinds={2: "ball"})
    assert score([row])["per_kind"]["ball"]["release_to_track_s"]["median"] == pytest.approx(0.02)


# ---------------------------------------------------------------------------- counts and directions


def test_never_detected_and_the_per_direction_split():
    """Front ball tracked from 1.08 s, left ball (released 1.5 s) never; a ball released after the
    trial's end and one that stays beyond 8 m are not counted."""
    front, left = ball(2), ball(3, start=(0.0, 4.0, 1.0), start_s=1.5)
    late = ball(4, start=(-4.0, 0.0, 1.0), start_s=5.0)
    far = Ball(id=5, start_m=(12.0, 3.0, 1.0), aim_m=(20.0, 3.0, 0.5), speed_m_s=2.0, start_s=0.5)
    objs = (front, left, late, far)
    gt = lambda t: [state(o, t) for o in objs]
    row = trial_row(2.5, gt, tracked(front, 50, 1.08), obstacles={o.id: entry(o) for o in objs},
                    kinds={o.id: "ball" for o in objs})
    s = score([row])
    k = s["per_kind"]["ball"]
    assert k["gt_objects"] == 2 and k["never_detected"] == 1 and s["never_detected"] == 1
    assert k["forecast_missing"] == 1  # the left ball has no track
    d = k["per_direction"]
    assert list(d)[:4] == ["front", "left", "rear", "right"]
    assert (d["front"]["gt_objects"], d["front"]["never_detected"]) == (1, 0)
    assert (d["left"]["gt_objects"], d["left"]["never_detected"]) == (1, 1)
    assert d["left"]["release_to_track_s"]["median"] is None
    assert d["rear"]["gt_objects"] == 0 and d["right"]["gt_objects"] == 0
    assert d["front"]["release_to_track_s"]["median"] == pytest.approx(0.08)
    assert [o["id"] for o in k["per_object"]] == [2, 3]
    # the robot facing +y: the front ball is on its right, the left one in front
    turned = trial_row(2.5, gt, tracked(front, 50, 1.08), obstacles={o.id: entry(o) for o in objs},
                       kinds={o.id: "ball" for o in objs}, robot_start=(0.0, 0.0, math.pi / 2))
    d = score([turned])["per_kind"]["ball"]["per_direction"]
    assert d["right"]["gt_objects"] == 1 and d["front"]["never_detected"] == 1
    # a recorded direction is taken as it is
    row["obstacles"]["3"]["direction"] = "rear"
    assert score([row])["per_kind"]["ball"]["per_direction"]["rear"]["never_detected"] == 1
    lines = format_score(s, "test").splitlines()
    head = next(i for i, ln in enumerate(lines) if "fast obstacles: release to the first matched tick" in ln)
    fast = [ln.split() for ln in lines[head + 2:]]
    assert fast[0][:5] == ["ball", "2", "1", "0.08", "0.08"]
    assert fast[1][:5] == ["front", "1", "0", "0.08", "0.08"] and fast[2][:4] == ["left", "1", "1", "-"]
    assert not any(ln[:1] == ["rear"] for ln in fast)  # empty directions left out


def test_release_to_track_over_several_objects():
    """Median, p90 and max over the objects of two trials: delays 0.04, 0.08, 0.2 s."""
    rows = []
    for index, delay in enumerate((0.04, 0.08, 0.2)):
        b = ball()
        rows.append(trial_row(2.5, lambda t, b=b: [state(b, t)], tracked(b, 50, 1.0 + delay), index=index,
                              obstacles={2: entry(b)}, kinds={2: "ball"}))
    r = score(rows)["per_kind"]["ball"]["release_to_track_s"]
    assert r["median"] == pytest.approx(0.08) and r["max"] == pytest.approx(0.2)
    assert r["p90"] == pytest.approx(float(np.percentile([0.04, 0.08, 0.2], 90)))


def test_fast_false_tracks_are_counted_apart_and_tracks_on_throwers_are_not_false():
    b = ball()
    fast = lambda t: (70, (-3.0 + 3.0 * t, -5.0, 0.5), (3.0, 0.0, 0.0), 0.1)  # 3 m/s, far from anything
    slow = lambda t: (71, (2.0, 5.0 + 0.5 * t, 0.5), (0.0, 0.5, 0.0), 0.1)
    twitchy = lambda t: (72, (4.25, 0.05, 0.9), (3.0, 0.0, 0.0), 0.25)  # a fast track on the thrower
    hyp = lambda t: [fast(t), slow(t), twitchy(t)] + tracked(b, 50, 1.08)(t)
    row = trial_row(2.5, lambda t: [THROWER_GT, state(b, t)], hyp, obstacles={**THROWER, 2: entry(b)},
                    kinds={1: "human", 2: "ball"})
    s = score([row])
    assert s["false_tracks"] == 2 and s["false_fast_tracks"] == 1
    assert "2 = " in format_score(s, "t") and "1 faster than 2 m/s" in format_score(s, "t")


# ------------------------------------------------------------------------------- one closed-loop trial


@pytest.mark.integration
def test_a_thrown_ball_with_the_oracle_is_tracked_from_the_first_tick_after_its_release(monkeypatch):
    """``quick`` trial 2 (``thrown_ball_any``) recorded as eval-perception records it, with the
    privileged (oracle) mode: matched at the first tick after the release, the forecast exact
    (the planner's ballistic model is the simulator's), and nothing else counted."""
    from aprebot.config import load_config
    from aprebot.eval.missions import campaign
    from aprebot.eval.perception.tracks import _run_one
    from aprebot.paths import default_tree_path

    monkeypatch.setitem(campaign._WORKER, "config", load_config([], []))
    row = _run_one({"index": 2, "suite": "quick", "base_seed": 0, "perception": "privileged",
                    "tree": str(default_tree_path())})
    assert "error" not in row, row.get("trace")
    assert row["scenario"] == "thrown_ball_any" and row["every_ticks"] == 1 and row["frame_period_s"] == TICK
    assert row["forecast_restitution"] == 0.6 and set(row["robot_start"]) == {"x_m", "y_m", "yaw_rad"}
    (bid,) = [i for i, o in row["obstacles"].items() if o["kind"] == "ball"]
    assert row["obstacles"][bid]["direction"] in ("front", "left", "rear", "right")
    s = score([row])
    k = s["per_kind"]["ball"]
    assert s["gt_objects"] == 1 and s["false_tracks"] == 0 and s["mota"] == pytest.approx(1.0)
    assert 0 < k["release_to_track_s"]["max"] <= TICK + 1e-6
    assert k["vel_rmse_first_0_3s_m_s"] == pytest.approx(0.0, abs=1e-3)
    assert k["forecast_missing"] == 0 and k["forecast_err_at_closest_m"] == pytest.approx(0.0, abs=2e-3)
    json.dumps(s, allow_nan=False)
