"""``aprebot eval-predictor``: the short-horizon predictor on held-out trajectories, against
constant velocity and a constant-acceleration Kalman filter; and the latency it predicts over.

The held-out set is recorded once (:mod:`aprebot.eval.perception.predictor_data`: the LiDAR pipeline's
tracks with the tree in the loop, beside the truth) from the ``paper`` suite's scenarios at seeds
:data:`EVAL_BASE_SEED` + i (training uses other seeds), into ``runs/predictor-eval/`` (a trial per
file: it resumes, and re-scoring reruns nothing). Every sample of a track matched to a moving
obstacle of a scored class is predicted from its history by

- ``lstm``: the runtime's :class:`~aprebot.perception.predict.model.LstmPredictor` (the class is
  given, as the camera would; a history shorter than ``prediction.min_history_steps`` falls back to
  constant velocity, as at runtime);
- ``cv``: constant velocity from the track's own reported velocity;
- ``kf``: a ``filterpy.kalman.KalmanFilter``, constant acceleration per axis (white-noise jerk,
  σ 0.5 m/s³: the best of 0.3 … 15 on training trials), run over the same resampled history; for a
  ball the vertical acceleration is gravity, known and fixed, and the prediction does not sink
  below the lowest height in its history;

and scored by the position RMSE (3-D, m) at 0.05, 0.3 and 0.5 s per class (``human``,
``human_accelerating`` — the samples of ``accelerating_human`` whose horizon meets the speed-up —
``ball``, ``stick``).
"""

from __future__ import annotations

import math
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from aprebot.core.physics import GRAVITY_M_S2
from aprebot.eval.perception.predictor_data import EVAL_SCENARIOS, Samples, build_samples, load_record
from aprebot.perception.predict.features import STEP_S, class_onehot
from aprebot.perception.predict.model import constant_velocity

__all__ = ["EVAL_DIR", "EVAL_BASE_SEED", "HORIZONS_S", "CLASSES", "METHODS", "eval_jobs", "train_jobs",
           "generate", "collect_samples", "score", "effective_lag", "format_score", "kf_predict", "measure_latency", "format_latency"]

EVAL_DIR = "runs/predictor-eval"
EVAL_BASE_SEED = 50_000
#: Training scenario trials use seeds from here (the eval campaigns use 0-49 and 1000-1049).
TRAIN_SCENARIO_SEED = 20_000
HORIZONS_S = (0.05, 0.3, 0.5)
CLASSES = ("human", "human_accelerating", "ball", "stick")
METHODS = ("lstm", "cv", "kf")
HORIZON_STEPS = 10  # 0.5 s at 0.05 s
G_M_S2 = GRAVITY_M_S2


# ------------------------------------------------------------------------------------ data sets


def eval_jobs(per_scenario: int, base_seed: int = EVAL_BASE_SEED) -> list[tuple[str, int]]:
    """(scenario, seed) of the held-out trials: each scored scenario at ``base_seed`` + i."""
    return [(name, base_seed + i) for i in range(per_scenario) for name in EVAL_SCENARIOS]


def train_jobs(trials: int, seed: int = 0) -> list[tuple[str, int]]:
    """(scenario or 'wander', seed) of the training trials: of ``trials``, 3 of 5 wanderer scenes, the
    rest the ``full`` suite's scenario files in turn; then ``trials // 8`` more ``accelerating_human``
    (sudden speed-ups are rare otherwise); all at seeds apart from the held-out ones."""
    full = ["front_human", "rear_human", "lateral_human", "accelerating_human", "thrown_ball_any", "rear_ball",
            "lateral_ball", "stick_leg", "stick_body", "crowd", "clutter_walk"]
    out = []
    base = 100_000 * int(seed)
    for i in range(trials):
        if i % 5 < 3:
            out.append(("wander", base + i))
        else:
            k = (i // 5) * 2 + (i % 5 - 3)
            out.append((full[k % len(full)], TRAIN_SCENARIO_SEED + base + k))
    out += [("accelerating_human", TRAIN_SCENARIO_SEED + 5_000 + base + i) for i in range(trials // 8)]
    return out


def _record_job(args) -> tuple[str, dict | str]:
    name, seed, path, files, sets, tree = args
    try:
        from aprebot.config import load_config
        from aprebot.core.log import configure_logging
        from aprebot.eval.perception.predictor_data import record_trial, scenario_trial, wander_trial

        configure_logging("error")
        config = load_config(files=files, sets=sets)
        trial = wander_trial(seed) if name == "wander" else scenario_trial(name, seed)
        return path, record_trial(trial, config, tree, path)
    except Exception as exc:  # noqa: BLE001 — reported, the file is not written, a rerun retries it
        return path, f"{type(exc).__name__}: {exc}"


def generate(folder, jobs: list[tuple[str, int]], *, tree: str, config_files=(), sets=(), workers: int = 1,
             progress=None) -> dict:
    """Record the ``jobs`` not yet in ``folder`` (one ``NAME-sSEED.npz`` each); what was done."""
    import time

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    todo = [(n, s, str(folder / f"{n}-s{s}.npz"), list(config_files), list(sets), str(tree))
            for n, s in jobs if not (folder / f"{n}-s{s}.npz").is_file()]
    start = time.perf_counter()
    errors = []
    if todo:
        if progress:
            progress(f"recording {len(todo)} of {len(jobs)} trials into {folder} ({workers} worker(s))")
        done = 0
        if workers <= 1:
            results = map(_record_job, todo)
        else:
            import multiprocessing as mp

            pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
            results = (f.result() for f in as_completed([pool.submit(_record_job, j) for j in todo]))
        for path, res in results:
            done += 1
            if isinstance(res, str):
                errors.append(f"{path}: {res}")
                if progress and len(errors) <= 3:
                    progress(f"  {path}: {res.splitlines()[0]}")
            elif progress and (done % 20 == 0 or done == len(todo)):
                progress(f"  {done}/{len(todo)} trials ({time.perf_counter() - start:.0f} s)")
        if workers > 1:
            pool.shutdown()
    return {"folder": str(folder), "trials": len(jobs), "recorded": len(todo) - len(errors), "errors": errors,
            "seconds": round(time.perf_counter() - start, 1)}


def collect_samples(folder, jobs, *, history_steps: int, base_height_m: float, max_gap_s: float,
                    horizon_steps: int = HORIZON_STEPS) -> Samples:
    """The samples of the recorded ``jobs`` in ``folder`` (trial index = job index)."""
    parts = []
    for i, (n, s) in enumerate(jobs):
        path = Path(folder) / f"{n}-s{s}.npz"
        if path.is_file():
            parts.append(build_samples(load_record(path), history_steps, horizon_steps, base_height_m=base_height_m,
                                       max_gap_s=max_gap_s, trial_index=i))
    if not parts:
        raise ValueError(f"{folder}: no recorded trials")
    return Samples.concat(parts)


# -------------------------------------------------------------------------------------- methods


def kf_predict(hist_p: np.ndarray, hist_v: np.ndarray, valid: np.ndarray, ballistic: bool, steps: int,
               ground_z: float, step_s: float = STEP_S, jerk_sigma: float = 0.5,
               meas_sigma=(0.05, 0.05, 0.08)) -> np.ndarray:
    """Positions (steps, 3) W of a constant-acceleration ``filterpy`` Kalman filter run over one
    resampled history (H, 3) (valid steps only), started at its first position with the track's
    reported velocity; ``ballistic``: the vertical acceleration is −g, known."""
    from filterpy.common import Q_discrete_white_noise
    from filterpy.kalman import KalmanFilter

    dt = step_s
    f1 = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    kf = KalmanFilter(dim_x=9, dim_z=3)
    kf.F = np.kron(np.eye(3), f1)
    kf.H = np.zeros((3, 9))
    kf.H[0, 0] = kf.H[1, 3] = kf.H[2, 6] = 1.0
    kf.R = np.diag(np.square(meas_sigma))
    q = Q_discrete_white_noise(dim=3, dt=dt, var=jerk_sigma ** 2)
    kf.Q = np.kron(np.eye(3), q)
    idx = np.flatnonzero(valid)
    p0, v0 = hist_p[idx[0]], hist_v[idx[0]]
    kf.x = np.array([p0[0], v0[0], 0.0, p0[1], v0[1], 0.0, p0[2], v0[2], -G_M_S2 if ballistic else 0.0])
    kf.P = np.diag([0.05 ** 2, 1.0, 4.0, 0.05 ** 2, 1.0, 4.0, 0.08 ** 2, 1.0, 1e-6 if ballistic else 4.0])
    if ballistic:  # gravity is known: no process noise on the vertical acceleration
        kf.Q[8, :] = 0.0
        kf.Q[:, 8] = 0.0
    first = True
    for j in range(idx[0], len(valid)):
        if not first:
            kf.predict()
        first = False
        if valid[j]:
            kf.update(hist_p[j])
    out = np.zeros((steps, 3))
    floor = min(float(np.min(hist_p[idx, 2])), ground_z + 0.1)
    for k in range(steps):
        kf.predict()
        out[k] = kf.x[[0, 3, 6]]
        if ballistic:
            out[k, 2] = max(out[k, 2], floor)
    return out


def _predictions(s: Samples, predictor, min_history_steps: int, steps: int) -> dict[str, np.ndarray]:
    """Positions (n, steps, 3) per method."""
    n = len(s)
    last_p, last_v = s.hist_p[:, -1], s.hist_v[:, -1]
    cv, _ = constant_velocity(last_p, last_v, steps)
    lstm = cv.copy()
    if predictor is not None and n:
        use = s.valid.sum(axis=1) >= min_history_steps
        if use.any():
            oh = class_onehot(s.kind[use].tolist())
            for a in range(0, int(use.sum()), 2048):
                sel = np.flatnonzero(use)[a:a + 2048]
                p, _ = predictor.rollout(s.hist_p[sel], s.hist_v[sel], s.valid[sel], oh[a:a + 2048],
                                         s.robot_xy[sel], s.ground_z[sel], steps)
                good = np.all(np.isfinite(p), axis=(1, 2))
                lstm[sel[good]] = p[good]
    kf = np.stack([kf_predict(s.hist_p[i], s.hist_v[i], s.valid[i], s.kind[i] == "ball", steps,
                              float(s.ground_z[i])) for i in range(n)]) if n else cv.copy()
    return {"lstm": lstm, "cv": cv, "kf": kf}


def score(s: Samples, predictor, *, min_history_steps: int = 3) -> dict:
    """``{"classes": {CLASS: {METHOD: {"0.05": m, "0.3": m, "0.5": m}}}, "samples": N}`` over the
    samples of a scored class whose obstacle moves in the horizon."""
    keep = np.isin(s.eval_class, CLASSES) & s.moving
    s = s.take(keep)
    H = s.hist_p.shape[1]
    pred = _predictions(s, predictor, min_history_steps, HORIZON_STEPS)
    out: dict = {"classes": {}, "samples": int(len(s))}
    for cls in CLASSES:
        m = s.eval_class == cls
        out["classes"][cls] = {}
        for meth in METHODS:
            row = {}
            for h in HORIZONS_S:
                k = int(round(h / STEP_S))
                ti = H - 2 + k
                ok = m & s.true_ok[:, ti]
                err = pred[meth][ok, k - 1] - s.true_p[ok, ti]
                row[f"{h:g}"] = round(float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))), 4) if ok.any() else None
            out["classes"][cls][meth] = row
    return out


def counts(s: Samples) -> dict:
    """Scored samples per class."""
    keep = np.isin(s.eval_class, CLASSES) & s.moving
    return {c: int(np.sum(keep & (s.eval_class == c))) for c in CLASSES}


def format_score(res: dict, per_class: dict | None = None) -> str:
    lines = [f"position RMSE (m) on {res['samples']} held-out samples; targets: lstm <= 0.7 x cv at 0.3 s for ball "
             f"and human_accelerating, nowhere > 1.1 x min(cv, kf)",
             f"  {'class':20s} {'method':6s} {'0.05 s':>8s} {'0.3 s':>8s} {'0.5 s':>8s}"]
    for cls, meths in res["classes"].items():
        for meth, row in meths.items():
            vals = " ".join(f"{'-' if row[h] is None else format(row[h], '.3f'):>8s}" for h in ("0.05", "0.3", "0.5"))
            extra = f"  ({per_class[cls]} samples)" if per_class and meth == "lstm" else ""
            lines.append(f"  {cls:20s} {meth:6s} {vals}{extra}")
    return "\n".join(lines)


def targets(res: dict) -> dict:
    """Whether each target holds: lstm/cv at 0.3 s for ball and human_accelerating, and the worst
    lstm / min(cv, kf) ratio over every class and horizon."""
    c = res["classes"]
    out = {}
    for cls in ("ball", "human_accelerating"):
        l, v = c[cls]["lstm"]["0.3"], c[cls]["cv"]["0.3"]
        out[f"{cls}_lstm_over_cv_0.3"] = round(l / v, 3) if l is not None and v else None
    worst = 0.0
    for cls in c:
        for h in ("0.05", "0.3", "0.5"):
            l, v, k = c[cls]["lstm"][h], c[cls]["cv"][h], c[cls]["kf"][h]
            if l is not None and v and k:
                worst = max(worst, l / min(v, k))
    out["worst_lstm_over_best_baseline"] = round(worst, 3)
    return out


# -------------------------------------------------------------------------------------- latency


def measure_latency(config, *, seconds: float = 3.0, seed: int = 0) -> dict:
    """The perception and actuation latency (s), measured in the simulator.

    ``perception_s``: per LiDAR frame, the tick time its tracks are available minus the mean time
    stamp of the points in the accumulation window clustered with it (``lidar_tracking.accumulate_s``).
    ``actuation_s``: for body-frame vy steps of ±0.5 m/s (the retreat's axis) from standing, the time
    from the command to 63 % of the steady body velocity (0.1 s moving mean), through the config's
    slew limits and the walking policy. Their sum is what ``prediction.latency_s`` holds."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from aprebot_sim.backend import SimRobot
    from aprebot_sim.actors.obstacles import Ball
    from aprebot_sim.scenarios.catalog import RobotStart, Trial

    from aprebot.core.frames import VelocityCommand

    far = Ball(id=1, start_m=(20.0, 0.0, 1.0), aim_m=(0.0, 0.0, 0.5), speed_m_s=3.0, start_s=1e6)
    trial = Trial("latency", seed, seconds, RobotStart(0.0, 0.0, 0.0), [far], 1, "front", 0.0, {1: {}})
    acc = float(config.lidar_tracking.accumulate_s)
    lat = []
    with SimRobot(trial, config) as robot:
        robot.enable_sensors(lidar=True, camera=False)
        prev = None
        for _ in range(int(round(seconds / robot.control_period_s))):
            robot.send(VelocityCommand(0.0, 0.0, 0.0))
            robot.wait_tick()
            f = robot.lidar()
            if f is None or not len(f):
                continue
            t_pts = f.t_s + f.t_offset_s.astype(np.float64)
            newest = float(t_pts.max())
            pts = t_pts if prev is None else np.concatenate([prev[prev > newest - acc], t_pts])
            pts = pts[pts > newest - acc] if acc > 0 else t_pts
            lat.append(robot.now_s() - float(pts.mean()))
            prev = t_pts
    steps = []
    for sign in (1.0, -1.0):
        with SimRobot(trial, config) as robot:
            dt = robot.control_period_s
            for _ in range(int(round(0.5 / dt))):
                robot.send(VelocityCommand(0.0, 0.0, 0.0))
                robot.wait_tick()
            vel = []
            for _ in range(int(round(2.0 / dt))):
                robot.send(VelocityCommand(0.0, 0.5 * sign, 0.0))
                robot.wait_tick()
                s = robot.truth()
                c, sn = math.cos(s.robot_yaw), math.sin(s.robot_yaw)
                vel.append(sign * (-sn * s.robot_v[0] + c * s.robot_v[1]))  # body-frame vy
            vel = np.array(vel)
            steady = float(vel[-int(0.5 / dt):].mean())
            n = max(1, int(round(0.1 / dt)))
            smooth = np.convolve(vel, np.ones(n) / n, mode="valid")
            hit = np.flatnonzero(smooth >= 0.63 * steady)
            # the mean over ticks k-n+1 .. k is centred (n-1)/2 ticks before tick k; tick k's
            # velocity is measured one period after its command
            steps.append({"command_m_s": 0.5 * sign, "steady_m_s": round(steady * sign, 3),
                          "t63_s": round(float((hit[0] + (n - 1) / 2 + 1) * dt), 3) if hit.size else None})
    t63 = [s["t63_s"] for s in steps if s["t63_s"] is not None]
    out = {"perception_s": round(float(np.mean(lat)), 3), "perception_frames": len(lat),
           "perception_p95_s": round(float(np.percentile(lat, 95)), 3) if lat else None,
           "accumulate_s": acc, "actuation_s": round(float(np.mean(t63)), 3) if t63 else None, "actuation_steps": steps}
    out["latency_s"] = round(out["perception_s"] + (out["actuation_s"] or 0.0), 3)
    return out


def effective_lag(folder, max_files: int = 60) -> dict:
    """Per obstacle kind, the shift τ (s, −0.1 … 0.3 in 0.02 steps) for which the reported track
    positions at t best match (xy RMSE) the truth at t − τ, over the moving obstacles (> 0.3 m/s)
    of the trials recorded in ``folder``: how far behind the truth the perception's states are once
    the tracker has predicted them to the tick (its own extrapolation compensates part of the
    sensing delay). ``{}`` when nothing is recorded there."""
    from scipy.optimize import linear_sum_assignment

    taus = np.round(np.arange(-0.1, 0.3001, 0.02), 2)
    se: dict[str, np.ndarray] = {}
    cnt: dict[str, int] = {}
    for path in sorted(Path(folder).glob("*.npz"))[:max_files]:
        r = load_record(path)
        tt, tp = r["truth_t"], r["truth_p"]
        offs = np.r_[0, r["frame_n"].cumsum()]
        for f, t in enumerate(r["frame_t"].tolist()):
            a, b = int(offs[f]), int(offs[f + 1])
            if a == b or not len(r["gt_ids"]):
                continue
            k = int(np.argmin(np.abs(tt - t)))
            d = np.linalg.norm(r["track_p"][a:b, None, :2] - tp[k][None, :, :2], axis=2)
            d = np.where(np.isfinite(d), d, 1e9)
            for i, c in zip(*linear_sum_assignment(d)):
                if d[i, c] > 0.5 or np.linalg.norm(r["truth_v"][k, c, :2]) < 0.3:
                    continue
                kind = str(r["gt_kinds"][c])
                q = t - taus
                pt = np.stack([np.interp(q, tt, tp[:, c, j]) for j in range(2)], axis=1)
                e = np.sum((r["track_p"][a + i, :2] - pt) ** 2, axis=1)
                se[kind] = se.get(kind, 0.0) + e
                cnt[kind] = cnt.get(kind, 0) + 1
    out = {}
    for kind in sorted(se):
        j = int(np.argmin(se[kind]))
        out[kind] = {"lag_s": float(taus[j]), "pairs": cnt[kind],
                     "rmse_xy_m_at_lag": round(float(np.sqrt(se[kind][j] / cnt[kind])), 4),
                     "rmse_xy_m_at_0": round(float(np.sqrt(se[kind][taus.tolist().index(0.0)] / cnt[kind])), 4)}
    return out


def format_latency(r: dict) -> str:
    steps = ", ".join(f"vy {s['command_m_s']:+.1f} m/s -> {s['t63_s']} s (steady {s['steady_m_s']:+.2f})"
                      for s in r["actuation_steps"])
    return (f"perception latency {r['perception_s']:.3f} s (mean over {r['perception_frames']} LiDAR frames, p95 "
            f"{r['perception_p95_s']:.3f} s; tick time - mean point stamp of the {r['accumulate_s']:g} s window)\n"
            f"actuation latency  {r['actuation_s']:.3f} s (command to 63 % of body vy: {steps})\n"
            f"sum                {r['latency_s']:.3f} s"
            + "".join(f"\neffective lag of the reported {k} tracks (best shift against the truth, {v['pairs']} pairs): "
                      f"{v['lag_s']:+.2f} s (xy RMSE {v['rmse_xy_m_at_lag']:.3f} m; at 0 s {v['rmse_xy_m_at_0']:.3f} m)"
                      for k, v in r.get("effective_lag", {}).items()))


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
