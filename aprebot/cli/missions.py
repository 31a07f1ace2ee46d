"""The simulated-mission commands of ``aprebot``: run, eval, eval-perception (the [sim] and [eval]
extras) and scenarios (scenario files only: no MuJoCo).

Everything here reaches the simulator lazily, through :mod:`aprebot.eval.missions.trial` (which loads
MuJoCo with a clear error); each handler first checks that its extras are installed.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path

from aprebot.cli.common import (WORKERS_HELP, LazyHelp, UsageError, add_config_args, add_foxglove_args, clear_errors,
                                default_workers, foxglove_port, open_foxglove, require_extras, resolve)

__all__ = ["add_parser", "HANDLERS", "add_results_arg", "check_results", "write_results", "config_tag"]


def _perception_help() -> str:
    from aprebot.perception.modes import available_modes

    modes = available_modes()
    return "perception mode: " + "; ".join(f"{k} = {v}" for k, v in sorted(modes.items()))


def _method_help() -> str:
    from aprebot.methods import available_methods

    return "controller: " + "; ".join(f"{k} = {v}" for k, v in available_methods().items())


#: The fault keys (aprebot_sim.sensors.faults.FAULT_KEYS; not imported here: the parser stays light).
FAULTS_HELP = ("inject sensor faults in the simulator, e.g. lidar_drop=0.2,camera_drop=0.2,latency_s=0.1,"
               "noise_scale=2,odom_drift_m_s=0.02,camera_blackout_s=2 (any subset)")
#: The dynamics keys (aprebot_sim.world.dynamics.DYNAMICS_KEYS; not imported here: the parser stays light).
DYNAMICS_HELP = ("perturb the simulated robot's dynamics and sensor timing (over the config's sim_dynamics), e.g. "
                 "friction=0.4,payload_kg=3,motor_strength=0.8,action_delay_s=0.04,camera_latency_s=0.14,"
                 "odom_latency_s=0.045 (any subset; friction absolute, payload on the trunk in kg, motor torque "
                 "factor, delays in s: action_delay_s delays the commands the controller sends, applied at the "
                 "first 20 ms tick at or after send + D; joint_delay_s delays the joint commands at the servos)")


def _add_trial_args(p, seed_help: str, out_help: str, printed: str, methods: bool = True) -> None:
    """The options ``run`` and ``eval`` share: seed, tree, method, perception, faults, dynamics,
    output folder, JSON, config. The help of ``--method`` and ``--perception`` lists what is registered,
    made when shown (:class:`LazyHelp`): building the parser imports no perception or method."""
    from aprebot.methods import DEFAULT_METHOD, DEFAULT_PERCEPTION

    p.add_argument("--seed", type=int, default=0, help=seed_help)
    p.add_argument("--tree", metavar="FILE", help="tree file of --method aprebot (default trees/aprebot.yaml)")
    if methods:
        p.add_argument("--method", default=DEFAULT_METHOD, metavar="NAME", action=LazyHelp, help=_method_help)
        p.add_argument("--faults", metavar="SPEC", help=FAULTS_HELP)
        p.add_argument("--dynamics", metavar="SPEC", help=DYNAMICS_HELP)
    p.add_argument("--perception", default=None, metavar="MODE", action=LazyHelp,
                   help=lambda: _perception_help() + f" (default {DEFAULT_PERCEPTION}; a baseline reads its own input)")
    p.add_argument("--out", metavar="DIR", help=out_help)
    p.add_argument("--json", action="store_true", help=f"print {printed} as one JSON object")
    add_config_args(p)


def add_results_arg(p) -> None:
    """``--results FILE``: the command's figures also go into FILE as its section."""
    p.add_argument("--results", metavar="FILE",
                   help="also write the figures, as Markdown tables, into FILE as this command's section (replaced "
                        "when the same measurement runs again; `make results` makes docs/results.md)")


def check_results(args) -> None:
    """Refuse a ``--results`` file that could not take a section (broken markers, not a results
    file) before anything is measured: one line, exit 2."""
    if getattr(args, "results", None):
        from aprebot.eval.results import ResultsFileError, check_file

        try:
            check_file(args.results)
        except ResultsFileError as exc:
            raise UsageError(f"--results {exc}") from None


def write_results(args, key: str, title: str, render) -> None:
    """Write ``render()`` (Markdown) into the ``--results`` file as the section ``key`` (none
    asked: nothing), and say so on stderr."""
    if not getattr(args, "results", None):
        return
    from aprebot.eval.results import ResultsFileError, write_section

    try:
        path = write_section(args.results, key, title, render(), getattr(args, "argv", None))
    except (ResultsFileError, OSError) as exc:
        raise UsageError(f"--results {exc}") from None
    print(f"--results: section {key!r} written to {path}", file=sys.stderr)


def config_tag(args) -> str:
    """The config overlays and ``--set`` overrides of a results section's key ('' when none)."""
    tag = ""
    if getattr(args, "config", None):
        tag += " config=" + ",".join(Path(c).name for c in args.config)
    if getattr(args, "sets", None):
        tag += " set=" + ",".join(args.sets)
    return tag


#: eval-perception's defaults (aprebot.eval.perception.tracks.RANGE_M and MATCH_M; not imported here: no numpy to
#: parse), named in the key of its results section when they differ.
_PERCEPTION_DEFAULTS = {"range_m": 8.0, "match_m": 0.5, "every_ticks": 1}


def _add_campaign_args(p, out_help: str, printed: str, methods: bool = True) -> None:
    """The options ``eval`` and ``eval-perception`` share: suite, trials, workers and the trial options."""
    p.add_argument("--suite", required=True, metavar="S", help="scenario suite (`aprebot scenarios` lists them)")
    p.add_argument("--trials", type=int, required=True, metavar="N", help="number of trials: 0 .. N-1")
    _add_trial_args(p, "base seed: trial i uses seed+i (default 0)", out_help, printed, methods=methods)
    p.add_argument("--workers", type=int, default=None, metavar="W", help=f"parallel processes ({WORKERS_HELP})")
    add_results_arg(p)


def add_parser(sub) -> None:
    run = sub.add_parser("run", help="run one closed-loop trial in the MuJoCo simulator and score it")
    which = run.add_mutually_exclusive_group()
    which.add_argument("--scenario", metavar="NAME|FILE", help="scenario name or YAML file (default: the default scenario)")
    which.add_argument("--suite", metavar="S", help="take the trial from suite S (with --index)")
    run.add_argument("--index", type=int, default=0, help="trial index within --suite (default 0)")
    _add_trial_args(run, "seed of the scenario sample and sensor noise (default 0)",
                    "output folder (default runs/<scenario>-s<trial seed>)", "the metrics")
    run.add_argument("--video", action="store_true", help="also write a chase-camera MP4 with the decisions drawn in")
    run.add_argument("--record", action="store_true",
                     help="also write run.mcap: the raw sensor frames, odometry and commands as ROS 2 messages, plus "
                          "every tick's decisions (Foxglove opens it; `aprebot replay` replays it; ~0.7 GB a minute; "
                          "needs aprebot[ros])")
    run.add_argument("--record-compression", choices=("lz4", "zstd", "none"), default="lz4",
                     help="chunk compression of run.mcap (default lz4)")
    run.add_argument("--view", nargs="?", const="spawn", metavar="FILE.rrd",
                     help="live view in the rerun viewer (spawned), or saved to FILE.rrd (needs aprebot[view])")
    add_foxglove_args(run)
    run.add_argument("--no-plot", action="store_true", help="skip the trajectory PNG")

    ev = sub.add_parser("eval", help="run N seeded trials of a suite in parallel (resumable) and print ASR, d_min, TNL, E")
    _add_campaign_args(ev, "campaign folder (default runs/eval-<suite>-<method or perception>-<tree>[-faults])",
                       "the summary")
    ev.add_argument("--keep-logs", action="store_true", help="keep each trial's per-tick logs")
    ev.add_argument("--feasibility", metavar="DELAYS",
                    help="also run the dodgeability oracle: fork each trial at the threat's onset plus each delay "
                         "(comma-separated seconds, e.g. 0,0.1,0.2) and roll out the reference set "
                         "feasibility.primitives; adds 'feasibility' to the summary and writes OUT/feasibility.jsonl")
    ev.add_argument("--ray", metavar="ADDRESS", help="run the trials as Ray tasks on the cluster at ADDRESS "
                    "('local': start one on this machine with --workers CPUs; needs aprebot[ray])")

    ep = sub.add_parser("eval-perception", help="run N seeded trials of a suite (resumable) and score the perception's "
                                                "LiDAR tracks against the simulator's truth: MOTA, IDF1, RMSE, "
                                                "false tracks, detection delay")
    _add_campaign_args(ep, "campaign folder (default runs/evalperc-<suite>-<perception>)", "the scores",
                       methods=False)
    ep.add_argument("--range-m", type=float, default=_PERCEPTION_DEFAULTS["range_m"], metavar="R",
                    help="score obstacles within R m (xy) of the robot (default 8.0)")
    ep.add_argument("--match-m", type=float, default=_PERCEPTION_DEFAULTS["match_m"], metavar="M",
                    help="a track matches an obstacle within M m (xy) (default 0.5)")
    ep.add_argument("--every-ticks", type=int, default=_PERCEPTION_DEFAULTS["every_ticks"], metavar="K",
                    help="record (and score) every K-th 20 ms control tick (default 1: every tick; "
                         "a larger K makes frames.jsonl K times smaller)")

    sc = sub.add_parser("scenarios", help="list scenario suites and scenarios")
    sc.add_argument("--json", action="store_true")


@clear_errors("sim")
def cmd_run(args) -> int:
    from aprebot.eval.missions.trial import TrialOptions, load_trial, progress_line, run_trial
    from aprebot.eval.missions.metrics import format_trial

    if not args.no_plot:
        require_extras("run (its trajectory plot; --no-plot skips it)", "eval")
    cfg, tree = resolve(args)
    if args.seed < 0 or args.index < 0:
        raise UsageError("--seed and --index must be >= 0")
    if args.index and not args.suite:
        raise UsageError("--index picks a trial of a --suite; give --suite S, or leave --index out")
    if args.record:
        require_extras("run --record", "ros")
    if args.view:
        require_extras("run --view", "view")
    port = foxglove_port(args, "run")
    mode, faults = _method_and_faults(args)  # before anything is printed or built
    dynamics = _dynamics(args)
    _check_tree(args, cfg, tree)
    trial = load_trial(args.scenario, args.suite, args.seed, args.index)
    out = args.out or str(Path("runs") / f"{trial.scenario}-s{trial.seed}")
    meta = {"scenario": trial.scenario, "seed": trial.seed, "source": "simulator"}
    who = f"tree {Path(tree).name}" if args.method == "aprebot" else f"method {args.method}"
    with contextlib.ExitStack() as stack:
        live = None if port is None else stack.enter_context(open_foxglove(args, port))  # before the simulator
        options = TrialOptions(tree=tree, perception=mode, out_dir=out, video=args.video,
                               plot=not args.no_plot, method=args.method, faults=faults, dynamics=dynamics,
                               taps=_run_taps(args, Path(out), tree, mode, meta, live))
        print(f"trial: {trial.scenario} seed {trial.seed}, {trial.duration_s:.1f} s, primary threat from "
              f"the {trial.direction}; perception {mode}; {who}"
              + (f"; faults {faults.to_text()}" if faults else "")
              + (f"; dynamics {dynamics.to_text()}" if dynamics else ""), file=sys.stderr)
        with _removed_if_empty_on_failure(Path(out)):
            metrics = run_trial(trial, cfg, options, progress=progress_line())
    if args.json:
        print(json.dumps(metrics))
    else:
        print(format_trial(metrics))
        files = ["log.jsonl", "perception.jsonl", "metrics.json", "trial.json"]
        files += [] if args.no_plot else ["trajectory.png"]
        files += ["video.mp4"] if args.video else []
        files += ["run.mcap"] if args.record else []
        files += [args.view] if args.view and args.view != "spawn" else []
        print(f"wrote {out}/: " + ", ".join(f for f in files if (Path(out) / f).exists()))
    return 0


def _check_tree(args, cfg, tree: str) -> None:
    """Refuse a tree file with problems (TreeError, every problem located) before any output
    folder is made or the simulator started; only ``--method aprebot`` runs a tree."""
    if getattr(args, "method", "aprebot") != "aprebot":
        return
    from aprebot.decision.tree.loader import TreeError, check_tree

    problems = check_tree(tree, cfg)
    if problems:
        raise TreeError(problems)


@contextlib.contextmanager
def _removed_if_empty_on_failure(out: Path):
    """Folders this run makes for ``out`` are removed again if the run fails before writing
    anything into them (a folder holding any file is kept: nothing written is lost)."""
    made = []
    p = out.absolute()
    while not p.exists() and p != p.parent:
        made.append(p)
        p = p.parent
    try:
        yield
    except BaseException:
        for d in made:  # innermost first
            try:
                d.rmdir()  # only an empty folder goes
            except OSError:
                break
        raise


def _run_taps(args, out: Path, tree: str, mode: str, meta: dict, live=None):
    """The mission taps ``--record``, ``--view`` and ``--foxglove`` (``live``: the server, started
    already) ask for, built once the robot exists (None: none asked)."""
    if not (args.record or args.view or live is not None):
        return None

    def build(robot, rig, config):
        taps = []
        if args.record:
            from aprebot.record.writer import McapRecorder, run_meta

            taps.append(McapRecorder(out / "run.mcap", rig, compression=args.record_compression,
                                     meta=run_meta(config, tree, args.method, mode, robot.control_period_s, **meta)))
        if args.view:
            from aprebot.view.rerun_view import RerunView

            spawn = args.view == "spawn"
            taps.append(RerunView(config, rig, spawn=spawn, path=None if spawn else args.view))
        if live is not None:
            live.rig = rig
            taps.append(live)
        return taps

    return build


def _method_and_faults(args):
    """The perception mode the method runs on, and the parsed ``--faults`` (None), checked
    before anything is built: a bad one is one line, exit 2."""
    from aprebot.eval.missions.trial import parse_faults
    from aprebot.methods import method_perception
    from aprebot.perception.modes import check_mode

    mode = method_perception(args.method, args.perception)
    if args.method == "aprebot":
        check_mode(mode)
    return mode, parse_faults(args.faults)


def _dynamics(args):
    """The parsed ``--dynamics`` (None when it changes nothing), checked before anything is
    built: a bad one is one line, exit 2."""
    from aprebot.eval.missions.trial import parse_dynamics
    from aprebot_sim.world.dynamics import DynamicsSpecError

    try:
        return parse_dynamics(getattr(args, "dynamics", None))
    except DynamicsSpecError as exc:
        raise UsageError(str(exc)) from None


#: The longest perception delay ``--feasibility`` accepts (s).
MAX_FEASIBILITY_DELAY_S = 10.0


def parse_delays(text: str) -> tuple[float, ...]:
    """``--feasibility``'s delays: comma-separated seconds >= 0 (at most 10), sorted, repeats
    dropped; a bad one is a :class:`UsageError` naming it."""
    import math

    out = set()
    for item in str(text).split(","):
        word = item.strip()
        try:
            value = float(word)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and 0.0 <= value <= MAX_FEASIBILITY_DELAY_S):
            raise UsageError(f"--feasibility: {word!r} is not a delay in seconds from 0 to "
                             f"{MAX_FEASIBILITY_DELAY_S:g} (give comma-separated seconds, e.g. 0,0.1,0.2)")
        out.add(value + 0.0)  # -0.0 reads as 0
    return tuple(sorted(out))


def _campaign_workers(args) -> int:
    """Check a campaign's --trials, --seed and --workers; the worker count (default:
    :func:`default_workers`)."""
    if args.trials < 1:
        raise UsageError("--trials must be >= 1")
    if args.seed < 0:
        raise UsageError("--seed must be >= 0")
    workers = args.workers if args.workers is not None else default_workers()
    if workers < 1:
        raise UsageError("--workers must be >= 1")
    return workers


def _report_campaign(args, result: dict, text: str, where: str) -> int:
    """Print a campaign's result (``--json``: one JSON object; else ``text`` and where the
    per-trial lines are); exit 1 when any trial errored or did not run."""
    if args.json:
        print(json.dumps(result))
    else:
        print(text)
        print(where)
    return 0 if not (result.get("errors") or result.get("not_run")) else 1


@clear_errors("sim", "eval")
def cmd_eval(args) -> int:
    from aprebot.eval.missions.campaign import run_campaign
    from aprebot.eval.missions.metrics import format_summary

    delays = parse_delays(args.feasibility) if args.feasibility is not None else None
    cfg, tree = resolve(args)
    workers = _campaign_workers(args)
    check_results(args)
    mode, faults = _method_and_faults(args)
    dynamics = _dynamics(args)
    _check_tree(args, cfg, tree)  # before the campaign folder is made
    if delays is not None:
        from aprebot.eval.missions.trial import feasibility_set

        try:
            feasibility_set(cfg)  # the reference set, checked before the campaign folder is made
        except ValueError as exc:
            raise UsageError(f"feasibility.primitives: {exc}") from None
    who = mode if args.method == "aprebot" else args.method
    fault_tag = "" if faults is None else "-" + faults.slug()
    fault_tag += "" if dynamics is None else "-" + dynamics.slug()
    feas_tag = "" if delays is None else "-feasibility"
    out = args.out or str(Path("runs") / f"eval-{args.suite}-{who}-{Path(tree).stem}{fault_tag}{feas_tag}")
    summary = run_campaign(suite=args.suite, trials=args.trials, base_seed=args.seed, workers=workers,
                           perception=mode, tree=tree, config=cfg, config_files=args.config,
                           sets=args.sets, out_dir=out, keep_logs=args.keep_logs, method=args.method,
                           faults=None if faults is None else faults.to_text(), ray=args.ray, feasibility=delays,
                           dynamics=None if dynamics is None else dynamics.to_text())
    what = f"tree {Path(tree).name}" if args.method == "aprebot" else f"method {args.method}"
    what += "" if faults is None else f", faults {faults.to_text()}"
    what += "" if dynamics is None else f", dynamics {dynamics.to_text()}"
    title = f"{args.suite} x{args.trials}, perception {mode}, {what}"
    text = format_summary(summary, title)
    where = f"results: {out}/results.jsonl"
    if delays is not None:
        from aprebot.eval.missions.metrics import format_feasibility

        text += "\n" + format_feasibility(summary["feasibility"])
        where += f"; per-trial oracle: {out}/feasibility.jsonl"
    rc = _report_campaign(args, summary, text, where)
    key = (f"eval {args.suite} {who}" + ("" if Path(tree).stem == "aprebot" else f" tree={Path(tree).stem}")
           + ("" if faults is None else f" faults={faults.slug()}")
           + ("" if dynamics is None else f" dynamics={dynamics.slug()}")
           + ("" if delays is None else " feasibility=" + ",".join(f"{d:g}" for d in delays))
           + f" s{args.seed} x{args.trials}" + config_tag(args))
    from aprebot.eval.results import eval_markdown

    write_results(args, key, f"eval: {title} (seed {args.seed})", lambda: eval_markdown(summary))
    return rc


@clear_errors("sim", "eval")
def cmd_eval_perception(args) -> int:
    import math

    from aprebot.eval.perception.tracks import format_score, run_perception_campaign

    from aprebot.methods import DEFAULT_PERCEPTION

    args.perception = args.perception or DEFAULT_PERCEPTION
    cfg, tree = resolve(args)
    workers = _campaign_workers(args)
    _check_tree(args, cfg, tree)  # before the campaign folder is made
    for name, value in (("--range-m", args.range_m), ("--match-m", args.match_m)):
        if not (math.isfinite(value) and value > 0):
            raise UsageError(f"{name} must be a number > 0, found {value}")
    if args.every_ticks < 1:
        raise UsageError(f"--every-ticks must be >= 1, found {args.every_ticks}")
    check_results(args)
    out = args.out or str(Path("runs") / f"evalperc-{args.suite}-{args.perception}")
    scores = run_perception_campaign(suite=args.suite, trials=args.trials, base_seed=args.seed, workers=workers,
                                     perception=args.perception, tree=tree, config=cfg,
                                     config_files=args.config, sets=args.sets, out_dir=out,
                                     range_m=args.range_m, match_m=args.match_m, every_ticks=args.every_ticks)
    title = f"perception {args.perception} on {args.suite} x{args.trials} (seed {args.seed}), tree {Path(tree).name}"
    rc = _report_campaign(args, scores, format_score(scores, title), f"frames: {out}/frames.jsonl")
    extra = "".join(f" {name.split('_')[0]}={getattr(args, name):g}" for name, default in _PERCEPTION_DEFAULTS.items()
                    if getattr(args, name) != default)
    key = (f"eval-perception {args.suite} {args.perception}"
           + ("" if Path(tree).stem == "aprebot" else f" tree={Path(tree).stem}")
           + f" s{args.seed} x{args.trials}{extra}" + config_tag(args))
    from aprebot.eval.results import perception_markdown

    write_results(args, key, f"eval-perception: {title}", lambda: perception_markdown(scores))
    return rc


@clear_errors()
def cmd_scenarios(args) -> int:
    from aprebot.eval.missions.trial import scenario_catalog

    scenarios = scenario_catalog()

    infos = scenarios.list_scenarios()
    suites = scenarios.list_suites()
    if args.json:
        print(json.dumps({"suites": suites, "scenarios": {i.name: i.description for i in infos},
                          "default": scenarios.DEFAULT_SCENARIO}))
        return 0
    print("suites:")
    for name, members in suites.items():
        print(f"  {name:14s} {len(members)} scenarios: {', '.join(members)}")
    print("scenarios:")
    for i in infos:
        star = " (default)" if i.name == scenarios.DEFAULT_SCENARIO else ""
        print(f"  {i.name:20s} {i.description}{star}")
    return 0


HANDLERS = {"run": cmd_run, "eval": cmd_eval, "eval-perception": cmd_eval_perception, "scenarios": cmd_scenarios}
