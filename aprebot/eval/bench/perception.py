"""``aprebot bench perception``: latency of the LiDAR pipeline (``--perception lidar``) per
MID-360 frame from the simulator, on one core.

Two phases per scene, so that only the perception is timed:

1. **record**: the simulator runs the scene with the MID-360 on (no camera) while the robot walks
   at :data:`COMMAND` (forward and turning at 1 rad/s, so deskew has work to do); every control
   tick's (time, odometry, LiDAR frame or None) is kept in memory;
2. **replay**: a fresh :class:`~aprebot.perception.lidar.pipeline.LidarPerception` is fed the recorded
   ticks exactly as :func:`aprebot.robot.mission.run_mission` feeds it (``update`` every tick: the
   pose goes into ``pipeline.poses``, a frame is checked and, when usable, processed), with
   ``time.perf_counter`` around ``pipeline.process`` and its ``last_timing_ms`` stages kept.
   The first ``warmup`` processed frames are left out of the figures.

Scenes (:data:`SCENES`): the default scenario in the open field (only ~3k of the 20k rays
return: the rest go to the sky), ``clutter_walk`` (a wall and boxes) and ``bench_room``, an
indoor room where nearly every ray returns (its walls are 8 m high, so that the steep rays —
the MID-360 looks up to 52° — hit a wall instead of the sky). The headline figures
(``lidar_median_ms``, ``lidar_p95_ms``, ``stages_median_ms``) are those of ``bench_room`` when it
is run (the heaviest frames), else of the scene with the largest median; ``overall`` pools every
scene's frames and ``scenes`` has one block per scene.

The camera pathway (``--perception lidar+camera``) is timed the same way on ``bench_camera``
(two people and a ball in front of the standing robot, a box): RGB-D frames are recorded at
:data:`CAMERA_SIZE` (640×480, the D435's colour size, whatever the config's camera size), then
each is replayed through a fresh :class:`~aprebot.perception.camera.pipeline.CameraPipeline` (detector,
ByteTrack, depth BFS segmentation, back-projection and 3-D state) with the pose odometry gave:
``camera_median_ms`` is the median wall time of ``CameraPipeline.process``.

One core: :func:`aprebot.eval.bench.tick.one_core` (every thread of the process, BLAS pools limited to one
thread; onnxruntime with one intra-op thread). No torch is imported.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, field

import numpy as np

from aprebot.eval.bench.tick import one_core
from aprebot.core.frames import rig_from_config

__all__ = ["SCENES", "ROOM", "COMMAND", "TARGET_MEDIAN_MS", "TARGET_P95_MS", "CAMERA_SCENE", "CAMERA_SIZE",
           "TARGET_CAMERA_MEDIAN_MS", "record_scene", "replay_scene", "record_camera", "replay_camera",
           "bench_camera", "bench_perception", "format_bench_perception"]

ROOM = "bench_room"  #: the indoor scene: nearly every ray returns
SCENES = (None, "clutter_walk", ROOM)  #: default scenes (None: the default scenario, open field)
COMMAND = (0.3, 0.0, 1.0)  #: (vx m/s, vy m/s, yaw rate rad/s) while recording
TARGET_MEDIAN_MS = 10.0
TARGET_P95_MS = 20.0
CAMERA_SCENE = "bench_camera"  #: the camera bench's scene
CAMERA_SIZE = (640, 480)  #: (width, height) px of the camera bench's frames
TARGET_CAMERA_MEDIAN_MS = 15.0

#: The per-frame counts of ``last_timing_ms`` reported beside the stage times.
COUNTS = ("points_in", "points_roi", "voxels", "clusters")


@dataclass
class Recording:
    """One scene's recorded ticks: ``ticks`` [(t_s, Odometry, LidarFrame or None)] in order."""

    scenario: str
    seed: int
    ticks: list = field(default_factory=list)
    frames: int = 0
    fell: bool = False
    record_s: float = 0.0


def record_scene(config, scenario: str | None, frames: int, seed: int = 0,
                 command: tuple[float, float, float] = COMMAND) -> Recording:
    """Run ``scenario`` in the simulator, LiDAR on and camera off, commanding ``command`` every
    tick, until ``frames`` LiDAR frames have arrived (or the robot falls); keep every tick."""
    from aprebot.eval.trial import _sim, load_trial
    from aprebot.core.frames import VelocityCommand

    backend, _ = _sim()
    trial = load_trial(scenario, None, seed)
    rec = Recording(trial.scenario, seed)
    cmd = VelocityCommand(*map(float, command))
    start = time.perf_counter()
    with backend.SimRobot(trial, config) as robot:
        robot.enable_sensors(lidar=True, camera=False)
        ticks_per_frame = max(1, int(round(1.0 / (config.lidar.rate_hz * robot.control_period_s))))
        max_ticks = (frames + 2) * ticks_per_frame * 2
        for _ in range(max_ticks):
            t = robot.now_s()
            odom = robot.odometry()
            frame = robot.lidar()
            rec.ticks.append((t, odom, frame))
            rec.frames += frame is not None
            if rec.frames >= frames:
                break
            robot.send(cmd)
            robot.wait_tick()
            if robot.health().fallen:
                rec.fell = True
                break
    rec.record_s = time.perf_counter() - start
    return rec


def replay_scene(config, rec: Recording, warmup: int) -> dict:
    """Feed ``rec`` through a fresh LiDAR perception as the mission loop would; per processed
    frame: wall ms of ``process``, its stage ms and counts. Returns arrays (warm-up included,
    flagged by ``warmup``) and the perception's counters."""
    from aprebot.perception.lidar.pipeline import STAGES, LidarPerception

    perception = LidarPerception(config, rig_from_config(config))
    pipe = perception.pipeline
    process = pipe.process
    wall_ms: list[float] = []
    stages: list[dict] = []
    clock = time.perf_counter

    def timed_process(*args) -> None:
        t0 = clock()
        process(*args)
        wall_ms.append(1e3 * (clock() - t0))
        stages.append(dict(pipe.last_timing_ms))

    pipe.process = timed_process
    gc.collect()
    gc.freeze()  # as run_mission does: start-up objects (and the recording) leave the GC's scans
    try:
        for t, odom, frame in rec.ticks:
            perception.update(t, odom, frame, None)
    finally:
        gc.unfreeze()
        del pipe.process
    keys = (*STAGES, "total", *COUNTS)
    table = {k: np.array([s.get(k, np.nan) for s in stages], dtype=float) for k in keys}
    return {"wall_ms": np.array(wall_ms), "table": table, "warmup": min(warmup, len(wall_ms)),
            "stats": perception.stats()}


def record_camera(config, scenario: str, frames: int, seed: int = 0) -> Recording:
    """Run ``scenario`` with the RGB-D camera on at :data:`CAMERA_SIZE` and the robot standing,
    until ``frames`` camera frames have arrived; ``ticks`` holds (t_s, Odometry, RGBDFrame)."""
    from aprebot.eval.trial import _sim, load_trial
    from aprebot.core.frames import VelocityCommand

    backend, _ = _sim()
    trial = load_trial(scenario, None, seed)
    rec = Recording(trial.scenario, seed)
    start = time.perf_counter()
    with backend.SimRobot(trial, _camera_config(config)) as robot:
        robot.enable_sensors(lidar=False, camera=True)
        for _ in range(int(frames / (config.camera.rate_hz * robot.control_period_s)) * 2 + 10):
            frame = robot.rgbd()
            if frame is not None:
                rec.ticks.append((robot.now_s(), robot.odometry(), frame))
                rec.frames += 1
                if rec.frames >= frames:
                    break
            robot.send(VelocityCommand())
            robot.wait_tick()
    rec.record_s = time.perf_counter() - start
    return rec


def _camera_config(config):
    w, h = CAMERA_SIZE
    return config.with_sets([f"camera.width_px={w}", f"camera.height_px={h}"])


def replay_camera(config, rec: Recording, warmup: int) -> dict:
    """Each recorded RGB-D frame through a fresh camera pipeline: wall ms of ``process`` and its
    stage ms per frame (warm-up included, flagged by ``warmup``), and the pipeline's counters."""
    from aprebot.perception.camera.pipeline import CAMERA_STAGES, CameraPipeline

    cfg = _camera_config(config)
    rig = rig_from_config(cfg)
    pipe = CameraPipeline(cfg, rig)
    base_height = cfg.lidar_tracking.base_height_m
    wall_ms, stages, clock = [], [], time.perf_counter
    gc.collect()
    gc.freeze()
    try:
        for _, odom, frame in rec.ticks:
            wfc = odom.world_from_body.compose(rig.body_from_camera)
            t0 = clock()
            pipe.process(frame, wfc, float(odom.p[2]) - base_height)
            wall_ms.append(1e3 * (clock() - t0))
            stages.append(dict(pipe.last_timing_ms, tracks=float(len(pipe.tracks))))
    finally:
        gc.unfreeze()
    keys = (*CAMERA_STAGES, "total", "detections", "tracks")
    table = {k: np.array([s.get(k, np.nan) for s in stages], dtype=float) for k in keys}
    return {"wall_ms": np.array(wall_ms), "table": table, "warmup": min(warmup, len(wall_ms)),
            "counts": dict(pipe.counts)}


def bench_camera(config, frames: int = 50, warmup: int = 5, seed: int = 0, scenario: str = CAMERA_SCENE) -> dict:
    """The camera pathway's figures (see the module docstring); call inside :func:`one_core`."""
    from aprebot.perception.camera.pipeline import CAMERA_STAGES

    rec = record_camera(config, scenario, frames + warmup, seed)
    res = replay_camera(config, rec, warmup)
    w = res["warmup"]
    wall, table = res["wall_ms"][w:], {k: v[w:] for k, v in res["table"].items()}
    if not wall.size:
        raise ValueError(f"{scenario}: no camera frame recorded")
    median = float(np.median(wall))
    return {
        "camera_median_ms": _r(median), "camera_p95_ms": _r(np.percentile(wall, 95)), "camera_max_ms": _r(wall.max()),
        "stages_median_ms": {s: _r(np.median(table[s])) for s in CAMERA_STAGES},
        "detections_median": _r(np.median(table["detections"]), 1), "tracks_median": _r(np.median(table["tracks"]), 1),
        "frames_with_detections": int(np.count_nonzero(table["detections"] > 0)),
        "frames": int(wall.size), "frames_warmup": w, "scene": rec.scenario, "seed": seed,
        "image_px": list(CAMERA_SIZE), "counts": res["counts"], "record_s": _r(rec.record_s, 2),
        "target_median_ms": TARGET_CAMERA_MEDIAN_MS, "target_met": median <= TARGET_CAMERA_MEDIAN_MS,
    }


def _r(x: float, digits: int = 3) -> float:
    return round(float(x), digits)


def _block(wall_ms: np.ndarray, table: dict) -> dict:
    """Figures of a set of timed frames: wall ms median/p95/max/mean, stage medians and p95s,
    count medians."""
    from aprebot.perception.lidar.pipeline import STAGES

    n = int(wall_ms.size)
    if n == 0:
        return {"frames": 0, "median_ms": None, "p95_ms": None, "max_ms": None, "mean_ms": None,
                "stages_median_ms": {s: None for s in STAGES}, "stages_p95_ms": {s: None for s in STAGES},
                **{f"{c}_median": None for c in COUNTS}, **{f"{c}_max": None for c in COUNTS}}
    return {
        "frames": n,
        "median_ms": _r(np.median(wall_ms)), "p95_ms": _r(np.percentile(wall_ms, 95)),
        "max_ms": _r(wall_ms.max()), "mean_ms": _r(wall_ms.mean()),
        "stages_median_ms": {s: _r(np.median(table[s]), 4) for s in STAGES},
        "stages_p95_ms": {s: _r(np.percentile(table[s], 95), 4) for s in STAGES},
        **{f"{c}_median": _r(np.median(table[c]), 1) for c in COUNTS},
        **{f"{c}_max": _r(table[c].max(), 1) for c in COUNTS},
    }


def bench_perception(config, scenarios=None, frames: int = 50, warmup: int = 5, seed: int = 0,
                     camera: bool = True) -> dict:
    """Record each scene (``scenarios``: names or files, None entries for the default scenario;
    default :data:`SCENES`) for ``frames + warmup`` LiDAR frames, replay it through the LiDAR
    pipeline on one core, and report ms per frame (see the module docstring); with ``camera``,
    the camera pathway's figures too (``camera_median_ms`` and the ``camera`` block)."""
    if frames < 1 or warmup < 0:
        raise ValueError("frames must be >= 1 and warmup >= 0")
    threads = one_core()
    scenes: dict[str, dict] = {}
    pooled_wall: list[np.ndarray] = []
    pooled_table: list[dict] = []
    for scenario in (SCENES if scenarios is None else scenarios):
        rec = record_scene(config, scenario, frames + warmup, seed)
        if rec.scenario in scenes:
            continue
        res = replay_scene(config, rec, warmup)
        w = res["warmup"]
        wall, table = res["wall_ms"][w:], {k: v[w:] for k, v in res["table"].items()}
        pooled_wall.append(wall)
        pooled_table.append(table)
        scenes[rec.scenario] = {
            **_block(wall, table),
            "frames_recorded": rec.frames, "frames_warmup": w,
            "frames_skipped": int(res["stats"].get("lidar_frames_bad", 0)),
            "ticks": len(rec.ticks), "fell": rec.fell, "seed": rec.seed,
            "record_s": _r(rec.record_s, 2),
        }
    if not scenes:
        raise ValueError("no scenes to run")
    if ROOM in scenes:
        headline = ROOM
    else:
        headline = max(scenes, key=lambda s: -1.0 if scenes[s]["median_ms"] is None else scenes[s]["median_ms"])
    keys = pooled_table[0].keys()
    overall = _block(np.concatenate(pooled_wall), {k: np.concatenate([t[k] for t in pooled_table]) for k in keys})
    head = scenes[headline]
    cam = bench_camera(config, frames, warmup, seed) if camera else None
    met = (head["median_ms"] is not None and head["median_ms"] <= TARGET_MEDIAN_MS
           and head["p95_ms"] <= TARGET_P95_MS)
    return {
        "lidar_median_ms": head["median_ms"], "lidar_p95_ms": head["p95_ms"], "lidar_max_ms": head["max_ms"],
        "stages_median_ms": head["stages_median_ms"],
        "headline_scene": headline,
        "targets": {"median_ms": TARGET_MEDIAN_MS, "p95_ms": TARGET_P95_MS}, "targets_met": met,
        "overall": overall, "scenes": scenes,
        "frames_per_scene": frames, "warmup_frames": warmup, "seed": seed,
        "command": {"vx_m_s": COMMAND[0], "vy_m_s": COMMAND[1], "yaw_rate_rad_s": COMMAND[2]},
        "lidar_points_per_frame": config.lidar.points_per_frame, "deskew": bool(config.lidar_tracking.deskew),
        "core": threads["core"], "threads": threads,
        "camera_median_ms": cam["camera_median_ms"] if cam else None, "camera": cam,
    }


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def format_bench_perception(r: dict) -> str:
    from aprebot.perception.lidar.pipeline import STAGES

    c = r["command"]
    th = r["threads"]
    lines = [f"LiDAR pipeline (--perception lidar) per MID-360 frame ({r['lidar_points_per_frame']} rays), "
             f"one core ({r['core']}; {th['threads_pinned']} threads pinned, threadpoolctl "
             f"{'on' if th['threadpoolctl'] else 'not installed'}), {r['frames_per_scene']} frames per scene "
             f"after {r['warmup_frames']} warm-up; robot walking {c['vx_m_s']:g} m/s turning "
             f"{c['yaw_rate_rad_s']:g} rad/s, deskew {'on' if r['deskew'] else 'off'}:"]
    lines.append(f"  {'':<14} {'':>6} {'per-frame medians':>27}  {'ms per frame':>23}  | stage medians (ms)")
    lines.append(f"  {'scene':<14} {'frames':>6} {'pts in':>7} {'ROI':>6} {'voxels':>6} {'clust':>5}  "
                 f"{'median':>7} {'p95':>7} {'max':>7}  | " + " ".join(f"{s:>8}" for s in STAGES))

    def row(name: str, b: dict) -> str:
        st = b["stages_median_ms"]
        return (f"  {name:<14} {b['frames']:>6} {_fmt(b['points_in_median'], '7.0f')} "
                f"{_fmt(b['points_roi_median'], '6.0f')} {_fmt(b['voxels_median'], '6.0f')} "
                f"{_fmt(b['clusters_median'], '5.0f')}  {_fmt(b['median_ms'], '7.2f')} "
                f"{_fmt(b['p95_ms'], '7.2f')} {_fmt(b['max_ms'], '7.2f')}  | "
                + " ".join(_fmt(st[s], '8.3f') for s in STAGES))

    for name, b in r["scenes"].items():
        lines.append(row(name, b))
    if len(r["scenes"]) > 1:
        lines.append(row("all scenes", r["overall"]))
    lines.append("  (ms per frame: wall time of LidarPipeline.process; ROI: points kept by the filter)")
    notes = []
    for name, b in r["scenes"].items():
        if b["fell"]:
            notes.append(f"{name}: the robot fell while recording ({b['frames_recorded']} frames)")
        if b["frames_skipped"]:
            notes.append(f"{name}: {b['frames_skipped']} frames refused by the pipeline's check")
    if notes:
        lines.append("  notes: " + "; ".join(notes))
    verdict = "met" if r["targets_met"] else "NOT met"
    lines.append(f"  headline ({r['headline_scene']}): median {_fmt(r['lidar_median_ms'], '.2f')} ms "
                 f"(target <= {r['targets']['median_ms']:g}), p95 {_fmt(r['lidar_p95_ms'], '.2f')} ms "
                 f"(target <= {r['targets']['p95_ms']:g}): {verdict}")
    cam = r.get("camera")
    if cam:
        from aprebot.perception.camera.pipeline import CAMERA_STAGES

        st = cam["stages_median_ms"]
        w, h = cam["image_px"]
        lines.append(f"Camera pipeline (--perception lidar+camera: detector, ByteTrack, depth BFS, back-projection) "
                     f"per {w}x{h} RGB-D frame, {cam['scene']}, {cam['frames']} frames after {cam['frames_warmup']} "
                     f"warm-up; median {cam['detections_median']:g} detections and {cam['tracks_median']:g} tracks "
                     f"per frame ({cam['frames_with_detections']} frames with detections):")
        lines.append(f"  median {cam['camera_median_ms']:.2f} ms, p95 {cam['camera_p95_ms']:.2f}, max "
                     f"{cam['camera_max_ms']:.2f} | stage medians (ms): "
                     + ", ".join(f"{s} {st[s]:.3f}" for s in CAMERA_STAGES))
        lines.append(f"  camera_median_ms {cam['camera_median_ms']:.2f} (target <= {cam['target_median_ms']:g}): "
                     f"{'met' if cam['target_met'] else 'NOT met'}")
    return "\n".join(lines)
