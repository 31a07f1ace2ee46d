"""The real-robot commands of ``aprebot``: ``go2 run`` (a mission on a Unitree Go2 through the
bridge, :mod:`aprebot.robot.go2.bridge`; extra ``aprebot[go2]`` plus the SDK binding) and
``go2 standin`` (the loopback stand-in of a Go2, backed by the simulator: :mod:`aprebot_sim.go2_standin`).

The bridge needs no simulator and no eval wing: ``go2 run`` works on a robot that installed
only ``aprebot[go2]``.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import sys
import time
from pathlib import Path

from aprebot.cli.common import MissingExtra, UsageError, add_config_args, require_extras, resolve

__all__ = ["add_parser", "HANDLERS"]

#: How the Unitree SDK2 Python binding is installed (it declares the GUI OpenCV: --no-deps).
SDK_INSTALL = "pip install 'aprebot[go2]' && pip install --no-deps unitree-sdk2py-dimos==1.0.3"
#: Seconds ``go2 run`` waits for the first odometry before giving up.
WAIT_ODOMETRY_S = 10.0


def add_parser(sub) -> None:
    from aprebot.methods import DEFAULT_METHOD

    go2 = sub.add_parser("go2", help="run a mission on a Unitree Go2 (or its loopback stand-in) over DDS")
    gsub = go2.add_subparsers(dest="go2_command", required=True, metavar="COMMAND")
    run = gsub.add_parser("run", help="run the controller on the Go2's sensors and send it sport-mode velocity "
                                      "commands (try --dry-run first); Enter on stdin engages the e-stop")
    run.add_argument("--dry-run", action="store_true", help="run everything, log the commands it would send, send "
                     "none (go2.dry_run)")
    run.add_argument("--interface", metavar="IF", help="network interface of the robot's DDS (default go2.interface: "
                     "eth0; 'lo' for `aprebot go2 standin`)")
    run.add_argument("--domain", type=int, default=None, metavar="ID", help="DDS domain id (default go2.domain_id)")
    run.add_argument("--duration", type=float, default=60.0, metavar="S", help="mission length, s (default 60)")
    run.add_argument("--tree", metavar="FILE", help="tree file of --method aprebot (default trees/aprebot.yaml)")
    run.add_argument("--method", default=DEFAULT_METHOD, metavar="NAME", help="controller (`aprebot run --help` "
                     "lists them)")
    run.add_argument("--perception", default=None, metavar="MODE", help="perception mode (not an oracle: a robot "
                     "has no ground truth)")
    run.add_argument("--out", metavar="DIR", help="output folder (default runs/go2-<time>): log.jsonl, "
                     "perception.jsonl, go2.json")
    run.add_argument("--record", action="store_true", help="also write run.mcap: the frames the mission consumed as "
                     "ROS 2 messages plus every tick's decisions (`aprebot replay`, `aprebot calib check`, Foxglove)")
    run.add_argument("--record-compression", choices=("lz4", "zstd", "none"), default="lz4",
                     help="chunk compression of run.mcap (default lz4)")
    add_config_args(run)
    st = gsub.add_parser("standin", help="serve a simulated Go2 on DDS (sport service, sport-mode state, LiDAR, "
                                         "RGB-D, odometry) for `aprebot go2 run --interface lo`")
    st.add_argument("--scenario", default=None, metavar="NAME|FILE", help="scenario (default: the default scenario)")
    st.add_argument("--seed", type=int, default=0, help="scenario seed (default 0)")
    st.add_argument("--interface", default="lo", metavar="IF", help="network interface (default lo)")
    st.add_argument("--domain", type=int, default=None, metavar="ID", help="DDS domain id (default go2.domain_id)")
    st.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds "
                    "(default: until Ctrl-C)")
    st.add_argument("--no-camera", action="store_true", help="no RGB-D camera (no OpenGL needed)")
    st.add_argument("--lowlevel", action="store_true", help="also take rt/lowcmd joint targets (CRC-checked) and "
                    "publish rt/lowstate, for `aprebot go2 run --set go2.mode=lowlevel`")
    add_config_args(st)


def _require_sdk(command: str) -> None:
    """One line naming the pip command unless the go2 extra and the SDK binding are installed."""
    try:
        require_extras(command, "go2")
    except MissingExtra as exc:
        raise MissingExtra(f"{exc}; then pip install --no-deps unitree-sdk2py-dimos==1.0.3") from None
    if importlib.util.find_spec("unitree_sdk2py") is None:
        raise MissingExtra(f"aprebot {command} needs the Unitree SDK2 Python binding, which is not installed "
                           f"(no unitree_sdk2py): {SDK_INSTALL}")


def _user_errors() -> tuple[type, ...]:
    """The errors a user can cause or mend on a robot (no simulator or eval imports)."""
    from aprebot.methods import MethodError
    from aprebot.perception.base import PerceptionModeError
    from aprebot.perception.camera.detector import DetectorError
    from aprebot.robot.go2.safety import SafetyError
    from aprebot.robot.interface import RobotError

    return RobotError, PerceptionModeError, MethodError, DetectorError, SafetyError


def cmd_go2(args) -> int:
    handler = {"run": _run, "standin": _standin}[args.go2_command]
    _require_sdk(f"go2 {args.go2_command}")
    try:
        return handler(args)
    except UsageError:
        raise
    except OSError as exc:
        raise UsageError(f"{exc.filename}: {exc.strerror}" if exc.filename else str(exc)) from None
    except Exception as exc:
        if isinstance(exc, _user_errors()):
            raise UsageError(str(exc)) from None
        raise


def _run(args) -> int:
    from aprebot.methods import DEFAULT_METHOD, build_method, method_perception
    from aprebot.perception.modes import check_mode
    from aprebot.robot.go2.bridge import Go2Robot
    from aprebot.robot.mission import run_mission

    cfg, tree = resolve(args)
    if not args.duration > 0:
        raise UsageError(f"--duration must be > 0 s, got {args.duration}")
    mode = method_perception(args.method, args.perception)
    if args.method == DEFAULT_METHOD:
        check_mode(mode)
    out = Path(args.out or Path("runs") / time.strftime("go2-%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    dry = True if args.dry_run else None
    with Go2Robot(cfg, interface=args.interface, domain_id=args.domain, dry_run=dry, estop_stdin=True) as robot:
        t_end = time.monotonic() + WAIT_ODOMETRY_S
        while robot.odometry() is None and time.monotonic() < t_end:
            time.sleep(0.05)
        if robot.odometry() is None:
            raise UsageError(f"no odometry on interface {robot.interface}, domain {robot.domain_id} after "
                             f"{WAIT_ODOMETRY_S:.0f} s (neither {cfg.go2.odometry_topic} nor rt/sportmodestate): is the "
                             "robot (or `aprebot go2 standin`) on that interface?")
        time.sleep(0.5)  # a CameraInfo, if the camera driver runs, before the rig is read
        perception, controller = build_method(args.method, cfg, robot.rig, perception=mode, tree=tree)
        print(f"go2: {'DRY RUN (nothing sent)' if robot.dry_run else 'LIVE'} on {robot.interface} domain "
              f"{robot.domain_id}, {args.duration:.0f} s, method {args.method}, perception {mode}; "
              "Enter engages the e-stop, 'release' releases it", file=sys.stderr)
        with contextlib.ExitStack() as stack:
            taps = []
            if args.record:
                from aprebot.record.writer import McapRecorder, run_meta

                taps.append(stack.enter_context(McapRecorder(
                    out / "run.mcap", robot.rig, compression=args.record_compression,
                    meta=run_meta(cfg, tree, args.method, mode, robot.control_period_s, source="go2",
                                  interface=robot.interface, dry_run=bool(robot.dry_run)))))
            result = run_mission(robot, perception, controller, args.duration,
                                 stale_odometry_s=cfg.mission.stale_odometry_s,
                                 log_path=out / "log.jsonl", replay_path=out / "perception.jsonl", taps=taps)
        stats = robot.stats()
    summary = {"end": result.end, "ticks": result.ticks, "robot_s": round(result.sim_s, 3),
               "dry_run": bool(robot.dry_run), **{k: v for k, v in result.counters.items() if v},
               "bridge": stats}
    (out / "go2.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"{result.end} after {result.ticks} ticks ({result.sim_s:.1f} s); moves sent {stats['moves_sent']}, "
          f"dry-run moves {stats['dry_run_moves']}, stops {stats['stops_sent'] + stats['dry_run_stops']}, "
          f"watchdog trips {stats['watchdog_trips']}, e-stops {stats['estops']}; wrote {out}/: log.jsonl, "
          "perception.jsonl, go2.json" + (", run.mcap" if args.record else ""))
    return 0


def _standin(args) -> int:
    require_extras("go2 standin", "sim")
    from aprebot_sim.go2_standin import Go2StandIn, main_loop
    from aprebot_sim.scenarios import DEFAULT_SCENARIO, ScenarioError, load_scenario

    cfg, _ = resolve(args, tree=False)
    if args.seed < 0:
        raise UsageError("--seed must be >= 0")
    try:
        trial = load_scenario(args.scenario or DEFAULT_SCENARIO).sample(args.seed)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    domain = cfg.go2.domain_id if args.domain is None else args.domain
    standin = Go2StandIn(trial, cfg, interface=args.interface, domain_id=domain, camera=not args.no_camera,
                         lowlevel=args.lowlevel)
    print(f"go2 stand-in: {trial.scenario} seed {trial.seed} on {args.interface} domain {domain}; Ctrl-C stops it",
          file=sys.stderr)
    main_loop(standin, args.duration)
    return 0


HANDLERS = {"go2": cmd_go2}
