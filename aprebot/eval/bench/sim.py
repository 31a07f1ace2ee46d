"""``aprebot bench sim``: real-time factor of the closed loop in the simulator, on one core.

Three measurements on the same scenario and seed, each ``seconds`` of simulated time after
start-up (model build, stand-up and renderer creation are not timed):

- ``rtf_full``: the default mission: MID-360 ray casting and RGB-D rendering on, LiDAR and camera
  perception (``--perception lidar+camera``: Alg. 1 and Alg. 2 with the detector) on every frame;
- ``rtf_lidar``: LiDAR perception (Alg. 1) on the MID-360 frames, no rendering;
- ``rtf_fast``: privileged perception, no LiDAR and no rendering — the oracle's fast path.

Both run the mission loop itself (:func:`aprebot.robot.mission.run_mission`) and report its wall time
per tick split into the robot's tick (physics, policy, sensors: ``sim_ms_per_tick``) and the
rest (odometry checks, perception, the tree: ``controller_ms_per_tick``).
"""

from __future__ import annotations

import time

from aprebot.eval.bench.tick import pin_one_core
from aprebot.decision.controller import Controller
from aprebot.robot.mission import run_mission
from aprebot.perception.modes import build_perception

__all__ = ["bench_sim", "format_bench_sim"]


def _measure(trial, config, tree: str, seconds: float, sensors: bool, mode: str = "privileged") -> dict:
    """One timed run of the mission loop (:func:`aprebot.robot.mission.run_mission`, no logs, no
    truth): its wall time split between the robot's tick (physics, policy, sensors) and the rest
    (odometry checks, perception, the tree)."""
    from aprebot.eval.missions.trial import _sim

    backend, _ = _sim()
    controller = Controller(tree, config)
    with backend.SimRobot(trial, config) as robot:
        perception = build_perception(mode, config, robot.rig, oracle=robot.oracle_tracks)
        robot.enable_sensors(lidar=sensors or perception.needs_lidar, camera=sensors or perception.needs_camera)
        in_tick = [0.0]
        step = robot.wait_tick

        def timed_wait_tick() -> None:
            a = time.perf_counter()
            step()
            in_tick[0] += time.perf_counter() - a

        robot.wait_tick = timed_wait_tick
        result = run_mission(robot, perception, controller, seconds,
                             stale_odometry_s=config.mission.stale_odometry_s)
    n, wall = result.ticks, result.wall_s
    return {"rtf": round(result.sim_s / wall, 2), "wall_s": round(wall, 3),
            "controller_ms_per_tick": round(1e3 * (wall - in_tick[0]) / n, 3),
            "sim_ms_per_tick": round(1e3 * in_tick[0] / n, 3),
            "frames": {"lidar": result.counters["lidar_frames"], "rgbd": result.counters["rgbd_frames"]}}


def bench_sim(config, tree: str, scenario: str | None = None, seconds: float = 4.0, seed: int = 0) -> dict:
    from aprebot.eval.missions.trial import load_trial

    core = pin_one_core()
    trial = load_trial(scenario, None, seed)
    full = _measure(trial, config, tree, seconds, sensors=True, mode="lidar+camera")
    lidar = _measure(trial, config, tree, seconds, sensors=False, mode="lidar")
    fast = _measure(trial, config, tree, seconds, sensors=False)
    return {"rtf_full": full["rtf"], "rtf_lidar": lidar["rtf"], "rtf_fast": fast["rtf"], "full": full,
            "lidar": lidar, "fast": fast,
            "scenario": trial.scenario, "seed": seed, "sim_seconds": seconds, "core": core,
            "lidar_points_per_frame": config.lidar.points_per_frame,
            "camera": f"{config.camera.width_px}x{config.camera.height_px}@{config.camera.rate_hz:g}Hz"}


def format_bench_sim(r: dict) -> str:
    lines = [f"closed loop in the simulator, scenario {r['scenario']} seed {r['seed']}, "
             f"{r['sim_seconds']:g} s simulated, one core ({r['core']}):"]
    for key, what in (("full", f"LiDAR {r['lidar_points_per_frame']} pts/frame + RGB-D {r['camera']}, LiDAR and "
                               "camera perception: the default mission"),
                      ("lidar", "LiDAR perception on the MID-360 frames, no rendering"),
                      ("fast", "privileged perception, no LiDAR, no rendering")):
        m = r[key]
        lines.append(f"  rtf_{key + ':':6s} {m['rtf']:6.2f}x real time  ({what}; per tick: sim+sensors "
                     f"{m['sim_ms_per_tick']:.2f} ms, controller {m['controller_ms_per_tick']:.2f} ms; "
                     f"frames lidar {m['frames']['lidar']}, rgbd {m['frames']['rgbd']})")
    lines.append("  targets: rtf_full >= 2, rtf_fast >= 15")
    return "\n".join(lines)
