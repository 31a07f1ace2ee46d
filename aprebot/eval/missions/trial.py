"""One closed-loop trial in the simulator: a scenario's trial → SimRobot + controller +
perception → the mission loop → metrics and output files (``aprebot run``, ``eval``, ``bench sim``).

The simulator (``aprebot_sim``) is loaded lazily by :func:`_sim`, with a clear error when MuJoCo
or OpenGL is missing; the runtime itself never imports it.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from aprebot.eval.missions.metrics import TrialRecord, compute_metrics
from aprebot.methods import DEFAULT_METHOD, DEFAULT_PERCEPTION, build_method, method_perception
from aprebot.robot.mission import MissionResult, run_mission
from aprebot.robot.interface import RobotError, opengl_error
from aprebot.perception.modes import check_mode

__all__ = ["TrialOptions", "run_trial", "load_trial", "cached_suite", "DEFAULT_PERCEPTION", "trial_record",
           "progress_line", "parse_faults", "parse_dynamics", "feasibility_set"]

@dataclass(frozen=True)
class TrialOptions:
    """How to run one trial: tree file, perception mode, outputs (``out_dir`` None: none);
    ``method`` the controller (:mod:`aprebot.methods`; a baseline fixes its own perception, and
    ``perception`` None means the method's default); ``faults`` a fault spec
    (:class:`aprebot_sim.sensors.faults.FaultSpec` or its text) injected in the simulator's sensor path;
    ``dynamics`` a dynamics perturbation (:class:`aprebot_sim.world.dynamics.DynamicsSpec` or its
    text) of the simulated robot, over the config's ``sim_dynamics``.

    ``perception_tap(source, robot)``, when given, returns the perception source the mission runs
    in place of ``source`` (built for the mode, sensors enabled from it): ``aprebot
    eval-perception`` wraps it to record its tracks beside the simulator's ground truth, which
    only the recorder reads; the wrapper hands the controller what ``source`` returned.

    ``taps(robot, rig, config)``, when given, returns the mission taps
    (:class:`aprebot.robot.mission.MissionTap`: a recorder, a live view) opened as context
    managers around the mission, so each is closed (its file finished) however the run ends.

    ``feasibility``, when given, holds the dodgeability oracle's delays (s): the trial's metrics
    then carry a ``feasibility`` entry (:mod:`aprebot_sim.oracle.feasibility`, with the reference set
    ``config.feasibility.primitives``), its rollouts run after the metrics' record is taken, so
    the trial itself is the same with or without it."""

    tree: str
    perception: str | None = DEFAULT_PERCEPTION
    method: str = DEFAULT_METHOD
    faults: object = None
    dynamics: object = None
    out_dir: str | None = None
    video: bool = False
    plot: bool = True
    log_ticks: bool = True
    perception_tap: Callable | None = None
    taps: Callable | None = None
    feasibility: tuple[float, ...] | None = None


def _sim():
    """The simulator modules (imported on first use). MuJoCo loads its OpenGL backend on import,
    so a bad ``MUJOCO_GL`` or missing GL libraries fail here, as a :class:`RobotError`."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco  # noqa: F401
    except ImportError as exc:
        raise RobotError(f"MuJoCo is not installed ({exc}): pip install 'aprebot[sim]' (or `make install`)") from None
    except (RuntimeError, AttributeError, OSError) as exc:
        raise opengl_error(os.environ.get("MUJOCO_GL", ""), f"{type(exc).__name__}: {exc}") from None
    import aprebot_sim.backend
    import aprebot_sim.scenarios.catalog

    return aprebot_sim.backend, aprebot_sim.scenarios.catalog


def scenario_catalog():
    """The scenario module (pure data: listing scenarios needs neither MuJoCo nor OpenGL)."""
    import aprebot_sim.scenarios.catalog

    return aprebot_sim.scenarios.catalog


def scenario_error_type() -> type:
    """The simulator's scenario-file error class (for the CLI's exit-2 handling)."""
    return scenario_catalog().ScenarioError


def locomotion_bench():
    """``(measure_tracking, format_report)`` of the walking-policy benchmark."""
    _sim()
    from aprebot_sim.tools.locomotion_bench import format_report, measure_tracking

    return measure_tracking, format_report


def load_trial(scenario: str | None, suite: str | None, seed: int, index: int = 0):
    """The sampled :class:`aprebot_sim.scenarios.catalog.Trial` for a scenario name/file, or a suite's trial
    (the suite parsed once per process while its folder's files stay the same: :func:`cached_suite`)."""
    _, scenarios = _sim()
    if suite:
        return cached_suite(suite).trial(index, seed)
    return scenarios.load_scenario(scenario or scenarios.DEFAULT_SCENARIO).sample(seed)


#: The suites this process has parsed (a campaign worker samples every trial from one), keyed by
#: the suite's name and :func:`_folder_stamp` of the scenario folder: a file edited, added or
#: removed there parses the suite again. A suite is immutable and its ``trial(i, seed)`` pure.
_SUITES: dict[tuple, object] = {}


def cached_suite(name: str):
    """The :class:`aprebot_sim.scenarios.catalog.Suite` ``name``, parsed on first use in this
    process or when a file of the scenario folder changed; the errors of
    :func:`aprebot_sim.scenarios.catalog.load_suite` otherwise."""
    scenarios = scenario_catalog()
    folder = scenarios.scenario_dir()
    key = (name, str(folder), _folder_stamp(folder))
    suite = _SUITES.get(key)
    if suite is None:
        suite = scenarios.load_suite(name)  # an unknown suite or a broken file raises: nothing kept
        _SUITES.clear()  # a worker runs one campaign's suite: keep the latest only
        _SUITES[key] = suite
    return suite


def _folder_stamp(folder: Path) -> tuple:
    """(name, size in bytes, modification time in ns) of each YAML file in ``folder``, sorted;
    () when the folder cannot be listed (loading then reports it)."""
    try:
        files = sorted(Path(folder).glob("*.yaml"))
        return tuple((f.name, st.st_size, st.st_mtime_ns) for f in files for st in (f.stat(),))
    except OSError:
        return ()


def trial_record(trial, robot, result: MissionResult, radius_m: float) -> TrialRecord:
    """The metrics input of a finished mission (ground truth from the simulator's samples);
    ``radius_m`` is the robot's safety radius R_robot, m."""
    import numpy as np

    samples = result.log.truth
    n = len(samples)
    # A sample holds the contacts and work since the previous one, and whether the robot is down
    # now; the record wants, at tick k, what happened over [t_k, t_k+1) after tick k's command:
    # the next sample's (the last tick's is in the sample taken after the loop).
    if result.log.final_truth is None:
        raise ValueError("trial_record needs a mission run with its truth source (run_mission(truth=...))")
    after = samples[1:] + [result.log.final_truth]
    return TrialRecord(
        t_s=np.array(result.log.t_s),
        robot_p=np.array([s.robot_p for s in samples]).reshape(-1, 3),
        robot_v=np.array([s.robot_v for s in samples]).reshape(-1, 3),
        robot_yaw=np.array([s.robot_yaw for s in samples]),
        obstacle_closest=np.array([s.obstacle_closest for s in samples]).reshape(n, -1, 3),
        obstacle_v=np.array([s.obstacle_v for s in samples]).reshape(n, -1, 3),
        obstacle_radius_m=np.asarray(robot.obstacle_radius_m, dtype=float),
        obstacle_dynamic=np.asarray(robot.obstacle_dynamic, dtype=bool),
        contact=np.array([s.contact for s in after], dtype=bool).reshape(n, -1),
        fallen=np.array([s.fallen for s in after], dtype=bool),
        energy_increment_j=np.array([s.energy_increment_j for s in after], dtype=float),
        behaviour=[d.behaviour for d in result.log.decisions],
        robot_radius_m=radius_m,
        primary=robot.primary_index,
        direction=trial.direction,
        scenario=trial.scenario,
        seed=trial.seed,
        body_clearance_m=None if any(s.body_clearance_m is None for s in samples)
        else np.array([s.body_clearance_m for s in samples], dtype=float).reshape(n, -1),
    )


def run_trial(trial, config, options: TrialOptions, progress=None) -> dict:
    """Run one closed-loop trial in the simulator; return its metrics (and write the outputs)."""
    backend, _ = _sim()
    mode = method_perception(options.method, options.perception)
    if options.method == DEFAULT_METHOD:
        check_mode(mode)  # before the world is built
    faults = parse_faults(options.faults)
    dynamics = parse_dynamics(options.dynamics)
    out = Path(options.out_dir) if options.out_dir else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    video_on = options.video and out is not None
    oracle = _feasibility_oracle(config) if options.feasibility is not None else None  # a bad set fails first
    with backend.SimRobot(trial, config, chase_camera=video_on, faults=faults, dynamics=dynamics) as robot:
        fork_tap = oracle.ForkTap(robot, trial, options.feasibility) if oracle is not None else None
        perception, controller = build_method(options.method, config, robot.rig, perception=mode,
                                              tree=options.tree, oracle=robot.oracle_tracks)
        robot.enable_sensors(lidar=perception.needs_lidar, camera=perception.needs_camera)
        if options.perception_tap is not None:
            perception = options.perception_tap(perception, robot)
        recorder = backend.VideoRecorder(robot, out / "video.mp4", config.mission.video_fps) if video_on \
            else contextlib.nullcontext()
        with recorder as video, contextlib.ExitStack() as stack:  # files are finished even when the run fails
            taps = [stack.enter_context(t) for t in (options.taps(robot, robot.rig, config) if options.taps else ())]
            if video:  # a tap too: it draws the tick's decision and target on the chase frames
                taps.append(video)
            if fork_tap is not None:  # snapshots at the threat's onset (+ each delay) for the oracle
                taps.append(fork_tap)
            result = run_mission(
                robot, perception, controller, trial.duration_s,
                stale_odometry_s=config.mission.stale_odometry_s, truth=robot,
                log_path=out / "log.jsonl" if out and options.log_ticks else None,
                replay_path=out / "perception.jsonl" if out and options.log_ticks else None,
                progress=progress, taps=taps,
            )
        record = trial_record(trial, robot, result, config.robot.radius_m)
        feasibility = None
        if fork_tap is not None:  # after the record: the rollouts leave the trial's own figures alone
            feasibility = oracle.evaluate(robot, fork_tap, oracle.reference_set(config.feasibility.primitives),
                                          contact_s=_first_time(record.t_s, record.contact.any(axis=1)),
                                          fallen_s=_first_time(record.t_s, record.fallen))
        dynamics_record = robot.dynamics_record()  # {} when nominal: the outputs stay as they were
    metrics = compute_metrics(record, config)
    metrics.update({"method": options.method, "perception": mode, "tree": Path(options.tree).name,
                    **({"faults": faults.to_text()} if faults else {}),
                    **dynamics_record,
                    "end": result.end, "ticks": result.ticks, "rtf": round(result.rtf, 2),
                    **{k: v for k, v in result.counters.items() if v},
                    **{k: v for k, v in perception.stats().items() if v},
                    **{k: v for k, v in robot.fault_stats().items() if v}})
    if feasibility is not None:
        for row in feasibility["delays"].values():  # how the trial's result reads at each delay
            row["outcome"] = oracle.outcome(row, feasibility.get("chosen"), bool(metrics["success"]))
        metrics["feasibility"] = feasibility
    if out is not None:
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        (out / "trial.json").write_text(json.dumps({**trial.to_json(), **dynamics_record}, indent=2) + "\n")
        if options.plot:
            from aprebot.eval.missions.plot import plot_trajectory
            from aprebot.eval.missions.view_plot import Timeline

            label = mode if options.method == DEFAULT_METHOD else options.method

            plot_trajectory(out / "trajectory.png", record,
                            title=f"{trial.scenario} seed {trial.seed} ({label})",
                            timeline=Timeline.from_log(result.log.t_s, result.log.decisions, result.log.targets))
    return metrics


def _feasibility_oracle(config):
    """The oracle module (:mod:`aprebot_sim.oracle.feasibility`), its reference set checked loadable."""
    _sim()
    import aprebot_sim.oracle.feasibility as oracle

    oracle.reference_set(config.feasibility.primitives)
    return oracle


def feasibility_set(config) -> tuple[str, str]:
    """(name, sha256) of the oracle's reference set ``config.feasibility.primitives``; a set
    that cannot be used raises :class:`aprebot_sim.oracle.primitives.PrimitiveSetError` (a ValueError)."""
    pset = _feasibility_oracle(config).reference_set(config.feasibility.primitives)
    return pset.name, pset.sha256


def _first_time(t_s, flags) -> float | None:
    """The time of the first tick whose flag is set (s), None when none is."""
    import numpy as np

    k = np.flatnonzero(flags)
    return float(t_s[k[0]]) if len(k) else None


def parse_faults(spec):
    """A :class:`aprebot_sim.sensors.faults.FaultSpec` from its text (a spec passes through), or None when
    it changes nothing (None, '', ``lidar_drop=0``); a bad spec raises
    :class:`aprebot_sim.sensors.faults.FaultSpecError`."""
    if spec is None or spec == "":
        return None
    from aprebot_sim.sensors.faults import FaultSpec

    spec = spec if isinstance(spec, FaultSpec) else FaultSpec.parse(str(spec))
    return spec or None


def parse_dynamics(spec):
    """A :class:`aprebot_sim.world.dynamics.DynamicsSpec` from its text (a spec passes through),
    or None when it changes nothing (None, '', ``payload_kg=0``); a bad spec raises
    :class:`aprebot_sim.world.dynamics.DynamicsSpecError` (one line naming the key or value)."""
    if spec is None or spec == "":
        return None
    from aprebot_sim.world.dynamics import DynamicsSpec

    spec = spec if isinstance(spec, DynamicsSpec) else DynamicsSpec.parse(str(spec))
    return spec or None


def progress_line(stream=None):
    """A progress callback on stderr: one line rewritten in place on a terminal, else a line at
    every quarter of the trial (logs stay short)."""
    stream = stream or sys.stderr
    tty = stream.isatty()

    def show(k: int, n: int, decision) -> None:
        last = k == n - 1
        if tty and k % 10 and not last:
            return
        if not tty and not last and (k + 1) % max(1, n // 4):
            return
        tgt = "-" if decision.target_id is None else decision.target_id
        text = (f"  t={decision.t:5.2f}s {100 * (k + 1) // n:3d}%  {decision.behaviour:8s} "
                f"target {tgt}  T={decision.threat:5.2f}  beta={decision.beta:4.2f}")
        stream.write(f"\r{text}   " if tty else text + "\n")
        if tty and last:
            stream.write("\n")
        stream.flush()

    return show


def render_detector_data(folder, images: int, *, config, seed: int, split: int, workers: int = 1,
                         progress=None) -> dict:
    """Render (or reuse) ``images`` labelled detector images of ``split`` (0 training, 1 held
    out) into ``folder``, seen through the config's camera on the simulated Go2
    (:func:`aprebot_sim.tools.detector_data.render_dataset`); what was done."""
    _sim()
    from aprebot.core.frames import rig_from_config
    from aprebot_sim.tools.detector_data import render_dataset

    return render_dataset(folder, images, rig=rig_from_config(config), seed=seed, split=split, workers=workers,
                          progress=progress)
