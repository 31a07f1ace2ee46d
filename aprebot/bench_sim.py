"""``aprebot bench sim``: real-time factor of the closed loop in the simulator, on one core.

Two measurements on the same scenario and seed, each ``seconds`` of simulated time after
start-up (model build, stand-up and renderer creation are not timed):

- ``rtf_full``: MID-360 ray casting and RGB-D rendering on, every frame delivered to the loop;
- ``rtf_fast``: privileged perception, no LiDAR and no rendering — the evaluation fast path.

Each also reports the per-tick wall time split (physics + policy, sensors, controller).
"""

from __future__ import annotations

import gc
import time

from aprebot.bench import pin_one_core
from aprebot.controller import Controller
from aprebot.perception.base import build_perception
from aprebot.sensors import VelocityCommand

__all__ = ["bench_sim", "format_bench_sim"]


def _measure(trial, config, tree: str, seconds: float, sensors: bool) -> dict:
    from sim.backend import SimRobot

    controller = Controller(tree, config)
    with SimRobot(trial, config) as robot:
        perception = build_perception("privileged", config, robot.rig, oracle=robot.oracle_tracks)
        robot.enable_sensors(lidar=sensors, camera=sensors)
        n = int(round(seconds / robot.control_period_s))
        t_ctrl = t_robot = 0.0
        frames = {"lidar": 0, "rgbd": 0}
        gc.collect()
        gc.freeze()
        start = time.perf_counter()
        for _ in range(n):
            a = time.perf_counter()
            odom = robot.odometry()
            lidar, rgbd = robot.lidar(), robot.rgbd()
            frames["lidar"] += lidar is not None
            frames["rgbd"] += rgbd is not None
            d = controller.step(perception.update(robot.now_s(), odom, lidar, rgbd))
            robot.send(VelocityCommand(float(d.v_cmd[0]), float(d.v_cmd[1]), float(d.yaw_rate)))
            b = time.perf_counter()
            robot.wait_tick()
            t_ctrl += b - a
            t_robot += time.perf_counter() - b
        wall = time.perf_counter() - start
        gc.unfreeze()
    return {"rtf": round(seconds / wall, 2), "wall_s": round(wall, 3),
            "controller_ms_per_tick": round(1e3 * t_ctrl / n, 3),
            "sim_ms_per_tick": round(1e3 * t_robot / n, 3), "frames": frames}


def bench_sim(config, tree: str, scenario: str | None = None, seconds: float = 4.0, seed: int = 0) -> dict:
    from aprebot.app import load_trial

    core = pin_one_core()
    trial = load_trial(scenario, None, seed)
    full = _measure(trial, config, tree, seconds, sensors=True)
    fast = _measure(trial, config, tree, seconds, sensors=False)
    return {"rtf_full": full["rtf"], "rtf_fast": fast["rtf"], "full": full, "fast": fast,
            "scenario": trial.scenario, "seed": seed, "sim_seconds": seconds, "core": core,
            "lidar_points_per_frame": config.lidar.points_per_frame,
            "camera": f"{config.camera.width_px}x{config.camera.height_px}@{config.camera.rate_hz:g}Hz"}


def format_bench_sim(r: dict) -> str:
    lines = [f"closed loop in the simulator, scenario {r['scenario']} seed {r['seed']}, "
             f"{r['sim_seconds']:g} s simulated, one core ({r['core']}):"]
    for key, what in (("full", f"LiDAR {r['lidar_points_per_frame']} pts/frame + RGB-D {r['camera']}"),
                      ("fast", "privileged perception, no LiDAR, no rendering")):
        m = r[key]
        lines.append(f"  rtf_{key}: {m['rtf']:6.2f}x real time  ({what}; per tick: sim+sensors "
                     f"{m['sim_ms_per_tick']:.2f} ms, controller {m['controller_ms_per_tick']:.2f} ms; "
                     f"frames lidar {m['frames']['lidar']}, rgbd {m['frames']['rgbd']})")
    lines.append("  targets: rtf_full >= 2, rtf_fast >= 15")
    return "\n".join(lines)
