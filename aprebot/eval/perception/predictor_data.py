"""Trajectories for the short-horizon predictor, *as the project's own perception reports them*.

:func:`record_trial` runs one trial in the simulator with the LiDAR pipeline (Alg. 1) and the
behaviour tree in the loop (the robot turns and retreats as in a mission; no camera rendering,
which would cost ~5× more), and records, at every tick a LiDAR frame arrived, the tracks the
pipeline reported (ids, W positions and velocities, radii), the robot's odometry, and at every tick
the true states of the moving obstacles. :func:`build_samples` replays the recorded tracks through
the runtime's own :class:`~aprebot.perception.predict.history.TrackHistory` (so training and
runtime read the same resampled histories), pairs each track with the obstacle it follows
(nearest within ``MATCH_M`` xy, one-to-one, at that frame), and cuts one sample per track and frame:
the history (H steps), the truth at the history's steps and ``K`` steps ahead, the reported state.

Trials: the project's scenario files (``full`` suite) and *wanderers*: people who walk, turn,
pause and speed up along a random path (:class:`Wanderer`), with balls and sticks around
(:func:`wander_trial`). A trial is one ``.npz`` in the data folder, so generation resumes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from aprebot.core.messages import TrackSet
from aprebot.perception.predict.features import STEP_S
from aprebot.perception.predict.history import TrackHistory

__all__ = ["Wanderer", "wander_trial", "scenario_trial", "record_trial", "load_record", "build_samples",
           "Samples", "MATCH_M", "EVAL_SCENARIOS", "eval_class"]

#: A track follows an obstacle when its position is within this (m, xy) of the obstacle's.
MATCH_M = 0.5
#: Scenario -> class scored by ``aprebot eval-predictor``.
EVAL_SCENARIOS = {"front_human": "human", "rear_human": "human", "lateral_human": "human",
                  "accelerating_human": "human_accelerating", "thrown_ball_any": "ball", "rear_ball": "ball",
                  "lateral_ball": "ball", "stick_leg": "stick", "stick_body": "stick"}
_FORMAT = 1


# ------------------------------------------------------------------------------ trial generators


def _obstacles_module():
    import aprebot_sim.actors.obstacles as ob

    return ob


def Wanderer(**kw):  # noqa: N802 — a factory of an aprebot_sim Obstacle subclass (built lazily: sim is optional)
    """A person (vertical capsule, reference point on its axis at 0.9 m) walking a scripted path of
    ``legs``: (duration s, speed m/s, turn rad over the leg) — speed changes at ≤ ``accel_m_s2``,
    a speed of 0 is a pause. Positions are integrated at 100 Hz once and interpolated."""
    return _wanderer_class()(**kw)


_WANDERER = None


def _wanderer_class():
    global _WANDERER
    if _WANDERER is not None:
        return _WANDERER
    ob = _obstacles_module()

    @dataclass(kw_only=True, eq=False)
    class _Wanderer(ob.Obstacle):
        start_xy_m: tuple[float, float]
        heading_rad: float
        legs: tuple[tuple[float, float, float], ...]
        start_s: float = 0.0
        accel_m_s2: float = 2.0
        height_m: float = 1.7
        radius_m: float = 0.25
        pelvis_height_m: float = 0.9
        rgba: tuple[float, float, float, float] = (0.25, 0.35, 0.75, 1.0)
        _table: tuple = field(init=False, default=(), repr=False)

        def __post_init__(self):
            self._check_common()
            self.kind = "human"
            dt = 0.01
            t, x, y, psi, v = self.start_s, *self.start_xy_m, self.heading_rad, 0.0
            ts, ps, vs, yaws = [0.0, t], [(x, y), (x, y)], [(0.0, 0.0), (0.0, 0.0)], [psi, psi]
            for dur, speed, turn in self.legs:
                n = max(1, int(round(dur / dt)))
                w = turn / (n * dt)
                for _ in range(n):
                    dv = np.clip(speed - v, -self.accel_m_s2 * dt, self.accel_m_s2 * dt)
                    v += dv
                    psi += w * dt if v > 0.05 else 0.0
                    x += v * math.cos(psi) * dt
                    y += v * math.sin(psi) * dt
                    t += dt
                    ts.append(t)
                    ps.append((x, y))
                    vs.append((v * math.cos(psi), v * math.sin(psi)))
                    yaws.append(psi)
            self._table = (np.array(ts), np.array(ps), np.array(vs), np.array(yaws))
            half = 0.5 * self.height_m - self.radius_m
            self.shape = (ob.Geom("capsule", (self.radius_m, half), (0.0, 0.0, 0.5 * self.height_m - self.pelvis_height_m),
                                  rgba=self.rgba),)

        def _at(self, t_s: float):
            ts, ps, vs, yaws = self._table
            if t_s >= ts[-1]:
                return ps[-1] + vs[-1] * (t_s - ts[-1]), vs[-1], yaws[-1]
            k = max(0, int(np.searchsorted(ts, t_s, side="right")) - 1)
            w = (t_s - ts[k]) / max(ts[k + 1] - ts[k], 1e-9)
            return (1 - w) * ps[k] + w * ps[k + 1], (1 - w) * vs[k] + w * vs[k + 1], yaws[k]

        def state(self, t_s: float):
            p, v, _ = self._at(t_s)
            return np.array([p[0], p[1], self.pelvis_height_m]), np.array([v[0], v[1], 0.0])

        def quat(self, t_s: float):
            from aprebot.core.transforms import yaw_to_quat

            return yaw_to_quat(float(self._at(t_s)[2]))

        def closest_point(self, t_s: float, point):
            p, _, _ = self._at(t_s)
            z = min(max(float(point[2]), self.radius_m), self.height_m - self.radius_m)
            return np.array([p[0], p[1], z])

    _WANDERER = _Wanderer
    return _WANDERER


def wander_trial(seed: int, duration_s: float = 9.0):
    """A seeded scene: 1–2 wanderers heading roughly at the robot (turning, pausing, speeding up),
    and with probability ½ each a ball thrown and a stick poked, from random directions."""
    ob = _obstacles_module()
    from aprebot_sim.scenarios.catalog import RobotStart, Trial

    rng = np.random.default_rng(10_000_019 + int(seed))
    yaw0 = float(rng.uniform(-math.pi, math.pi))
    obstacles, oid = [], 1
    for _ in range(int(rng.integers(1, 3))):
        phi = float(rng.uniform(-math.pi, math.pi))
        d = float(rng.uniform(3.0, 6.5))
        legs = []
        for _ in range(int(rng.integers(2, 5))):
            speed = float(rng.choice([0.0, rng.uniform(0.4, 1.0), rng.uniform(0.8, 1.6), rng.uniform(1.5, 2.5)],
                                     p=[0.2, 0.35, 0.3, 0.15]))
            legs.append((float(rng.uniform(0.6, 2.5)), speed,
                         float(rng.choice([0.0, rng.uniform(-2.0, 2.0)], p=[0.4, 0.6]))))
        heading = phi + math.pi + float(rng.uniform(-0.5, 0.5))
        obstacles.append(Wanderer(id=oid, start_xy_m=(d * math.cos(phi), d * math.sin(phi)), heading_rad=heading,
                                  legs=tuple(legs), start_s=float(rng.uniform(0.2, 1.5)),
                                  accel_m_s2=float(rng.uniform(1.0, 4.0)), radius_m=float(rng.uniform(0.18, 0.3))))
        oid += 1
    if rng.random() < 0.5:
        phi = float(rng.uniform(-math.pi, math.pi))
        d = float(rng.uniform(4.0, 7.0))
        off = rng.uniform(-0.6, 0.6, 2)
        obstacles.append(ob.Ball(id=oid, start_m=(d * math.cos(phi), d * math.sin(phi), float(rng.uniform(0.8, 1.8))),
                                 aim_m=(off[0], off[1], float(rng.uniform(0.15, 0.6))), speed_m_s=float(rng.uniform(3, 8)),
                                 start_s=float(rng.uniform(0.5, duration_s - 3.0)), restitution=float(rng.uniform(0.3, 0.7))))
        oid += 1
    if rng.random() < 0.5:
        phi = float(rng.uniform(-math.pi, math.pi))
        d = float(rng.uniform(1.2, 2.0))
        obstacles.append(ob.Stick(id=oid, start_xy_m=(d * math.cos(phi), d * math.sin(phi)),
                                  aim_xy_m=tuple(rng.uniform(-0.15, 0.15, 2)), height_m=float(rng.uniform(0.15, 0.7)),
                                  speed_m_s=float(rng.uniform(1.0, 3.0)), stroke_m=float(rng.uniform(0.1, 0.4)),
                                  start_s=float(rng.uniform(0.5, duration_s - 2.5)), retract=bool(rng.random() < 0.6)))
        oid += 1
    p1 = obstacles[0].state(0.0)[0]
    bearing = math.remainder(math.atan2(p1[1], p1[0]) - yaw0, 2 * math.pi)
    return Trial("wander", int(seed), duration_s, RobotStart(0.0, 0.0, yaw0), obstacles, 1, "front", bearing,
                 {o.id: {} for o in obstacles})


def scenario_trial(name: str, seed: int):
    """Trial ``seed`` of the scenario file ``name``."""
    from aprebot_sim.scenarios.catalog import load_scenario

    return load_scenario(name).sample(int(seed))


# ---------------------------------------------------------------------------------- recording


def record_trial(trial, config, tree: str, path) -> dict:
    """Run ``trial`` (LiDAR pipeline + tree in the loop) and save its recording to ``path`` (.npz);
    a summary dict. The predictor is off here: the tracks recorded are the pipeline's own."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from aprebot_sim.backend import SimRobot

    from aprebot.core.frames import VelocityCommand
    from aprebot.decision.controller import Controller
    from aprebot.perception.modes import build_perception

    controller = Controller(tree, config)
    ft, frows, fid, fp, fv, fr, fodom = [], [], [], [], [], [], []
    tt, tp, tv = [], [], []
    with SimRobot(trial, config) as robot:
        perception = build_perception("lidar", config, robot.rig, predict=False)
        robot.enable_sensors(lidar=True, camera=False)
        dyn = [i for i, o in enumerate(robot.obstacles) if o.dynamic]
        gt_ids = np.array([robot.obstacles[i].id for i in dyn], dtype=np.int64)
        kinds = [robot.obstacles[i].kind for i in dyn]
        n_ticks = int(round(trial.duration_s / robot.control_period_s))
        for _ in range(n_ticks):
            t = robot.now_s()
            odom = robot.odometry()
            lidar = robot.lidar()
            out = perception.update(t, odom, lidar, None)
            d = controller.step(out)
            robot.send(VelocityCommand(float(d.v_cmd[0]), float(d.v_cmd[1]), float(d.yaw_rate)))
            truth, _ = robot.oracle_tracks()
            order = {int(i): k for k, i in enumerate(truth.ids.tolist())}
            P = np.full((len(gt_ids), 3), np.nan)
            V = np.full((len(gt_ids), 3), np.nan)
            for k, i in enumerate(gt_ids.tolist()):
                if i in order:
                    P[k], V[k] = truth.p[order[i]], truth.v[order[i]]
            tt.append(t)
            tp.append(P)
            tv.append(V)
            if lidar is not None:
                tr = out.lidar
                ft.append(t)
                fodom.append([*odom.p, odom.yaw])
                frows.append(len(tr))
                fid.extend(tr.ids.tolist())
                fp.extend(tr.p.tolist())
                fv.extend(tr.v.tolist())
                fr.extend(tr.r.tolist())
            robot.wait_tick()
            if robot.health().fallen:
                break
    rec = {"format": _FORMAT, "scenario": trial.scenario, "seed": trial.seed,
           "truth_t": np.array(tt), "truth_p": np.array(tp).reshape(-1, len(gt_ids), 3),
           "truth_v": np.array(tv).reshape(-1, len(gt_ids), 3), "gt_ids": gt_ids, "gt_kinds": np.array(kinds),
           "frame_t": np.array(ft), "frame_n": np.array(frows, dtype=np.int64), "frame_odom": np.array(fodom).reshape(-1, 4),
           "track_id": np.array(fid, dtype=np.int64), "track_p": np.array(fp).reshape(-1, 3),
           "track_v": np.array(fv).reshape(-1, 3), "track_r": np.array(fr),
           "accel": np.array([_accel_window(trial, i) for i in gt_ids.tolist()]).reshape(-1, 2)}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in rec.items()})
    tmp.replace(path)
    return {"frames": len(ft), "tracks": len(fid), "ticks": len(tt)}


def _accel_window(trial, oid: int) -> tuple[float, float]:
    """(start, end) s of a human's sudden acceleration (NaN when it has none)."""
    o = trial.obstacle(oid)
    t0 = getattr(o, "accel_s", None)
    if t0 is None:
        return (math.nan, math.nan)
    return (float(t0), float(t0) + float(getattr(o, "accel_ramp_s", 0.3)))


def load_record(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# ---------------------------------------------------------------------------------- samples


@dataclass
class Samples:
    """Cut samples (n of them): ``hist_p``/``hist_v`` (n, H, 3) W and ``valid`` (n, H) — the
    resampled reported history, newest last; ``true_p``/``true_v`` (n, H−1+K, 3) W and ``true_ok``
    (n, H−1+K) — the truth at history steps 1 … H−1 and at K steps ahead; ``robot_xy`` (n, 2),
    ``ground_z`` (n,), ``kind`` (n,) true kind, ``eval_class`` (n,) ('' outside the scored
    classes), ``moving`` (n,) the obstacle moves (>0.05 m/s) somewhere in the sample's horizon,
    ``trial`` (n,) index of the recording it came from."""

    hist_p: np.ndarray
    hist_v: np.ndarray
    valid: np.ndarray
    true_p: np.ndarray
    true_v: np.ndarray
    true_ok: np.ndarray
    robot_xy: np.ndarray
    ground_z: np.ndarray
    kind: np.ndarray
    eval_class: np.ndarray
    moving: np.ndarray
    trial: np.ndarray

    def __len__(self) -> int:
        return int(self.hist_p.shape[0])

    def take(self, mask) -> "Samples":
        return Samples(**{k: getattr(self, k)[mask] for k in self.__dataclass_fields__})

    @staticmethod
    def concat(parts: list["Samples"]) -> "Samples":
        return Samples(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in Samples.__dataclass_fields__})

    def save(self, path) -> None:
        np.savez_compressed(path, **{k: getattr(self, k) for k in self.__dataclass_fields__})

    @staticmethod
    def load(path) -> "Samples":
        with np.load(path, allow_pickle=False) as z:
            return Samples(**{k: z[k] for k in Samples.__dataclass_fields__})


def eval_class(scenario: str, kind: str, t_s: float, accel: tuple[float, float], horizon_s: float) -> str:
    """The scored class of a sample at ``t_s``: by scenario (:data:`EVAL_SCENARIOS`); a sample of
    ``accelerating_human`` counts as ``human_accelerating`` only when the acceleration ramp overlaps
    [``t_s`` − 0.3 s, ``t_s`` + ``horizon_s``], else it is left out ('')."""
    cls = EVAL_SCENARIOS.get(scenario, "")
    if cls == "human_accelerating":
        if kind != "human" or not math.isfinite(accel[0]):
            return ""
        return cls if accel[0] - horizon_s <= t_s <= accel[1] + 0.3 else ""
    if cls == "ball" and kind != "ball" or cls == "stick" and kind != "stick" or cls == "human" and kind != "human":
        return ""
    return cls


def _interp(t: np.ndarray, x: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x (T, 3) at times q (m,): linear; ``ok`` false outside [t0, tN] or where x is NaN."""
    ok = (q >= t[0] - 1e-9) & (q <= t[-1] + 1e-9)
    out = np.zeros((len(q), 3))
    for a in range(3):
        out[:, a] = np.interp(q, t, x[:, a])
    ok &= np.all(np.isfinite(out), axis=1)
    return np.where(ok[:, None], out, 0.0), ok


def build_samples(rec: dict, H: int, K: int, *, base_height_m: float, max_gap_s: float, trial_index: int = 0,
                  min_steps: int = 1, step_s: float = STEP_S) -> Samples:
    """The samples of one recording (see the module docstring)."""
    from scipy.optimize import linear_sum_assignment

    hist = TrackHistory(H * step_s + max_gap_s, max_gap_s)
    tt, tp, tv = rec["truth_t"], rec["truth_p"], rec["truth_v"]
    gt_ids, kinds = rec["gt_ids"], rec["gt_kinds"]
    scenario = str(rec["scenario"])
    accel = rec["accel"]
    offs = np.concatenate([rec["frame_n"].cumsum() - rec["frame_n"], [rec["frame_n"].sum()]]) if len(rec["frame_n"]) else [0]
    rows: dict[str, list] = {k: [] for k in Samples.__dataclass_fields__}
    horizon = K * step_s
    for f, t in enumerate(rec["frame_t"].tolist()):
        a, b = int(offs[f]), int(offs[f]) + int(rec["frame_n"][f])
        tracks = TrackSet.from_arrays(rec["track_id"][a:b], rec["track_p"][a:b], rec["track_v"][a:b], rec["track_r"][a:b])
        hist.add(t, tracks)
        if not len(tracks) or not len(gt_ids):
            continue
        k = int(np.argmin(np.abs(tt - t)))
        gp = tp[k]
        d = np.linalg.norm(tracks.p[:, None, :2] - gp[None, :, :2], axis=2)
        d = np.where(np.isfinite(d), d, 1e9)
        ri, ci = linear_sum_assignment(d)
        pairs = [(r, c) for r, c in zip(ri, ci) if d[r, c] <= MATCH_M]
        if not pairs:
            continue
        ids = [int(tracks.ids[r]) for r, _ in pairs]
        hp, hv, hvalid = hist.grid(ids, t, H, step_s)
        odom = rec["frame_odom"][f]
        q = t + step_s * np.arange(-(H - 2), K + 1)
        for j, (r, c) in enumerate(pairs):
            if hvalid[j].sum() < min_steps:
                continue
            P, okp = _interp(tt, tp[:, c], q)
            V, okv = _interp(tt, tv[:, c], q)
            kind = str(kinds[c])
            rows["hist_p"].append(hp[j])
            rows["hist_v"].append(hv[j])
            rows["valid"].append(hvalid[j])
            rows["true_p"].append(P)
            rows["true_v"].append(V)
            rows["true_ok"].append(okp & okv)
            rows["robot_xy"].append(odom[:2])
            rows["ground_z"].append(float(odom[2]) - base_height_m)
            rows["kind"].append(kind)
            rows["eval_class"].append(eval_class(scenario, kind, t, tuple(accel[c]), horizon))
            sp = np.linalg.norm(V[H - 2:], axis=1)
            rows["moving"].append(bool(np.any(sp > 0.05)))
            rows["trial"].append(int(trial_index))
    if not rows["hist_p"]:
        return Samples(np.zeros((0, H, 3)), np.zeros((0, H, 3)), np.zeros((0, H), bool), np.zeros((0, H - 1 + K, 3)),
                       np.zeros((0, H - 1 + K, 3)), np.zeros((0, H - 1 + K), bool), np.zeros((0, 2)), np.zeros(0),
                       np.zeros(0, dtype="<U8"), np.zeros(0, dtype="<U20"), np.zeros(0, bool), np.zeros(0, np.int64))
    return Samples(np.array(rows["hist_p"]), np.array(rows["hist_v"]), np.array(rows["valid"]),
                   np.array(rows["true_p"]), np.array(rows["true_v"]), np.array(rows["true_ok"]),
                   np.array(rows["robot_xy"]), np.array(rows["ground_z"]), np.array(rows["kind"], dtype="<U8"),
                   np.array(rows["eval_class"], dtype="<U20"), np.array(rows["moving"]),
                   np.array(rows["trial"], dtype=np.int64))
