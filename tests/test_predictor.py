"""The short-horizon predictor: history buffer, constant-velocity fallback, the ONNX model, the
PredictingSource wrapper, the config switch, eval-predictor's JSON and train predictor --quick."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aprebot.config import load_config
from aprebot.core.messages import Perception, RobotState, TrackSet
from aprebot.perception.base import PerceptionSource
from aprebot.perception.predict.features import (CLASSES, N_FEATURES, LocalFrame, class_onehot, step_features)
from aprebot.perception.predict.history import TrackHistory
from aprebot.perception.predict.model import LstmPredictor, PredictorModelError, builtin_model_path, constant_velocity
from aprebot.perception.predict.source import PredictingSource, load_predictor


def predicting(*sets: str):
    """The default configuration with ``prediction.KEY=VALUE`` overrides (``sets``: "KEY=VALUE")."""
    return load_config(sets=[f"prediction.{s}" for s in sets])


G = 9.81


def _tracks(ids, p, v, r=None, labels=()):
    p = np.asarray(p, float).reshape(-1, 3)
    return TrackSet.from_arrays(ids, p, np.asarray(v, float).reshape(-1, 3),
                                np.full(len(ids), 0.2) if r is None else r, labels)


# ------------------------------------------------------------------------------------ history


def test_history_resamples_on_the_fixed_step_and_pads_short_histories():
    h = TrackHistory(keep_s=1.0, max_gap_s=0.3)
    for k, t in enumerate([0.0, 0.04, 0.10, 0.14, 0.20]):  # 20 Hz frames on 50 Hz ticks: 40/60 ms apart
        h.add(t, _tracks([7], [[t * 2.0, 0, 0.5]], [[2.0, 0, 0]]))
    p, v, valid = h.grid([7, 99], 0.20, 6, 0.05)
    assert valid[0].tolist() == [False, True, True, True, True, True]  # 0.20 − 5·0.05 < first sample
    np.testing.assert_allclose(p[0, 1:, 0], [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-9)  # x = 2 m/s · t
    np.testing.assert_allclose(v[0, valid[0], 0], 2.0)
    assert not valid[1].any()  # an id without a history is all padding
    assert h.steps(7, 0.20, 0.05) == 5


def test_history_ids_come_and_go_and_a_gap_restarts_the_history():
    h = TrackHistory(keep_s=0.5, max_gap_s=0.3)
    h.add(0.0, _tracks([1, 2], [[0, 0, 0], [5, 0, 0]], [[0, 0, 0], [0, 0, 0]]))
    h.add(0.05, _tracks([1], [[0.1, 0, 0]], [[2, 0, 0]]))
    assert h.ids() == [1, 2]
    h.add(0.40, _tracks([1], [[0.8, 0, 0]], [[2, 0, 0]]))  # id 2 unseen for 0.4 s > max_gap: forgotten
    assert h.ids() == [1]
    assert h.restarts == 1  # id 1 was unseen for 0.35 s: its history starts again at 0.40 s
    _, _, valid = h.grid([1], 0.40, 4, 0.05)
    assert valid[0].tolist() == [False, False, False, True]
    h.add(0.45, _tracks([3], [[np.nan, 0, 0]], [[0, 0, 0]]))  # non-finite states never enter
    assert 3 not in h


def test_history_keeps_only_the_window():
    h = TrackHistory(keep_s=0.2, max_gap_s=0.3)
    for k in range(20):
        h.add(0.05 * k, _tracks([1], [[0.05 * k, 0, 0]], [[1, 0, 0]]))
    assert len(h._t[1]) <= 6
    _, _, valid = h.grid([1], 0.95, 4, 0.05)
    assert valid.all()


# ------------------------------------------------------------------------------- features, CV


def test_local_frame_round_trips_and_points_the_line_of_sight_along_x():
    rng = np.random.default_rng(0)
    p_ref = rng.uniform(-5, 5, (6, 3))
    robot = rng.uniform(-1, 1, (6, 2))
    f = LocalFrame(p_ref, robot, np.zeros(6))
    pts = rng.normal(size=(6, 4, 3))
    np.testing.assert_allclose(f.position_to_world(f.position_to_local(pts)), pts, atol=1e-12)
    # the robot lies on the local −x axis at the range
    robot3 = np.concatenate([robot, p_ref[:, 2:]], axis=1)[:, None]
    loc = f.position_to_local(robot3)[:, 0]
    np.testing.assert_allclose(loc[:, 0], -f.range_m, atol=1e-9)
    np.testing.assert_allclose(loc[:, 1], 0.0, atol=1e-9)


def test_torch_features_mirror_the_runtime_features():
    torch = pytest.importorskip("torch")
    from aprebot.train.predictor.model import step_features_torch

    rng = np.random.default_rng(1)
    p, v = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    z, r = rng.uniform(0, 2, 5), rng.uniform(0.5, 6, 5)
    valid, pred = np.array([1, 1, 0, 1, 1.0]), np.array([0, 1, 0, 1, 0.0])
    oh = class_onehot(["human", "", "ball", "stick", "kite"])
    a = step_features(p[:, None], v[:, None], z, r, valid[:, None], pred[:, None], oh)[:, 0]
    t = lambda x: torch.as_tensor(x, dtype=torch.float32)  # noqa: E731
    b = step_features_torch(t(p), t(v), t(z), t(r), t(valid), t(pred), t(oh)).numpy()
    assert a.shape == (5, N_FEATURES)
    np.testing.assert_allclose(a, b, atol=1e-5)
    assert oh[4, CLASSES.index("unknown")] == 1.0


def test_constant_velocity_rollout():
    p, v = constant_velocity(np.array([[1.0, 2.0, 0.5]]), np.array([[1.0, -2.0, 0.0]]), 3, 0.05)
    np.testing.assert_allclose(p[0, -1], [1.15, 1.7, 0.5])
    np.testing.assert_allclose(v[0], [[1, -2, 0]] * 3)


# ----------------------------------------------------------------------------- the ONNX model


def _ballistic_histories(n: int, seed: int, H: int = 8, K: int = 10, noise_m: float = 0.03, vel_noise: float = 0.4):
    """Noisy reported histories of balls in flight (what the tracker reports) and the truth ahead."""
    rng = np.random.default_rng(seed)
    t = 0.05 * np.arange(-(H - 1), K + 1)
    hp, hv, tp = [], [], []
    for _ in range(n):
        phi = rng.uniform(-math.pi, math.pi)
        d = rng.uniform(2.5, 5.0)
        speed = rng.uniform(3, 8)
        p0 = np.array([d * math.cos(phi), d * math.sin(phi), rng.uniform(1.0, 1.6)])
        v0 = np.array([-speed * math.cos(phi), -speed * math.sin(phi), rng.uniform(0.0, 2.0)])
        P = p0 + v0 * t[:, None] + np.outer(0.5 * t * t, [0, 0, -G])
        V = v0 + np.outer(t, [0, 0, -G])
        hp.append(P[:H] + rng.normal(0, noise_m, (H, 3)))
        hv.append(V[:H] + rng.normal(0, vel_noise, (H, 3)))
        tp.append(P[H:])
    return np.array(hp), np.array(hv), np.array(tp)


#: 115 held-out samples of balls in flight or bouncing, as the LiDAR pipeline reported them in the
#: simulator (``runs/predictor-eval``, seeds 50000-50001 of thrown_ball_any, rear_ball, lateral_ball;
#: never trained on): the resampled history and the true position 0.3 s after it.
BALLS = Path(__file__).parent / "data" / "predictor_balls.npz"


@pytest.mark.skipif(not builtin_model_path().is_file(), reason="no builtin predictor model (aprebot train predictor)")
def test_builtin_model_loads_and_beats_constant_velocity_on_thrown_balls():
    pred = LstmPredictor(builtin_model_path())
    assert pred.step_s == 0.05 and pred.hidden > 0
    with np.load(BALLS) as z:
        d = {k: z[k].astype(np.float64) if z[k].dtype != bool else z[k] for k in z.files}
    n = len(d["hist_p"])
    lp, _ = pred.rollout(d["hist_p"], d["hist_v"], d["valid"], class_onehot(["ball"] * n), d["robot_xy"],
                         d["ground_z"], 6)
    cv, _ = constant_velocity(d["hist_p"][:, -1], d["hist_v"][:, -1], 6)
    err = lambda p: float(np.sqrt(np.mean(np.sum((p[:, 5] - d["true_p_03"]) ** 2, axis=1))))  # noqa: E731 — at 0.3 s
    assert np.all(np.isfinite(lp))
    assert err(lp) < 0.7 * err(cv), (err(lp), err(cv))


def test_a_missing_or_broken_model_file_is_refused_with_its_name(tmp_path):
    with pytest.raises(PredictorModelError, match="no such predictor model"):
        LstmPredictor(tmp_path / "none.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(PredictorModelError, match="bad.onnx: not a usable ONNX model"):
        LstmPredictor(bad)


def test_an_unusable_model_is_logged_once_and_the_source_predicts_at_constant_velocity(tmp_path):
    logs = []

    class _Log:
        def warning(self, event, **kw):
            logs.append((event, kw))

    assert load_predictor(str(tmp_path / "none.onnx"), logger=_Log()) is None
    assert len(logs) == 1 and logs[0][0] == "predictor_model_unusable" and "none.onnx" in logs[0][1]["reason"]
    src = PredictingSource(_Scripted(), None, predicting("latency_s=0.2"))
    out = _run(src, 5)[-1]
    raw = _Scripted().update(out.t, None, None, None)
    np.testing.assert_allclose(out.lidar.p, raw.lidar.p + 0.2 * raw.lidar.v)
    assert src.counts["predict_lstm"] == 0 and src.counts["predict_cv"] == 5 * 3


# ----------------------------------------------------------------------- PredictingSource


class _Scripted(PerceptionSource):
    """Reports a track moving at 2 m/s in x (plus a camera track, a static map) at every tick."""

    name = "scripted"
    needs_lidar = True

    def __init__(self):
        self.static_xy = np.array([[3.0, 3.0]])

    def update(self, t_s, odometry, lidar, rgbd):
        lid = _tracks([4, 5], [[5.0 - 2.0 * t_s, 0.0, 0.9], [0.0, 3.0, 0.9]], [[-2.0, 0, 0], [0, 0, 0]],
                      r=np.array([0.25, 0.3]), labels=("", "human"))
        cam = _tracks([4], [[5.0 - 2.0 * t_s, 0.05, 0.9]], [[-2.0, 0, 0]], r=np.array([0.22]), labels=("human",))
        return Perception(t_s, RobotState.at_rest(), lid, cam, self.static_xy)

    def stats(self):
        return {"scripted": 1}


def _run(source, ticks, frame_every=1, dt=0.02):
    outs = []
    for k in range(ticks):
        t = k * dt
        outs.append(source.update(t, None, object() if k % frame_every == 0 else None, None))
    return outs


def test_predicting_source_forwards_by_the_latency_and_passes_everything_else_through():
    src = PredictingSource(_Scripted(), None, predicting("latency_s=0.2", "min_history_steps=3"))  # no model: constant velocity
    out = _run(src, 10)[-1]
    raw = _Scripted().update(out.t, None, None, None)
    np.testing.assert_allclose(out.lidar.p, raw.lidar.p + raw.lidar.v * 0.2, atol=1e-9)
    np.testing.assert_allclose(out.camera.p, raw.camera.p + raw.camera.v * 0.2, atol=1e-9)
    assert out.lidar.ids.tolist() == [4, 5] and out.camera.ids.tolist() == [4]
    np.testing.assert_array_equal(out.lidar.r, raw.lidar.r)
    assert out.lidar.labels == raw.lidar.labels and out.camera.labels == ("human",)
    np.testing.assert_array_equal(out.static_xy, raw.static_xy)
    np.testing.assert_array_equal(out.robot.p, raw.robot.p)
    assert out.robot.yaw == raw.robot.yaw and out.t == raw.t
    assert src.name == "scripted" and src.needs_lidar and not src.oracle
    assert src.stats()["scripted"] == 1 and src.stats()["predict_frames"] == 10
    assert src.stats()["predict_model_missing"] == 1


def test_predicting_source_predicts_once_per_frame_and_interpolates_between():
    src = PredictingSource(_Scripted(), None, predicting("latency_s=0.1"))
    outs = _run(src, 9, frame_every=3)
    assert src.counts["predict_frames"] == 3
    # between frames the rollout made at the frame is read at t + latency: the same track states
    for o in outs:
        np.testing.assert_allclose(o.lidar.p[0, 0], 5.0 - 2.0 * (o.t + 0.1), atol=1e-9)


@pytest.mark.skipif(not builtin_model_path().is_file(), reason="no builtin predictor model")
def test_predicting_source_uses_the_lstm_once_the_history_is_long_enough():
    pred = LstmPredictor(builtin_model_path())
    src = PredictingSource(_Scripted(), pred, predicting("latency_s=0.2", "min_history_steps=3"))
    _run(src, 2)
    assert src.counts["predict_lstm"] == 0  # 2 ticks: too short a history -> constant velocity
    _run(src, 1)
    out = _run(src, 30, frame_every=3)[-1]
    assert src.counts["predict_lstm"] > 0
    raw = _Scripted().update(out.t, None, None, None)
    # a person walking straight at 2 m/s: the prediction lands near the constant-velocity one
    assert np.linalg.norm(out.lidar.p[0, :2] - (raw.lidar.p[0, :2] + raw.lidar.v[0, :2] * 0.2)) < 0.25


def test_the_switch_off_gives_the_raw_states(monkeypatch, cfg):
    from aprebot.core.frames import rig_from_config
    from aprebot.perception import base
    from aprebot.perception.modes import build_perception

    monkeypatch.setitem(base.MODES, "test_scripted", (lambda cfg, rig, oracle: _Scripted(), "scripted", False))
    on = cfg
    off = load_config(files=["config/ablations/no_prediction.yaml"])
    assert on.prediction.enabled and not off.prediction.enabled
    rig = rig_from_config(on)
    assert isinstance(build_perception("test_scripted", on, rig), PredictingSource)
    raw = build_perception("test_scripted", off, rig)
    assert isinstance(raw, _Scripted)
    a = build_perception("test_scripted", on, rig).update(0.5, None, object(), None)
    b = raw.update(0.5, None, object(), None)
    assert not np.allclose(a.lidar.p, b.lidar.p)
    assert build_perception("test_scripted", on, rig, predict=False).__class__ is _Scripted


# -------------------------------------------------------------------- eval-predictor's JSON


def _fake_record(path, scenario: str, seed: int):
    """A recording in record_trial's format: one obstacle of the scenario's kind, tracked with noise."""
    from aprebot.eval.perception.predictor_data import EVAL_SCENARIOS

    rng = np.random.default_rng(seed)
    cls = EVAL_SCENARIOS[scenario]
    kind = {"human": "human", "human_accelerating": "human", "ball": "ball", "stick": "stick"}[cls]
    tt = np.round(np.arange(0, 3.0, 0.02), 6)
    if kind == "ball":
        P = np.stack([4 - 5 * tt, 0 * tt, np.maximum(1.2 + 1.0 * tt - 0.5 * G * tt ** 2, 0.11)], 1)
        V = np.stack([-5 + 0 * tt, 0 * tt, 1.0 - G * tt], 1)
    else:
        speed = 1.0 + (1.5 * (tt > 1.5) if cls == "human_accelerating" else 0.0)
        x = 4 - np.cumsum(speed * 0.02 * np.ones_like(tt))
        P = np.stack([x, 0 * tt, 0.9 + 0 * tt], 1)
        V = np.stack([-speed * np.ones_like(tt), 0 * tt, 0 * tt], 1)
    frames = [k for k in range(len(tt)) if round(tt[k] / 0.02) % 5 in (0, 2)]  # 20 Hz on the 50 Hz ticks
    fp = P[frames] + rng.normal(0, 0.03, (len(frames), 3))
    fv = V[frames] + rng.normal(0, 0.2, (len(frames), 3))
    rec = {"format": 1, "scenario": scenario, "seed": seed, "truth_t": tt, "truth_p": P[:, None], "truth_v": V[:, None],
           "gt_ids": np.array([1]), "gt_kinds": np.array([kind]), "frame_t": tt[frames],
           "frame_n": np.ones(len(frames), dtype=np.int64), "frame_odom": np.tile([0.0, 0.0, 0.3, 0.0], (len(frames), 1)),
           "track_id": np.full(len(frames), 3), "track_p": fp, "track_v": fv, "track_r": np.full(len(frames), 0.2),
           "accel": np.array([[1.5, 1.8]]) if cls == "human_accelerating" else np.array([[np.nan, np.nan]])}
    np.savez_compressed(path, **rec)


@pytest.mark.integration
def test_eval_predictor_json_shape_on_a_tiny_cached_set(tmp_path, capsys):
    pytest.importorskip("filterpy")
    from aprebot.cli.main import main
    from aprebot.eval.perception.predictor import CLASSES as EVAL_CLASSES, METHODS, eval_jobs

    for name, seed in eval_jobs(1):
        _fake_record(tmp_path / f"{name}-s{seed}.npz", name, seed)
    model = builtin_model_path()
    args = ["eval-predictor", "--trials", "1", "--data", str(tmp_path), "--json", "--workers", "1"]
    if not model.is_file():
        pytest.skip("no builtin predictor model")
    assert main(args) == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) == {"classes", "samples"} and res["samples"] > 0
    assert set(res["classes"]) == set(EVAL_CLASSES)
    for cls in EVAL_CLASSES:
        assert set(res["classes"][cls]) == set(METHODS)
        for meth in METHODS:
            row = res["classes"][cls][meth]
            assert set(row) == {"0.05", "0.3", "0.5"}
            assert all(isinstance(x, float) and x >= 0 for x in row.values())
    # constant velocity misses gravity: on the ball the known-gravity Kalman filter beats it at 0.5 s
    ball = res["classes"]["ball"]
    assert ball["kf"]["0.5"] < ball["cv"]["0.5"]


def test_kalman_baseline_knows_gravity_for_a_ball():
    pytest.importorskip("filterpy")
    from aprebot.eval.perception.predictor import kf_predict

    hp, hv, tp = _ballistic_histories(8, seed=5, noise_m=0.01, vel_noise=0.1)
    valid = np.ones(hp.shape[:2], dtype=bool)
    kf = np.stack([kf_predict(hp[i], hv[i], valid[i], True, 6, 0.0) for i in range(len(hp))])
    cv, _ = constant_velocity(hp[:, -1], hv[:, -1], 6)
    e_kf = np.sqrt(np.mean(np.sum((kf[:, 5] - tp[:, 5]) ** 2, 1)))
    e_cv = np.sqrt(np.mean(np.sum((cv[:, 5] - tp[:, 5]) ** 2, 1)))
    assert e_kf < 0.5 * e_cv


@pytest.mark.slow
def test_train_predictor_quick_end_to_end(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("mujoco")
    from aprebot.cli.main import main

    out = tmp_path / "p.onnx"
    assert main(["train", "predictor", "--quick", "--out", str(out), "--data", str(tmp_path / "data"),
                 "--workers", "1"]) == 0
    card = json.loads(out.with_suffix(".json").read_text())
    assert card["parameters"] > 10_000 and card["data"]["samples"] > 0
    assert out.with_suffix(".md").read_text().startswith("# p.onnx")
    from aprebot.core.model_hash import check_model_hash, file_sha256

    assert card["sha256"] == file_sha256(out) == check_model_hash(out)  # the card holds the model's hash
    assert LstmPredictor(out).card["seed"] == 0


class _Incoming(PerceptionSource):
    """A ball-like track 1.5 m in front of a robot at rest, coming straight at it at 6 m/s, and a
    person 3 m to its side, 1 m behind, walking past it at 1 m/s."""

    name = "incoming"
    needs_lidar = True

    def update(self, t_s, odometry, lidar, rgbd):
        lid = _tracks([1, 2], [[1.5 - 6.0 * t_s, 0.0, 0.3], [-1.0 + 1.0 * t_s, 3.0, 0.9]], [[-6.0, 0, 0], [1.0, 0, 0]],
                      r=np.array([0.11, 0.25]))
        return Perception(t_s, RobotState.at_rest(z=0.3), lid)


def test_a_prediction_stops_at_the_closest_approach_never_past_the_robot():
    # 0.37 s at 6 m/s is 2.2 m: the ball would be predicted 0.7 m behind the robot, leaving
    src = PredictingSource(_Incoming(), None, predicting("latency_s=0.37"))
    out = src.update(0.0, None, object(), None)
    ball, person = out.lidar.p
    assert np.linalg.norm(ball - [0.0, 0.0, 0.3]) < 0.02  # at the robot, where it will hit
    np.testing.assert_allclose(out.lidar.v[0], [-6.0, 0, 0])
    np.testing.assert_allclose(person, [-0.63, 3.0, 0.9], atol=1e-9)  # closest in 1 s: forwarded
    # the rollout held at the closest approach is not extrapolated on between frames
    later = src.update(0.1, None, None, None)
    assert np.linalg.norm(later.lidar.p[0] - [0.0, 0.0, 0.3]) < 0.02


@pytest.mark.skipif(not builtin_model_path().is_file(), reason="no builtin predictor model")
def test_the_lstm_rollout_also_stops_at_the_closest_approach():
    src = PredictingSource(_Incoming(), LstmPredictor(builtin_model_path()), predicting("latency_s=0.37"))
    for k in range(6):
        out = src.update(0.05 * k - 0.25, None, object(), None)
    assert src.counts["predict_lstm"] > 0
    d_now = np.linalg.norm(_Incoming().update(out.t, None, None, None).lidar.p[0, :2])
    d_pred = np.linalg.norm(out.lidar.p[0, :2])
    assert d_pred < 0.3 and d_pred < d_now  # nearer than now, yet not predicted far past the robot
    # the predicted ball is not receding from the robot (Eq. 1 would then give it no closing speed)
    assert np.dot(out.lidar.p[0, :2], out.lidar.v[0, :2]) <= 0.05 or d_pred < 0.15
