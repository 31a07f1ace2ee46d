"""``aprebot eval-perception``: how well a perception mode's tracks follow the simulator's truth.

It runs the closed-loop trials of ``aprebot eval`` (same suites, seeds, trees, config and process
pool, :mod:`aprebot.eval.missions.campaign`) with the perception source wrapped in a
:class:`RecordingPerception`. At every control tick (20 ms; ``every`` > 1 records every
``every``-th) the wrapper records the source's LiDAR tracks (the hypotheses) beside the true
states of the dynamic obstacles and the true robot position. Ground truth goes to the recording
only: the controller gets exactly what the wrapped source returned, and a non-oracle mode is still
built without it (:func:`aprebot.perception.base.build_perception`).

Each finished trial is one line of ``OUT/frames.jsonl`` (resumable like ``results.jsonl`` of
``eval``): the frames, and per obstacle its kind, role, parameters (``params``, as the trial's
``trial.json`` has them: ``start_s`` is a ball's release, a stick's poke start) and start
``direction`` (front/left/rear/right of the robot's start heading, 90° sectors, from the bearing of
its start point). :func:`score` computes the figures from those lines alone, so they can be
recomputed with other thresholds without running anything.

Scoring, at each recorded tick:

- **throwers**: a person holding a ball or stick (kind ``human``, param ``holds_id``,
  :func:`aprebot.eval.perception.fast.thrower_points`) stands still; it is never a ground-truth
  object, and tracks on it are "don't care" (below);
- **ground-truth objects**: dynamic obstacles, throwers excepted, that are moving (true speed
  above :data:`MOVING_M_S` at this recorded tick or within the :data:`LINGER_S` before it — a
  stick at rest after its poke, a ball at rest, no longer count: the motion-consistency filter of
  Alg. 1 drops what stands still by design) and whose true centre lies within ``range_m`` (xy) of
  the true robot position;
- **hypotheses**: the LiDAR tracks, less the "don't care" ones, which are neither hits nor false
  positives: a track whose nearest obstacle (xy, reference points, every dynamic obstacle and
  thrower counted) is within ``match_m`` and is not a ground-truth object now (a thrower, not
  moving yet, at rest, or out of range), and a track farther than ``range_m + match_m`` (xy) from
  the robot. Without this an ideal tracker would be charged for every obstacle it sees before
  the obstacle counts (the oracle reports them all). So a track nearer the thrower than the ball
  it has just released is the thrower's: it never matches the ball, and is no false track;
- **MOT** (``motmetrics``): one accumulator per trial, xy Euclidean distance, pairs farther than
  ``match_m`` never match; MOTA, IDF1 and the CLEAR/ID counts over all trials. A track is
  *matched* to an object at a tick when the accumulator pairs them (MATCH or SWITCH);
- **state errors** on the matched pairs: position and velocity RMSE, 3-D
  (``sqrt(mean |p̂ − p|²)``) and xy, and the mean radius error |r̂ − r|, overall and per obstacle
  kind;
- **false tracks**: distinct track ids that were scored (not "don't care") at some tick of a
  trial and never matched a ground-truth object in it, per minute of recorded time; also for
  the trials with static clutter alone; ``false_fast_tracks``: those faster than
  :data:`~aprebot.eval.perception.fast.FAST_TRACK_M_S` (2 m/s, 3-D) at some scored tick;
- **detection delay**: per ground-truth object of a trial, from the first tick it is one to
  the first tick it is matched; objects never matched are counted apart;
- **fast obstacles** (``per_kind.ball``, ``per_kind.stick``, :data:`FAST_KINDS`), scored from
  their release: ``release_to_track_s``, ``vel_rmse_first_0_3s_m_s``,
  ``forecast_err_at_closest_m``, ``forecast_missing``, ``per_direction`` and ``per_object``,
  defined (and computed) in :mod:`aprebot.eval.perception.fast`;
- **people by speed band** (``per_speed_band``; throwers excepted): each person (kind ``human``)
  falls in the band of :data:`SPEED_BANDS_M_S` holding its typical speed (the median of its true
  xy speed over the recorded ticks it moved faster than :data:`MOVING_M_S`). Per band: how many
  came within ``near_m`` (default :data:`NEAR_M`, 4 m) of the robot while a ground-truth object,
  the time from the first such tick to the first tick from then on where it is matched
  (``track_delay_s``; 0 when it is tracked as it comes within ``near_m``; those never matched
  afterwards are ``never_tracked``), and, from that first match on, the share of its moving time
  within ``near_m`` (true speed above :data:`MOVING_M_S` at the tick) in which it was not matched
  (``dropped_share``; ``objects_dropped`` counts those dropped at least once);
- **camera rows** (``camera``; a mode with a camera pathway): on the matched pairs whose LiDAR
  track the camera has (it reports the track's id in its camera list), the position, velocity
  and radius errors of the camera's (fused) state beside the LiDAR's state of the same pairs:
  ``fused_pos_rmse_m``, ``fused_vel_rmse_m_s`` against ``lidar_pos_rmse_m``,
  ``lidar_vel_rmse_m_s``, their ratio, per kind; and the fused state (the camera's where it has the
  track, else the LiDAR's) over all matched pairs.
"""

from __future__ import annotations

import math
import sys
import traceback
from collections import defaultdict

import numpy as np

from aprebot.core.codec import tracks_from_json
from aprebot.core.messages import TrackSet
from aprebot.eval.missions.metrics import json_safe
from aprebot.eval.perception.fast import (DIRECTIONS, EARLY_S, FAST_KINDS, FAST_TRACK_M_S, FORECAST_S, fast_kind,
                                          fast_objects, false_fast_tracks, thrower_points)
from aprebot.perception.base import PerceptionSource

# the fast-obstacle constants are defined in aprebot.eval.perception.fast and re-exported here
__all__ = ["RecordingPerception", "run_perception_campaign", "score", "format_score", "SCORE_EVERY_TICKS",
           "MOVING_M_S", "RANGE_M", "MATCH_M", "NEAR_M", "SPEED_BANDS_M_S", "band_label", "FAST_KINDS",
           "FAST_TRACK_M_S", "EARLY_S", "FORECAST_S", "DIRECTIONS"]

#: Record (and score) every this many control ticks by default: every 20 ms control tick.
SCORE_EVERY_TICKS = 1
#: An obstacle counts once its true speed has exceeded this (m/s) at some tick.
MOVING_M_S = 0.05
#: An obstacle that has stood still this long (s) is no longer a dynamic obstacle: the LiDAR's
#: motion-consistency filter drops static things by design (Alg. 1), and the oracle's tracks on it
#: are not scored either (they are "don't care", like tracks on obstacles not moving yet).
LINGER_S = 2.0
#: Defaults of ``--range-m`` and ``--match-m`` (m).
RANGE_M = 8.0
MATCH_M = 0.5
#: People's tracking is judged from when they come this close (m, xy) to the robot (``per_speed_band``).
NEAR_M = 4.0
#: Speed bands (m/s, [lo, hi)) of ``per_speed_band``, by a person's median speed while moving.
SPEED_BANDS_M_S = ((0.0, 0.15), (0.15, 0.3), (0.3, 0.5), (0.5, 1.0), (1.0, math.inf))
#: Version of a ``frames.jsonl`` line.
FORMAT = 3  # 3: tracks as [id, x, y, z, vx, vy, vz, r] rows, every tick, obstacles' params (2: codec rows)
#: What motmetrics computes (OVERALL row and per scenario).
MOT_METRICS = ["mota", "idf1", "idp", "idr", "precision", "recall", "num_frames", "num_objects",
               "num_matches", "num_switches", "num_false_positives", "num_misses", "num_unique_objects",
               "mostly_tracked", "partially_tracked", "mostly_lost"]
_DIGITS = 4  # recorded positions, velocities and radii: 0.1 mm
_LEGACY_PERIOD_S = 0.1  # frame period of a row that does not say (format 1 and 2 recorded at 10 Hz)


# ------------------------------------------------------------------------------------ recording


def _rows(ts: TrackSet) -> list[list]:
    """A track set as compact rows ``[id, x, y, z, vx, vy, vz, r]`` (W, m, m/s)."""
    p = np.round(ts.p, _DIGITS).tolist()
    v = np.round(ts.v, _DIGITS).tolist()
    r = np.round(np.asarray(ts.r, dtype=float), _DIGITS).tolist()
    return [[int(i), *pi, *vi, ri] for i, pi, vi, ri in zip(ts.ids.tolist(), p, v, r)]


class RecordingPerception(PerceptionSource):
    """``source`` unchanged for the mission, recording every ``every``-th tick its LiDAR tracks
    beside the simulator's ``robot`` ground truth (:attr:`frames`; :attr:`moving_since` holds,
    per dynamic obstacle id, the first tick time (s) its true speed exceeded :data:`MOVING_M_S`,
    checked at every tick). A frame: ``t`` s, tick ``k``, true ``robot`` base position (3,) m,
    ``gt`` the true states of the dynamic obstacles, ``hyp`` the source's LiDAR tracks and, when it
    has any, ``cam`` its camera tracks (the camera's state of the LiDAR tracks it has, under their
    ids), each a list of ``[id, x, y, z, vx, vy, vz, r]`` rows (W frame, m, m/s).
    """

    def __init__(self, source: PerceptionSource, robot, every: int = SCORE_EVERY_TICKS):
        self._source = source
        self._robot = robot
        self._every = max(1, int(every))
        self._period_s = float(robot.control_period_s)
        self.frames: list[dict] = []
        self.moving_since: dict[int, float] = {}
        #: {id: kind} of the dynamic obstacles (those the ground truth holds)
        self.kinds = {int(i): k for i, k, dyn in
                      zip(robot.obstacle_ids, robot.obstacle_kinds, robot.obstacle_dynamic) if dyn}

    # what the mission and the backend read of a source, forwarded
    name = property(lambda self: self._source.name)
    oracle = property(lambda self: self._source.oracle)
    needs_lidar = property(lambda self: self._source.needs_lidar)
    needs_camera = property(lambda self: self._source.needs_camera)

    def stats(self) -> dict:
        return self._source.stats()

    def __getattr__(self, item):  # anything else a mode exposes (only reached for unknown names)
        if item.startswith("__") or item == "_source":
            raise AttributeError(item)
        return getattr(self._source, item)

    @property
    def frame_period_s(self) -> float:
        """Seconds between two recorded frames."""
        return self._every * self._period_s

    def update(self, t_s, odometry, lidar, rgbd):
        try:
            out = self._source.update(t_s, odometry, lidar, rgbd)
        except Exception:
            self._record(t_s, TrackSet.empty(), TrackSet.empty())  # the mission then runs this tick on no tracks
            raise
        # score what perception measured, not the predictor's forecast of it `latency_s` ahead
        raw = getattr(self._source, "last_raw", None) or out
        self._record(t_s, raw.lidar, raw.camera)
        return out

    def _record(self, t_s: float, hypotheses: TrackSet, camera: TrackSet) -> None:
        truth, _ = self._robot.oracle_tracks()
        for i, s in zip(truth.ids.tolist(), np.linalg.norm(truth.v, axis=1)):
            if s > MOVING_M_S and i not in self.moving_since:
                self.moving_since[i] = round(float(t_s), 4)
        k = int(round(t_s / self._period_s))
        if k % self._every:
            return
        frame = {"t": round(float(t_s), 4), "k": k,
                 "robot": np.round(self._robot.true_base_position(), _DIGITS).tolist(),
                 "gt": _rows(truth), "hyp": _rows(hypotheses)}
        if len(camera):
            frame["cam"] = _rows(camera)
        self.frames.append(frame)


def _obstacle_rows(trial) -> dict[str, dict]:
    """Per moving-kind obstacle of a trial (not static clutter): kind, role, parameters (its
    ``to_json``) and the start direction of its reference point from the robot's start pose."""
    from aprebot_sim.scenarios.catalog import direction_label

    rs = trial.robot_start
    out = {}
    for o in trial.obstacles:
        if o.kind == "static":
            continue
        p0 = o.state(0.0)[0]
        bearing = math.atan2(float(p0[1]) - rs.y_m, float(p0[0]) - rs.x_m) - rs.yaw_rad
        out[str(o.id)] = {"kind": o.kind, "role": o.role, "params": o.to_json(),
                          "bearing_deg": round(math.degrees(math.remainder(bearing, 2 * math.pi)), 2),
                          "direction": direction_label(bearing)}
    return out


# ----------------------------------------------------------------------------------- the campaign


def _run_one(job: dict) -> dict:
    """One trial in a worker process: its ``frames.jsonl`` line (or its error)."""
    from aprebot.eval.missions.trial import TrialOptions, load_trial, run_trial
    from aprebot.eval.missions.campaign import worker_config

    index = job["index"]
    try:
        trial = load_trial(None, job["suite"], job["base_seed"], index)
        taps: list[RecordingPerception] = []
        every = int(job.get("every_ticks", SCORE_EVERY_TICKS))

        def tap(source, robot):
            taps.append(RecordingPerception(source, robot, every))
            return taps[-1]

        options = TrialOptions(tree=job["tree"], perception=job["perception"], out_dir=None, plot=False,
                               log_ticks=False, perception_tap=tap)
        cfg = worker_config()
        metrics = run_trial(trial, cfg, options)
        rec = taps[0]
        return {"index": index, "format": FORMAT, "scenario": trial.scenario, "seed": trial.seed,
                "direction": trial.direction, "perception": job["perception"],
                "clutter": any(not o.dynamic for o in trial.obstacles),
                "end": metrics.get("end"), "success": metrics.get("success"),
                "frame_period_s": rec.frame_period_s, "every_ticks": every,
                "robot_start": trial.robot_start._asdict(),
                "forecast_restitution": float(cfg.get("reflex.plan_bounce_restitution")),
                "obstacles": _obstacle_rows(trial),
                "kinds": {str(i): k for i, k in rec.kinds.items()},
                "moving_since": {str(i): t for i, t in rec.moving_since.items()},
                "frames": rec.frames}
    except Exception as exc:  # noqa: BLE001 — recorded, reported and retried on resume
        return {"index": index, "error": f"{type(exc).__name__}: {exc}",
                "trace": traceback.format_exc(limit=4)}


def _describe(row: dict, done: dict) -> str:
    if "error" in row:
        state = "ERROR " + row["error"]
    else:
        frames = row["frames"]
        hyp = {int(i) for f in frames for i in _arrays(f["hyp"])[0].tolist()}
        state = f"{len(frames):5d} frames, {len(hyp):3d} track ids, {len(row['kinds'])} dynamic obstacle(s)"
    return f"trial {row['index']:3d} {row.get('scenario', '?'):18s} {state}"


def run_perception_campaign(*, suite: str, trials: int, base_seed: int, workers: int, perception: str,
                            tree: str, config, config_files=(), sets=(), out_dir: str,
                            range_m: float = RANGE_M, match_m: float = MATCH_M,
                            every_ticks: int = SCORE_EVERY_TICKS, stream=None) -> dict:
    """Run (or resume) the campaign into ``out_dir/frames.jsonl``, recording every
    ``every_ticks``-th control tick; return :func:`score` of its trials with ``errors`` (trials
    that raised, reported on ``stream``) and ``not_run``."""
    from aprebot.eval.missions.campaign import campaign_identity, open_campaign, pending_trials, run_jobs

    stream = stream or sys.stderr
    every_ticks = int(every_ticks)
    if every_ticks < 1:
        raise ValueError(f"every_ticks must be >= 1, found {every_ticks}")
    identity = campaign_identity(suite=suite, base_seed=base_seed, perception=perception, tree=tree,
                                 config=config, command="eval-perception", format=FORMAT,
                                 every_ticks=every_ticks)
    out = open_campaign(out_dir, identity)
    path = out / "frames.jsonl"
    done, todo = pending_trials(path, trials, stream)
    jobs = [{"index": i, "suite": suite, "base_seed": base_seed, "perception": perception,
             "tree": str(tree), "every_ticks": every_ticks} for i in todo]
    if jobs:
        run_jobs(jobs, workers, config, config_files, sets, path, done, trials, stream,
                 run=_run_one, describe=_describe)
    rows = [done[i] for i in range(trials) if i in done]
    errors = [r for r in rows if "error" in r]
    for r in errors:
        print(f"trial {r['index']}: {r['error']}", file=stream)
    summary = score([r for r in rows if "error" not in r], range_m=range_m, match_m=match_m)
    summary["errors"] = len(errors)
    summary["not_run"] = trials - len(rows)
    return summary


# --------------------------------------------------------------------------------------- scoring


_EMPTY = (np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))


def _arrays(rows: list) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """ids, p (N, 3) m, v (N, 3) m/s, r (N,) m of recorded track rows: ``[id, x, y, z, vx, vy,
    vz, r]`` lists, or the codec's ``{id, p, v, r}`` objects (format 2, :mod:`aprebot.core.codec`)."""
    if not rows:
        return _EMPTY
    if isinstance(rows[0], dict):
        ts = tracks_from_json(rows, "tracks")
        return ts.ids, ts.p, ts.v, ts.r
    a = np.asarray(rows, dtype=float).reshape(-1, 8)
    return a[:, 0].astype(np.int64), a[:, 1:4], a[:, 4:7], a[:, 7]


class _Frame:
    """One recorded frame, parsed: ``t`` s, ``robot`` (3,) m, ``g`` and ``h`` the (ids, p, v, r)
    arrays of the truth and of the LiDAR tracks."""

    __slots__ = ("t", "robot", "g", "h")

    def __init__(self, f: dict):
        self.t = float(f["t"])
        self.robot = np.asarray(f["robot"], dtype=float)
        self.g = _arrays(f["gt"])
        self.h = _arrays(f["hyp"])


def _period(row: dict) -> float:
    """Seconds between a row's recorded frames."""
    return float(row.get("frame_period_s", _LEGACY_PERIOD_S))


def _moving_since(row: dict, frames: list[_Frame]) -> dict[int, float]:
    """Per obstacle id, the time it started moving: recorded at every tick when the row has it,
    else the first recorded frame with its speed above :data:`MOVING_M_S`."""
    if "moving_since" in row:
        return {int(k): float(v) for k, v in row["moving_since"].items()}
    out: dict[int, float] = {}
    for f in frames:
        for i, s in zip(f.g[0].tolist(), np.linalg.norm(f.g[2], axis=1)):
            if s > MOVING_M_S and i not in out:
                out[i] = f.t
    return out


def _last_moving(frames: list[_Frame]) -> list[dict[int, float]]:
    """Per frame, {obstacle id: the latest recorded frame time (s) up to it at which the
    obstacle's true speed exceeded :data:`MOVING_M_S`}."""
    last: dict[int, float] = {}
    out = []
    for f in frames:
        for i, s in zip(f.g[0].tolist(), np.linalg.norm(f.g[2], axis=1)):
            if s > MOVING_M_S:
                last[i] = f.t
        out.append(dict(last))
    return out


def _frame_sets(f: _Frame, moving: dict[int, float], range_m: float, match_m: float,
                last_moving: dict[int, float] | None = None, linger_s: float = LINGER_S,
                throwers: dict[int, np.ndarray | None] | None = None):
    """(ground-truth rows mask, scored hypothesis rows mask) of one frame. An obstacle counts
    once it has started moving and until it has stood still for ``linger_s`` (``last_moving``:
    when it last moved; None: it counts for ever after it started); a thrower never does. A track
    whose nearest obstacle (xy; every obstacle of the truth, and the throwers the truth lacks at
    their standing point) lies within ``match_m`` and does not count is "don't care"."""
    t, g, h = f.t, f.g, f.h
    throwers = throwers or {}
    robot_xy = f.robot[:2]
    started = np.array([i in moving and moving[i] <= t + 1e-9 and i not in throwers
                        and (last_moving is None or t - last_moving.get(i, moving[i]) <= linger_s + 1e-9)
                        for i in g[0].tolist()], dtype=bool)
    in_range = np.linalg.norm(g[1][:, :2] - robot_xy, axis=1) <= range_m
    is_gt = started & in_range
    keep = np.linalg.norm(h[1][:, :2] - robot_xy, axis=1) <= range_m + match_m
    present = set(g[0].tolist())
    extra = [xy for i, xy in throwers.items() if xy is not None and i not in present]
    pts = np.vstack([g[1][:, :2], *[xy[None, :] for xy in extra]]) if extra else g[1][:, :2]
    counts = np.concatenate([is_gt, np.zeros(len(extra), dtype=bool)])
    if len(h[0]) and len(pts):
        d = np.linalg.norm(h[1][:, None, :2] - pts[None, :, :], axis=2)
        nearest = np.argmin(d, axis=1)
        near = d[np.arange(len(h[0])), nearest] <= match_m
        keep &= ~(near & ~counts[nearest])  # on an obstacle that does not count now: don't care
    return is_gt, keep


def _rmse(sq: list[float]) -> float | None:
    return math.sqrt(sum(sq) / len(sq)) if sq else None


def _mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


class _Errors:
    """Squared errors of matched pairs and radius errors, and their summary."""

    def __init__(self):
        self.pos, self.pos_xy, self.vel, self.vel_xy, self.radius = [], [], [], [], []

    def add(self, gp, gv, gr, hp, hv, hr) -> None:
        dp, dv = hp - gp, hv - gv
        self.pos.append(float(dp @ dp))
        self.pos_xy.append(float(dp[:2] @ dp[:2]))
        self.vel.append(float(dv @ dv))
        self.vel_xy.append(float(dv[:2] @ dv[:2]))
        self.radius.append(abs(float(hr - gr)))

    def summary(self) -> dict:
        return {"matches": len(self.pos), "pos_rmse_m": _rmse(self.pos), "pos_rmse_xy_m": _rmse(self.pos_xy),
                "vel_rmse_m_s": _rmse(self.vel), "vel_rmse_xy_m_s": _rmse(self.vel_xy),
                "radius_err_m": _mean(self.radius)}


class _CameraRows:
    """The camera rows: on the matched pairs whose LiDAR track the camera has (its id in the
    frame's ``cam`` list), the camera's (fused) state against the truth beside the LiDAR's state of
    the same pairs; and the fused state (the camera's where it has the track, else the LiDAR's)
    over all matched pairs."""

    def __init__(self):
        self.fused, self.lidar, self.fused_all = _Errors(), _Errors(), _Errors()
        self.kind_fused: dict[str, _Errors] = defaultdict(_Errors)
        self.kind_lidar: dict[str, _Errors] = defaultdict(_Errors)

    def add(self, cam: list | None, hyp_id: int, kind: str, args: tuple) -> None:
        gp, gv, gr, hp, hv, hr = args
        row = None
        c = _arrays(cam)
        hit = np.flatnonzero(c[0] == hyp_id)
        row = int(hit[0]) if hit.size else None
        if row is None:
            self.fused_all.add(*args)
            return
        fused = (gp, gv, gr, c[1][row], c[2][row], c[3][row])
        self.fused.add(*fused)
        self.fused_all.add(*fused)
        self.lidar.add(*args)
        self.kind_fused[kind].add(*fused)
        self.kind_lidar[kind].add(*args)

    @staticmethod
    def _pair(fused: "_Errors", lidar: "_Errors") -> dict:
        f, l_ = fused.summary(), lidar.summary()
        ratio = (f["pos_rmse_m"] / l_["pos_rmse_m"]) if f["pos_rmse_m"] is not None and l_["pos_rmse_m"] else None
        return {"pairs": f["matches"], **{f"fused_{k}": v for k, v in f.items() if k != "matches"},
                **{f"lidar_{k}": v for k, v in l_.items() if k != "matches"}, "pos_ratio": ratio}

    def summary(self) -> dict:
        out = self._pair(self.fused, self.lidar)
        total = self.fused_all.summary()
        out["share_of_matches"] = out["pairs"] / total["matches"] if total["matches"] else None
        out["all_matches"] = {k: v for k, v in total.items()}
        out["per_kind"] = {k: self._pair(self.kind_fused[k], self.kind_lidar[k]) for k in sorted(self.kind_fused)}
        return out


def _delay_stats(delays: list[float], never: int) -> dict:
    return {"mean": _mean(delays), "median": float(np.median(delays)) if delays else None,
            "max": max(delays) if delays else None, "detected": len(delays), "never_detected": never}


class _TrialScore:
    """One trial scored: its parsed ``frames``, the MOT accumulator (None without frames), per
    frame the (gt, hypothesis) arrays kept, the matched ``pairs`` (frame index, gt row, hypothesis
    row, gt id, hypothesis id), the scored track ids, per object the first tick (s) it is a
    ground-truth object and the first it is matched, the largest 3-D speed (m/s) of each scored
    track, and the throwers."""

    def __init__(self, row: dict, range_m: float, match_m: float):
        import motmetrics as mm

        self.frames = frames = [_Frame(f) for f in row["frames"]]
        self.throwers = thrower_points(row)
        moving = self.moving = _moving_since(row, frames)
        acc = mm.MOTAccumulator(auto_id=False)
        self.kept = []
        self.first_gt: dict[int, float] = {}
        self.hyp_speed: dict[int, float] = {}
        last = _last_moving(frames)
        for fi, f in enumerate(frames):
            is_gt, keep = _frame_sets(f, moving, range_m, match_m, last[fi], throwers=self.throwers)
            g = tuple(a[is_gt] for a in f.g)
            h = tuple(a[keep] for a in f.h)
            for i in g[0].tolist():
                self.first_gt.setdefault(i, f.t)
            for i, sp in zip(h[0].tolist(), np.linalg.norm(h[2], axis=1).tolist()):
                self.hyp_speed[i] = max(sp, self.hyp_speed.get(i, 0.0))
            dist = mm.distances.norm2squared_matrix(g[1][:, :2], h[1][:, :2], max_d2=match_m ** 2)
            acc.update(g[0].tolist(), h[0].tolist(), dist, frameid=fi)
            self.kept.append((g, h))
        self.acc = acc if frames else None
        self.pairs = []
        if frames:
            ev = acc.mot_events
            ev = ev[ev["Type"].isin(["MATCH", "SWITCH"])]
            for (fi, _), oid, hid in zip(ev.index, ev["OId"].to_numpy(), ev["HId"].to_numpy()):
                g, h = self.kept[int(fi)]
                gi = int(np.flatnonzero(g[0] == int(oid))[0])
                hi = int(np.flatnonzero(h[0] == int(hid))[0])
                self.pairs.append((int(fi), gi, hi, int(oid), int(hid)))
        self.pairs.sort()
        self.first_match: dict[int, float] = {}
        for fi, _, _, oid, _ in self.pairs:
            self.first_match.setdefault(oid, frames[fi].t)
        self.scored_hyp = set(self.hyp_speed)
        self.false_ids = self.scored_hyp - {hid for *_, hid in self.pairs}


def band_label(lo: float, hi: float) -> str:
    """The name of a speed band: '0.15-0.3', or '>=1' for an open one (m/s)."""
    return f">={lo:g}" if math.isinf(hi) else f"{lo:g}-{hi:g}"


def _band_of(speed_m_s: float) -> str:
    for lo, hi in SPEED_BANDS_M_S:
        if lo <= speed_m_s < hi:
            return band_label(lo, hi)
    return band_label(*SPEED_BANDS_M_S[-1])


def _people_tracking(row: dict, ts: _TrialScore, kinds: dict[int, str], near_m: float) -> list[dict]:
    """Per person of a trial (throwers excepted): its speed band, whether and when (s) it came
    within ``near_m`` (xy) of the robot as a ground-truth object, the delay (s) from then to its
    first match, and from that match on its moving time (s) within ``near_m`` and the part of it
    not matched."""
    frames, kept = ts.frames, ts.kept
    period = _period(row)
    matched = {(fi, oid) for fi, _, _, oid, _ in ts.pairs}
    people = sorted(i for i, k in kinds.items() if k == "human" and i not in ts.throwers)
    speeds: dict[int, list[float]] = defaultdict(list)
    for f in frames:
        for i, sp in zip(f.g[0].tolist(), np.hypot(f.g[2][:, 0], f.g[2][:, 1]).tolist()):
            if kinds.get(i) == "human" and sp > MOVING_M_S:
                speeds[i].append(sp)
    out = []
    for oid in people:
        rec = {"id": oid, "band": _band_of(float(np.median(speeds[oid])) if speeds[oid] else 0.0),
               "near": False, "delay_s": None, "moving_s": 0.0, "dropped_s": 0.0}
        near_fi = track_fi = None
        for fi, (g, _) in enumerate(kept):
            hit = np.flatnonzero(g[0] == oid)
            if not hit.size:
                continue
            j = int(hit[0])
            if float(np.hypot(*(g[1][j, :2] - frames[fi].robot[:2]))) > near_m:
                continue
            if near_fi is None:
                near_fi = fi
            if track_fi is None and (fi, oid) in matched:
                track_fi = fi
            if track_fi is not None and float(np.hypot(g[2][j, 0], g[2][j, 1])) > MOVING_M_S:
                rec["moving_s"] += period
                if (fi, oid) not in matched:
                    rec["dropped_s"] += period
        if near_fi is not None:
            rec["near"] = True
            if track_fi is not None:
                rec["delay_s"] = frames[track_fi].t - frames[near_fi].t
        out.append(rec)
    return out


def _speed_band_summary(people: list[dict]) -> dict:
    out = {}
    for lo, hi in SPEED_BANDS_M_S:
        label = band_label(lo, hi)
        rows = [p for p in people if p["band"] == label]
        near = [p for p in rows if p["near"]]
        delays = [p["delay_s"] for p in near if p["delay_s"] is not None]
        moving = sum(p["moving_s"] for p in near)
        dropped = sum(p["dropped_s"] for p in near)
        out[label] = {"lo_m_s": lo, "hi_m_s": None if math.isinf(hi) else hi, "people": len(rows),
                      "near": len(near), "tracked": len(delays), "never_tracked": len(near) - len(delays),
                      "track_delay_s": {"mean": _mean(delays),
                                        "median": float(np.median(delays)) if delays else None,
                                        "max": max(delays) if delays else None},
                      "moving_s": moving, "dropped_s": dropped,
                      "dropped_share": dropped / moving if moving > 0 else None,
                      "objects_dropped": sum(1 for p in near if p["dropped_s"] > 0)}
    return out


def score(rows: list[dict], *, range_m: float = RANGE_M, match_m: float = MATCH_M, near_m: float = NEAR_M) -> dict:
    """The figures of recorded trials (``frames.jsonl`` lines without an error); see the module
    docstring for the definitions. Figures with nothing to measure are None."""
    import motmetrics as mm

    rows = sorted(rows, key=lambda r: r["index"])
    accs, names, by_scenario = [], [], defaultdict(list)
    overall = _Errors()
    per_kind: dict[str, _Errors] = defaultdict(_Errors)
    kind_delays, kind_never, kind_objects = defaultdict(list), defaultdict(int), defaultdict(int)
    delays, never = [], 0
    false_tracks = {"all": [0, 0.0], "clutter": [0, 0.0], "no_clutter": [0, 0.0]}  # [count, scored s]
    false_fast = 0
    frames_total = 0
    camera = _CameraRows()
    people: list[dict] = []
    fast: dict[str, list[dict]] = defaultdict(list)
    for row in rows:
        ts = _TrialScore(row, range_m, match_m)
        kinds = {int(k): v for k, v in row.get("kinds", {}).items()}
        people += _people_tracking(row, ts, kinds, near_m)
        for o in fast_objects(row, ts, kinds):
            fast[o["kind"]].append(o)
        n_frames = len(ts.frames)
        frames_total += n_frames
        if ts.acc is not None:
            accs.append(ts.acc)
            names.append(f"{row['index']}")
            by_scenario[row.get("scenario", "?")].append(len(accs) - 1)
        for fi, gi, hi, oid, hid in ts.pairs:
            g, h = ts.kept[fi]
            args = (g[1][gi], g[2][gi], g[3][gi], h[1][hi], h[2][hi], h[3][hi])
            overall.add(*args)
            per_kind[kinds.get(oid, "?")].add(*args)
            camera.add(row["frames"][fi].get("cam"), hid, kinds.get(oid, "?"), args)
        for oid, t0 in ts.first_gt.items():
            kind = kinds.get(oid, "?")
            kind_objects[kind] += 1
            if oid in ts.first_match:
                delays.append(ts.first_match[oid] - t0)
                kind_delays[kind].append(ts.first_match[oid] - t0)
            else:
                never += 1
                kind_never[kind] += 1
        n_false = len(ts.false_ids)
        false_fast += false_fast_tracks(ts)
        seconds = n_frames * _period(row)
        for key in ("all", "clutter" if row.get("clutter") else "no_clutter"):
            false_tracks[key][0] += n_false
            false_tracks[key][1] += seconds
    mot, per_scenario = {}, {}
    if accs:
        mh = mm.metrics.create()
        table = mh.compute_many(accs, names=names, metrics=MOT_METRICS, generate_overall=True)
        mot = {k: table.loc["OVERALL", k] for k in MOT_METRICS}
        for scen, idx in sorted(by_scenario.items()):
            if len(idx) == 1:
                sub = table.loc[names[idx[0]]]
            else:
                sub = mh.compute_many([accs[i] for i in idx], names=[names[i] for i in idx],
                                      metrics=["mota", "idf1"], generate_overall=True).loc["OVERALL"]
            per_scenario[scen] = {"trials": len(idx), "mota": sub["mota"], "idf1": sub["idf1"]}
    err = overall.summary()
    per_min = lambda c: c[0] / (c[1] / 60.0) if c[1] > 0 else None  # noqa: E731
    stats = _delay_stats(delays, never)
    kinds_all = sorted(set(per_kind) | set(kind_objects))
    cam = camera.summary()
    out = {
        "fused_pos_rmse_m": cam["fused_pos_rmse_m"],
        "fused_vel_rmse_m_s": cam["fused_vel_rmse_m_s"],
        "camera": cam,
        "pos_rmse_m": err["pos_rmse_m"],
        "vel_rmse_m_s": err["vel_rmse_m_s"],
        "radius_err_m": err["radius_err_m"],
        "mota": mot.get("mota"),
        "idf1": mot.get("idf1"),
        "false_tracks_per_min": per_min(false_tracks["all"]),
        "detect_delay_s": stats["mean"],
        "detect_delay_stats": stats,
        "pos_rmse_xy_m": err["pos_rmse_xy_m"],
        "vel_rmse_xy_m_s": err["vel_rmse_xy_m_s"],
        "matches": err["matches"],
        "false_tracks": false_tracks["all"][0],
        "false_tracks_per_min_clutter": per_min(false_tracks["clutter"]),
        "false_tracks_per_min_no_clutter": per_min(false_tracks["no_clutter"]),
        "clutter_trials": sum(1 for r in rows if r.get("clutter")),
        "gt_objects": sum(kind_objects.values()),
        "never_detected": never,
        "mot": mot,
        "false_fast_tracks": false_fast,
        "per_kind": {k: {**per_kind[k].summary(), "gt_objects": kind_objects[k],
                         "detect_delay_s": _mean(kind_delays[k]), "never_detected": kind_never[k],
                         **(fast_kind(fast[k]) if k in FAST_KINDS else {})}
                     for k in kinds_all},
        "per_scenario": per_scenario,
        "per_speed_band": _speed_band_summary(people),
        "near_m": near_m,
        "trials": len(rows),
        "frames": frames_total,
        "scored_s": false_tracks["all"][1],
        "range_m": range_m,
        "match_m": match_m,
    }
    return json_safe(out)


# ------------------------------------------------------------------------------------ the report


def _f(x, fmt: str = ".3f", unit: str = "") -> str:
    return "-" if x is None else f"{x:{fmt}}{unit}"


def format_score(s: dict, title: str) -> str:
    """A short table of :func:`score`'s figures."""
    d = s["detect_delay_stats"]
    mot = s.get("mot") or {}
    lines = [
        f"{title}: {s['trials']} trial(s), {s['frames']} scored frames ({s['scored_s']:.1f} s), "
        f"range {s['range_m']:g} m, match {s['match_m']:g} m"
        + (f"; {s['errors']} error(s)" if s.get("errors") else "")
        + (f"; {s['not_run']} not run" if s.get("not_run") else ""),
        f"  MOTA {_f(s['mota'])}   IDF1 {_f(s['idf1'])}   matches {s['matches']}   switches "
        f"{mot.get('num_switches', '-')}   false positives {mot.get('num_false_positives', '-')}   "
        f"misses {mot.get('num_misses', '-')}",
        f"  position RMSE {_f(s['pos_rmse_m'], unit=' m')} (xy {_f(s['pos_rmse_xy_m'], unit=' m')})   "
        f"velocity RMSE {_f(s['vel_rmse_m_s'], unit=' m/s')} (xy {_f(s['vel_rmse_xy_m_s'], unit=' m/s')})   "
        f"radius error {_f(s['radius_err_m'], unit=' m')}",
        f"  false tracks {s['false_tracks']} = {_f(s['false_tracks_per_min'], '.2f')}/min"
        + (f" (clutter scenes {_f(s['false_tracks_per_min_clutter'], '.2f')}/min, "
           f"others {_f(s['false_tracks_per_min_no_clutter'], '.2f')}/min)" if s["clutter_trials"] else "")
        + f", {s.get('false_fast_tracks', 0)} faster than {FAST_TRACK_M_S:g} m/s",
        f"  detection delay mean {_f(d['mean'], '.2f', ' s')}, median {_f(d['median'], '.2f', ' s')}, "
        f"max {_f(d['max'], '.2f', ' s')}; {d['detected']} of {s['gt_objects']} objects detected, "
        f"{d['never_detected']} never",
    ]
    cam = s.get("camera") or {}
    if cam.get("pairs"):
        lines.append(
            f"  camera has the track in {cam['pairs']} matches ({100 * cam['share_of_matches']:.0f} %): fused position "
            f"RMSE {_f(cam['fused_pos_rmse_m'], unit=' m')} (xy {_f(cam['fused_pos_rmse_xy_m'], unit=' m')}) against "
            f"LiDAR {_f(cam['lidar_pos_rmse_m'], unit=' m')} (xy {_f(cam['lidar_pos_rmse_xy_m'], unit=' m')}), ratio "
            f"{_f(cam['pos_ratio'], '.2f')}; velocity {_f(cam['fused_vel_rmse_m_s'], unit=' m/s')} against "
            f"{_f(cam['lidar_vel_rmse_m_s'], unit=' m/s')}; radius error {_f(cam['fused_radius_err_m'], unit=' m')} "
            f"against {_f(cam['lidar_radius_err_m'], unit=' m')}")
        for kind, k in cam["per_kind"].items():
            lines.append(f"    {kind:8s} {k['pairs']:5d} pairs: position {_f(k['fused_pos_rmse_m'])} against "
                         f"{_f(k['lidar_pos_rmse_m'])} m, velocity {_f(k['fused_vel_rmse_m_s'])} against "
                         f"{_f(k['lidar_vel_rmse_m_s'])} m/s")
    if s["per_kind"]:
        lines.append(f"  {'kind':8s} {'objects':>7s} {'matches':>7s} {'pos RMSE':>9s} {'vel RMSE':>9s} "
                     f"{'radius':>7s} {'delay':>6s} {'never':>5s}")
        for kind, k in s["per_kind"].items():
            lines.append(f"  {kind:8s} {k['gt_objects']:7d} {k['matches']:7d} {_f(k['pos_rmse_m']):>9s} "
                         f"{_f(k['vel_rmse_m_s']):>9s} {_f(k['radius_err_m']):>7s} "
                         f"{_f(k['detect_delay_s'], '.2f'):>6s} {k['never_detected']:5d}")
    fast = {k: v for k, v in s["per_kind"].items() if k in FAST_KINDS and "release_to_track_s" in v}
    if fast:
        lines.append(f"  fast obstacles: release to the first matched tick (s), velocity RMSE over the track's first "
                     f"{EARLY_S:g} s (m/s), error of the {FORECAST_S:g} s forecast at closest approach (m)")
        lines.append(f"  {'kind':10s} {'objects':>7s} {'never':>5s} {'median':>6s} {'p90':>5s} {'max':>5s} "
                     f"{'vel RMSE':>8s} {'forecast':>8s} {'missing':>7s}")

        def fast_line(name: str, v: dict) -> str:
            d = v["release_to_track_s"]
            return (f"  {name:10s} {v['gt_objects']:7d} {v['never_detected']:5d} {_f(d['median'], '.2f'):>6s} "
                    f"{_f(d['p90'], '.2f'):>5s} {_f(d['max'], '.2f'):>5s} {_f(v['vel_rmse_first_0_3s_m_s'], '.2f'):>8s} "
                    f"{_f(v['forecast_err_at_closest_m']):>8s} {v['forecast_missing']:7d}")

        for kind, k in fast.items():
            lines.append(fast_line(kind, k))
            if kind == "ball":
                lines += [fast_line("  " + d, v) for d, v in k["per_direction"].items() if v["gt_objects"]]
    bands = {b: v for b, v in (s.get("per_speed_band") or {}).items() if v["people"]}
    if bands:
        lines.append(f"  people by speed (m/s), from within {s.get('near_m', NEAR_M):g} m: track delay (s) to the first "
                     "match, share of moving time dropped after it")
        lines.append(f"  {'band':9s} {'people':>6s} {'near':>5s} {'never':>5s} {'delay mean':>10s} {'median':>6s} "
                     f"{'max':>5s} {'moving s':>8s} {'dropped':>7s} {'objects':>7s}")
        for b, v in bands.items():
            d = v["track_delay_s"]
            share = "-" if v["dropped_share"] is None else f"{100 * v['dropped_share']:.1f} %"
            lines.append(f"  {b:9s} {v['people']:6d} {v['near']:5d} {v['never_tracked']:5d} {_f(d['mean'], '.2f'):>10s} "
                         f"{_f(d['median'], '.2f'):>6s} {_f(d['max'], '.2f'):>5s} {v['moving_s']:8.1f} {share:>7s} "
                         f"{v['objects_dropped']:7d}")
    return "\n".join(lines)
