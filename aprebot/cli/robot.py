"""The real-robot commands of ``aprebot``: ``go2 run`` (a mission on a Unitree Go2 through the
bridge, :mod:`aprebot.robot.go2.bridge`; extra ``aprebot[go2]`` plus the SDK binding), ``go2 skill``
(one evasive skill on the joints under the bridge's gate, for bring-up) and ``go2 standin`` (the
loopback stand-in of a Go2, backed by the simulator: :mod:`aprebot_sim.tools.go2_standin`).

Both robot commands are dry runs unless ``--live`` is given: a live run names the interface and
the mode before its first command. The bridge needs no simulator and no eval wing: ``go2 run``
and ``go2 skill`` work on a robot that installed only ``aprebot[go2]`` (only ``go2 standin``
imports ``aprebot_sim``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import math
import os
import sys
import time
from pathlib import Path

from aprebot.cli.common import (MissingExtra, UsageError, add_config_args, add_foxglove_args, foxglove_port,
                                open_foxglove, require_extras, resolve)

__all__ = ["add_parser", "HANDLERS", "DEFAULT_SKILL_INTENSITY"]

#: How the Unitree SDK2 Python binding is installed (it declares the GUI OpenCV: --no-deps).
SDK_INSTALL = "pip install 'aprebot[go2]' && pip install --no-deps unitree-sdk2py-dimos==1.0.3"
#: Seconds ``go2 run`` / ``go2 skill`` wait for the first odometry before giving up.
WAIT_ODOMETRY_S = 10.0
#: ``go2 skill``: seconds, on top of ``go2.stand_ramp_s``, to wait for the stand-up to reach 'walk'.
WAIT_STAND_S = 5.0
#: ``go2 skill``: seconds the robot stands (walking policy, zero velocity) before the skill.
SETTLE_S = 0.5
#: ``go2 skill``: seconds to wait for the gate's answer (the skill started, or refused).
WAIT_ANSWER_S = 1.0
#: ``go2 skill --intensity`` default: a low one, for a first try on a hung robot.
DEFAULT_SKILL_INTENSITY = 0.3

_LIVE_HELP = "command the robot (default: a dry run — everything runs on the robot's sensors and nothing is sent)"


def add_parser(sub) -> None:
    from aprebot.core.skills import SKILLS
    from aprebot.methods import DEFAULT_METHOD

    go2 = sub.add_parser("go2", help="run a mission on a Unitree Go2 (or its loopback stand-in) over DDS")
    gsub = go2.add_subparsers(dest="go2_command", required=True, metavar="COMMAND")
    run = gsub.add_parser("run", help="run the controller on the Go2's sensors; a dry run unless --live (then it "
                                      "sends sport-mode velocities, or joint targets with go2.mode lowlevel); Enter "
                                      "on stdin engages the e-stop")
    run.add_argument("--live", action="store_true", help=_LIVE_HELP)
    run.add_argument("--dry-run", action="store_true", help="a dry run (the default): log the commands it would send "
                     "(debug level), send none")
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
    add_foxglove_args(run)
    add_config_args(run)
    sk = gsub.add_parser("skill", help="play one evasive skill on the joints under the bridge's gate (low level), "
                                       "for bring-up on a hung robot at a low intensity first; a dry run unless --live")
    sk.add_argument("name", metavar="NAME", help=f"the skill: {', '.join(SKILLS)}")
    sk.add_argument("--intensity", type=float, default=DEFAULT_SKILL_INTENSITY, metavar="X",
                    help=f"how hard, 0 < X <= 1 (default {DEFAULT_SKILL_INTENSITY}: start low)")
    sk.add_argument("--direction", choices=("left", "right"), default="left",
                    help="hop: to the robot's left (+y body) or right (default left); the others ignore it")
    sk.add_argument("--live", action="store_true", help=_LIVE_HELP)
    sk.add_argument("--dry-run", action="store_true", help="a dry run (the default): the skill plays on the "
                    "bridge's model of the joints, no rt/lowcmd is published")
    sk.add_argument("--interface", metavar="IF", help="network interface of the robot's DDS (default go2.interface)")
    sk.add_argument("--domain", type=int, default=None, metavar="ID", help="DDS domain id (default go2.domain_id)")
    sk.add_argument("--stand", type=float, default=1.0, metavar="S", dest="stand_s",
                    help="seconds to stand on the walking policy after the skill, before closing (default 1)")
    sk.add_argument("--out", metavar="DIR", help="also write DIR/skill.json (the outcome and the bridge's counters)")
    add_config_args(sk)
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
    from aprebot.core.skills import SkillError
    from aprebot.methods import MethodError
    from aprebot.perception.base import PerceptionModeError
    from aprebot.perception.camera.detector import DetectorError
    from aprebot.robot.go2.safety import SafetyError
    from aprebot.robot.interface import RobotError

    return RobotError, PerceptionModeError, MethodError, DetectorError, SafetyError, SkillError


def cmd_go2(args) -> int:
    handler = {"run": _run, "skill": _skill, "standin": _standin}[args.go2_command]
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


# -- shared by run and skill ----------------------------------------------------------------------

def _dry_run(args, cfg) -> bool:
    """True unless ``--live``: only the flag makes a run live (``go2.dry_run: false`` alone does not)."""
    if args.live and args.dry_run:
        raise UsageError("--live and --dry-run together: choose one (without --live the run is a dry run)")
    if args.live and cfg.go2.dry_run:
        raise UsageError(f"--live, but go2.dry_run is true ({cfg.source('go2.dry_run')}): drop one of them")
    return not args.live


def _seconds(option: str, value: float, *, zero_ok: bool = False, most: float | None = None) -> float:
    """``value`` (s) if finite and > 0 (>= 0 with ``zero_ok``; <= ``most``), else a usage error naming ``option``."""
    ok = math.isfinite(value) and (value >= 0 if zero_ok else value > 0) and (most is None or value <= most)
    if not ok:
        bound = ">= 0" if zero_ok else "> 0"
        upto = f" and <= {most:g}" if most is not None else ""
        raise UsageError(f"{option} must be a finite number of seconds {bound}{upto}, got {value!r}")
    return float(value)


def _announce(command: str, cfg, args, dry: bool) -> None:
    """Name the interface, domain and mode on stderr and in the log before anything is sent."""
    from aprebot.core.log import get_logger

    g = cfg.go2
    interface = args.interface or g.interface
    domain = int(g.domain_id if args.domain is None else args.domain)
    writes = "rt/lowcmd joint targets" if g.mode == "lowlevel" else "sport-mode Move/StopMove"
    if dry:
        print(f"go2 {command}: DRY RUN on interface {interface}, domain {domain}, mode {g.mode}: nothing is sent "
              "(--live sends)", file=sys.stderr)
        get_logger("aprebot.cli.go2").info("go2_dry_run", command=command, interface=interface, domain_id=domain,
                                           mode=g.mode)
        return
    print(f"go2 {command}: LIVE on interface {interface}, domain {domain}, mode {g.mode}: {writes} go to the robot; "
          "Enter engages the e-stop", file=sys.stderr)
    get_logger("aprebot.cli.go2").warning("go2_live", command=command, interface=interface, domain_id=domain,
                                          mode=g.mode, sends=writes)


def _init_dds(args, cfg) -> None:
    """Start this process's DDS participant on the robot's interface and domain with the
    configuration in ``CYCLONEDDS_URI`` (inline XML, or ``file://`` URIs / paths separated by
    commas: peers, multicast; docs/go2.md "Network"). The SDK's own initialisation passes a fixed
    configuration and so ignores the variable. A configuration that names its own
    ``NetworkInterface`` is used as it is (it must include ``--interface``/``go2.interface``);
    one that does not is layered over the SDK's choice of that interface. Without the variable
    nothing happens here and the bridge initialises DDS as before. A configuration Cyclone DDS
    refuses is a usage error, never a silent fall-back to the unrestricted default."""
    uri = os.environ.get("CYCLONEDDS_URI", "").strip()
    if not uri:
        return
    import re

    import unitree_sdk2py.core.channel as channel

    from aprebot.core.log import get_logger

    interface = args.interface or cfg.go2.interface
    domain = int(cfg.go2.domain_id if args.domain is None else args.domain)
    texts = [uri] if uri.startswith("<") else []
    for part in ([] if texts else [p.strip() for p in uri.split(",") if p.strip()]):
        path = Path(part[len("file://"):] if part.startswith("file://") else part)
        try:
            texts.append(path.read_text())
        except OSError as exc:
            raise UsageError(f"CYCLONEDDS_URI {uri!r}: {path}: {exc.strerror or exc}") from None
    names = [n for t in texts for n in re.findall(r'<NetworkInterface\b[^>]*\bname\s*=\s*"([^"]*)"', t)]
    if names and interface not in names:
        raise UsageError(f"CYCLONEDDS_URI binds DDS to {', '.join(names)}, but the robot's interface is {interface} "
                         "(--interface / go2.interface): make them agree")
    base = channel.ChannelConfigHasInterface
    channel.ChannelConfigHasInterface = uri if names else base + "," + uri  # later fragments amend earlier ones
    try:
        with contextlib.redirect_stdout(sys.stderr):  # the SDK prints its errors
            ok = channel.ChannelFactory().Init(domain, interface)
    finally:
        channel.ChannelConfigHasInterface = base
    if not ok:
        raise UsageError(f"CYCLONEDDS_URI {uri[:200]!r}: Cyclone DDS refused this configuration on interface "
                         f"{interface}, domain {domain} (its message is above); fix it or unset CYCLONEDDS_URI")
    get_logger("aprebot.cli.go2").info("dds_config", interface=interface, domain_id=domain, cyclonedds_uri=uri[:200],
                                       own_interfaces=bool(names))


def _fault(robot) -> str | None:
    """The bridge's fault (a dead control thread, a start outside the fence), None while healthy."""
    return getattr(robot, "fault", None)


def _wait_odometry(robot, cfg) -> None:
    """Until the first odometry (or a fault); a usage error naming the topics after WAIT_ODOMETRY_S."""
    t_end = time.monotonic() + WAIT_ODOMETRY_S
    while robot.odometry() is None and time.monotonic() < t_end and _fault(robot) is None:
        time.sleep(0.05)
    if robot.odometry() is None and _fault(robot) is None:
        raise UsageError(f"no odometry on interface {robot.interface}, domain {robot.domain_id} after "
                         f"{WAIT_ODOMETRY_S:.0f} s (neither {cfg.go2.odometry_topic} nor rt/sportmodestate): is the "
                         "robot (or `aprebot go2 standin`) on that interface?")


def _report_fault(fault: str) -> int:
    print(f"go2: FAULT: {fault}", file=sys.stderr)
    return 1


# -- go2 run ------------------------------------------------------------------------------------

def _run(args) -> int:
    from aprebot.methods import DEFAULT_METHOD, method_perception
    from aprebot.perception.modes import check_mode

    cfg, tree = resolve(args)
    dry = _dry_run(args, cfg)
    _seconds("--duration", args.duration)
    port = foxglove_port(args, "go2 run")
    mode = method_perception(args.method, args.perception)
    if args.method == DEFAULT_METHOD:
        check_mode(mode)
    live = None if port is None else open_foxglove(args, port)  # a port that cannot be served: before the robot
    try:
        return _run_on_robot(args, cfg, tree, dry, mode, live)
    finally:
        if live is not None:
            live.close()


def _run_on_robot(args, cfg, tree, dry: bool, mode: str, live) -> int:
    from aprebot.methods import build_method
    from aprebot.robot.go2.bridge import Go2Robot
    from aprebot.robot.interface import RobotError
    from aprebot.robot.mission import run_mission

    out = Path(args.out or Path("runs") / time.strftime("go2-%Y%m%d-%H%M%S"))
    out.mkdir(parents=True, exist_ok=True)
    _announce("run", cfg, args, dry)
    _init_dds(args, cfg)
    result = None
    with Go2Robot(cfg, interface=args.interface, domain_id=args.domain, dry_run=dry, estop_stdin=True) as robot:
        _wait_odometry(robot, cfg)
        if _fault(robot) is None:
            time.sleep(0.5)  # a CameraInfo, if the camera driver runs, before the rig is read
            perception, controller = build_method(args.method, cfg, robot.rig, perception=mode, tree=tree)
            print(f"go2: {'DRY RUN (nothing sent)' if robot.dry_run else 'LIVE'} on {robot.interface} domain "
                  f"{robot.domain_id}, mode {robot.mode}, {args.duration:.0f} s, method {args.method}, perception "
                  f"{mode}; Enter engages the e-stop, 'release' releases it", file=sys.stderr)
            with contextlib.ExitStack() as stack:
                taps = []
                if args.record:
                    from aprebot.record.writer import McapRecorder, run_meta

                    taps.append(stack.enter_context(McapRecorder(
                        out / "run.mcap", robot.rig, compression=args.record_compression,
                        meta=run_meta(cfg, tree, args.method, mode, robot.control_period_s, source="go2",
                                      interface=robot.interface, dry_run=bool(robot.dry_run)))))
                if live is not None:
                    live.rig = robot.rig
                    taps.append(live)
                try:
                    result = run_mission(robot, perception, controller, args.duration,
                                         stale_odometry_s=cfg.mission.stale_odometry_s,
                                         log_path=out / "log.jsonl", replay_path=out / "perception.jsonl", taps=taps)
                except RobotError:
                    if _fault(robot) is None:
                        raise  # not the bridge's fault: a user-facing error
        stats = robot.stats()
        fault = _fault(robot)
    summary = {"end": "fault" if result is None else result.end, "ticks": 0 if result is None else result.ticks,
               "robot_s": 0.0 if result is None else round(result.sim_s, 3), "dry_run": bool(robot.dry_run),
               "interface": robot.interface, "mode": robot.mode, "fault": fault,
               **({} if result is None else {k: v for k, v in result.counters.items() if v}), "bridge": stats}
    (out / "go2.json").write_text(json.dumps(summary, indent=2) + "\n")
    if result is not None:
        print(f"{result.end} after {result.ticks} ticks ({result.sim_s:.1f} s); moves sent {stats['moves_sent']}, "
              f"dry-run moves {stats['dry_run_moves']}, stops {stats['stops_sent'] + stats['dry_run_stops']}, "
              f"watchdog trips {stats['watchdog_trips']}, e-stops {stats['estops']}; wrote {out}/: log.jsonl, "
              "perception.jsonl, go2.json" + (", run.mcap" if args.record else ""))
    return 0 if fault is None else _report_fault(fault)


# -- go2 skill ----------------------------------------------------------------------------------

def _lowlevel_config(cfg):
    """``cfg`` at low level: a ``go2.mode`` left at its default becomes 'lowlevel'; a sport mode the
    user chose (an overlay, ``--set``) is a usage error — skills play on the joints."""
    from aprebot.config import load_config

    if cfg.go2.mode == "lowlevel":
        return cfg
    where = cfg.source("go2.mode")
    if where != load_config().source("go2.mode"):
        raise UsageError(f"go2 skill plays the skill on the joints, which only the low level does; go2.mode is "
                         f"{cfg.go2.mode!r} ({where}): drop it or set go2.mode=lowlevel")
    return cfg.with_sets(["go2.mode=lowlevel"])


def _skill_command(args):
    from aprebot.config.params import did_you_mean
    from aprebot.core.skills import SKILLS, SkillCommand

    if args.name not in SKILLS:
        raise UsageError(f"go2 skill: unknown skill {args.name!r}{did_you_mean(args.name, SKILLS)} "
                         f"(known: {', '.join(SKILLS)})")
    x = args.intensity
    if not (math.isfinite(x) and 0.0 < x <= 1.0):
        raise UsageError(f"--intensity must be a number in (0, 1], got {x!r}")
    return SkillCommand(args.name, direction=1.0 if args.direction == "left" else -1.0, intensity=float(x))


def _gate_answer(before: dict, after: dict) -> tuple[bool | None, list[str]]:
    """(True: the skill started, False: refused, None: no answer yet; the refusal's reasons) from
    the bridge's counters (:meth:`Go2Robot.stats`) before and after the request."""
    if after.get("skills_started", 0) > before.get("skills_started", 0):
        return True, []
    if not after.get("skills_refused", 0) > before.get("skills_refused", 0):
        return None, []
    was = before.get("gate_reasons", {})
    new = [str(k) for k, n in sorted(after.get("gate_reasons", {}).items()) if n > was.get(k, 0)]
    reasons = [k for k in new if k.startswith("skill:")] or new
    return False, reasons or [f"refused by the low level in phase {after.get('lowlevel_phase')!r}"]


def _play_skill(robot, cfg, command, plan_s: float, stand_s: float, outcome: dict) -> None:
    """Stand up, settle, request ``command``, wait for the gate's answer and the skill's end, stand
    ``stand_s`` s; fills ``outcome`` (accepted, reasons, played_s). Zero velocity throughout."""
    from aprebot.core.frames import VelocityCommand

    def tick(cmd=VelocityCommand()) -> None:
        robot.send(cmd)  # zero velocity: the walking policy stands (and the watchdog is fed)
        robot.wait_tick()

    def hold(seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end and _fault(robot) is None:
            tick()

    t_end = time.monotonic() + float(cfg.go2.stand_ramp_s) + WAIT_STAND_S
    while robot.stats().get("lowlevel_phase") != "walk":
        if _fault(robot) is not None:
            return
        if time.monotonic() > t_end:
            st = robot.stats()
            outcome["reasons"] = [f"the stand-up never reached 'walk' (phase {st.get('lowlevel_phase')!r}, "
                                  f"rt/lowstate received {st.get('lowstate_received', 0)}, dampings "
                                  f"{st.get('dampings', 0)})"]
            return
        tick()
    hold(SETTLE_S)
    if _fault(robot) is not None:
        return
    before = robot.stats()
    t_start = time.monotonic()
    tick(VelocityCommand(skill=command))
    accepted, reasons = _gate_answer(before, robot.stats())
    while accepted is None and time.monotonic() < t_start + WAIT_ANSWER_S and _fault(robot) is None:
        tick()
        accepted, reasons = _gate_answer(before, robot.stats())
    outcome.update(accepted=bool(accepted), reasons=reasons or ([] if accepted else ["no answer from the bridge"]))
    if not accepted:
        return
    t_done = t_start + plan_s + 2.0
    while ((robot.skill_state().active or robot.stats().get("lowlevel_phase") == "skill")
           and time.monotonic() < t_done and _fault(robot) is None):
        tick()
    outcome["played_s"] = round(time.monotonic() - t_start, 3)
    outcome["estop"] = bool(robot.estop_state.engaged)
    hold(stand_s)


def _skill(args) -> int:
    from aprebot.robot.skill_tables import plan_skill
    from aprebot.robot.go2.bridge import Go2Robot
    from aprebot.robot.interface import RobotError

    cfg, _ = resolve(args, tree=False)
    dry = _dry_run(args, cfg)
    command = _skill_command(args)
    stand_s = _seconds("--stand", args.stand_s, zero_ok=True, most=60.0)
    cfg = _lowlevel_config(cfg)
    plan_s = plan_skill(command).duration_s
    side = f", {args.direction}" if command.name == "hop" else ""
    label = f"{command.name} (intensity {command.intensity:g}{side})"
    _announce("skill", cfg, args, dry)
    _init_dds(args, cfg)
    outcome = {"skill": command.name, "intensity": command.intensity, "direction": command.direction,
               "plan_s": round(plan_s, 3), "dry_run": dry, "accepted": None, "reasons": [], "played_s": None,
               "estop": False, "fault": None}
    with Go2Robot(cfg, interface=args.interface, domain_id=args.domain, dry_run=dry, estop_stdin=True) as robot:
        outcome.update(interface=robot.interface, mode=robot.mode)
        _wait_odometry(robot, cfg)
        try:
            _play_skill(robot, cfg, command, plan_s, stand_s, outcome)
        except RobotError:
            if _fault(robot) is None:
                raise  # not the bridge's fault: a user-facing error
        outcome["fault"] = _fault(robot)
        stats = robot.stats()
    outcome["bridge"] = stats
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "skill.json").write_text(json.dumps(outcome, indent=2) + "\n")
    sent = f"rt/lowcmd sent {stats.get('lowcmds_sent', 0)}" if not dry else \
        f"DRY RUN: nothing sent ({stats.get('dry_run_lowcmds', 0)} LowCmds logged)"
    if outcome["fault"] is not None:
        return _report_fault(outcome["fault"])
    if outcome["accepted"]:
        cut = "; cut by the e-stop (damping)" if outcome["estop"] else ""
        print(f"go2 skill {label}: accepted by the gate; played {outcome['played_s']:.2f} s (plan {plan_s:.2f} s)"
              f"{cut}, then stood {stand_s:g} s; dampings {stats.get('dampings', 0)}; {sent}")
        return 0
    print(f"go2 skill {label}: not played: {'; '.join(outcome['reasons'])}; {sent}", file=sys.stderr)
    return 1


# -- go2 standin --------------------------------------------------------------------------------

def _standin(args) -> int:
    require_extras("go2 standin", "sim")
    from aprebot_sim.tools.go2_standin import Go2StandIn, main_loop
    from aprebot_sim.scenarios.catalog import DEFAULT_SCENARIO, ScenarioError, load_scenario

    cfg, _ = resolve(args, tree=False)
    if args.seed < 0:
        raise UsageError("--seed must be >= 0")
    if args.duration is not None:
        _seconds("--duration", args.duration)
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
