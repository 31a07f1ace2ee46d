"""The simulator commands of ``aprebot``: run, eval, eval-perception, scenarios, train detector, bench sim,
bench locomotion.

Kept apart from :mod:`aprebot.cli` so that the tree and config tools never touch the
simulator; everything here reaches ``sim`` lazily, through :mod:`aprebot.app` (which loads
MuJoCo with a clear error), apart from the scenario files and error types, which need no MuJoCo.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

__all__ = ["add_commands", "HANDLERS", "add_bench_commands", "BENCH_HANDLERS"]

#: ``aprebot train detector`` defaults: about 23 minutes on a 2-core machine
DETECTOR_TRAIN_IMAGES, DETECTOR_VAL_IMAGES, DETECTOR_EPOCHS = 10000, 1000, 11
DETECTOR_DATA_DIR = "runs/detector-data"


def _usage_error():
    from aprebot.cli import UsageError

    return UsageError


def _perception_help() -> str:
    from aprebot.perception.base import available_modes

    modes = available_modes()
    return "perception mode: " + "; ".join(f"{k} = {v}" for k, v in sorted(modes.items()))


def _add_trial_args(p, seed_help: str, out_help: str, printed: str, add_config_args) -> None:
    """The options ``run`` and ``eval`` share: seed, tree, perception, output folder, JSON, config."""
    from aprebot.app import DEFAULT_PERCEPTION

    p.add_argument("--seed", type=int, default=0, help=seed_help)
    p.add_argument("--tree", metavar="FILE", help="tree file (default trees/aprebot.yaml)")
    p.add_argument("--perception", default=DEFAULT_PERCEPTION, metavar="MODE", help=_perception_help())
    p.add_argument("--out", metavar="DIR", help=out_help)
    p.add_argument("--json", action="store_true", help=f"print {printed} as one JSON object")
    add_config_args(p)


def _add_campaign_args(p, out_help: str, printed: str, add_config_args) -> None:
    """The options ``eval`` and ``eval-perception`` share: suite, trials, workers and the trial options."""
    p.add_argument("--suite", required=True, metavar="S", help="scenario suite (`aprebot scenarios` lists them)")
    p.add_argument("--trials", type=int, required=True, metavar="N", help="number of trials: 0 .. N-1")
    _add_trial_args(p, "base seed: trial i uses seed+i (default 0)", out_help, printed, add_config_args)
    p.add_argument("--workers", type=int, default=None, metavar="W", help="parallel processes (default: CPU count)")


def add_commands(sub, add_config_args) -> None:
    run = sub.add_parser("run", help="run one closed-loop trial in the MuJoCo simulator and score it")
    which = run.add_mutually_exclusive_group()
    which.add_argument("--scenario", metavar="NAME|FILE", help="scenario name or YAML file (default: the default scenario)")
    which.add_argument("--suite", metavar="S", help="take the trial from suite S (with --index)")
    run.add_argument("--index", type=int, default=0, help="trial index within --suite (default 0)")
    _add_trial_args(run, "seed of the scenario sample and sensor noise (default 0)",
                    "output folder (default runs/<scenario>-s<trial seed>)", "the metrics", add_config_args)
    run.add_argument("--video", action="store_true", help="also write a chase-camera MP4")
    run.add_argument("--no-plot", action="store_true", help="skip the trajectory PNG")

    ev = sub.add_parser("eval", help="run N seeded trials of a suite in parallel (resumable) and print ASR, d_min, TNL, E")
    _add_campaign_args(ev, "campaign folder (default runs/eval-<suite>-<perception>-<tree>)", "the summary",
                       add_config_args)
    ev.add_argument("--keep-logs", action="store_true", help="keep each trial's per-tick logs")

    ep = sub.add_parser("eval-perception", help="run N seeded trials of a suite (resumable) and score the perception's "
                                                "LiDAR tracks against the simulator's truth: MOTA, IDF1, RMSE, "
                                                "false tracks, detection delay")
    _add_campaign_args(ep, "campaign folder (default runs/evalperc-<suite>-<perception>)", "the scores",
                       add_config_args)
    # the defaults are aprebot.perception_eval.RANGE_M and MATCH_M (not imported here: no numpy to parse)
    ep.add_argument("--range-m", type=float, default=8.0, metavar="R",
                    help="score obstacles within R m (xy) of the robot (default 8.0)")
    ep.add_argument("--match-m", type=float, default=0.5, metavar="M",
                    help="a track matches an obstacle within M m (xy) (default 0.5)")

    sc = sub.add_parser("scenarios", help="list scenario suites and scenarios")
    sc.add_argument("--json", action="store_true")

    tr = sub.add_parser("train", help="train the project's learned parts on simulator renders (the 2-D detector)")
    tsub = tr.add_subparsers(dest="train_command", required=True, metavar="WHAT")
    td = tsub.add_parser("detector", help="render a labelled data set in the simulator, train the 2-D detector on the "
                                          "CPU, export it as ONNX and report mAP@0.5 on held-out renders")
    td.add_argument("--images", type=int, default=DETECTOR_TRAIN_IMAGES, metavar="N",
                    help=f"training renders (default {DETECTOR_TRAIN_IMAGES})")
    td.add_argument("--val-images", type=int, default=DETECTOR_VAL_IMAGES, metavar="N",
                    help=f"held-out renders for mAP@0.5 (default {DETECTOR_VAL_IMAGES})")
    td.add_argument("--epochs", type=int, default=DETECTOR_EPOCHS, metavar="E",
                    help=f"passes over the training renders (default {DETECTOR_EPOCHS})")
    td.add_argument("--seed", type=int, default=0, help="seed of the renders and the training (default 0)")
    td.add_argument("--data", default=DETECTOR_DATA_DIR, metavar="DIR",
                    help=f"where the renders go, reused when present for the same seed (default {DETECTOR_DATA_DIR})")
    td.add_argument("--out", metavar="PATH", help="model file to write (default: the builtin model "
                                                  "aprebot/models/detector.onnx); its model card .json goes beside it")
    td.add_argument("--eval-only", action="store_true",
                    help="train nothing: measure mAP@0.5 (and the latency) of --model on the held-out renders")
    td.add_argument("--model", metavar="PATH", help="with --eval-only: the ONNX model to score (default: the "
                                                    "config's detector.model), classes mapped by detector.class_map")
    td.add_argument("--workers", type=int, default=None, metavar="W",
                    help="rendering processes (default: CPU count)")
    td.add_argument("--json", action="store_true", help="print the model card (or the scores) as one JSON object")
    add_config_args(td)


def add_bench_commands(bsub, add_config_args) -> None:
    bs = bsub.add_parser("sim", help="real-time factor of the closed loop, sensors on (rtf_full) and privileged/no rendering (rtf_fast)")
    bs.add_argument("--scenario", default=None, metavar="NAME|FILE", help="scenario (default: the default scenario)")
    bs.add_argument("--seconds", type=float, default=4.0, help="simulated seconds per measurement (default 4)")
    bs.add_argument("--json", action="store_true")
    add_config_args(bs)
    bl = bsub.add_parser("locomotion", help="tracking error of vx, vy, wz steps and the fastest lateral step of the walking policy")
    bl.add_argument("--json", action="store_true")
    bp = bsub.add_parser("perception", help="latency of the LiDAR pipeline per MID-360 frame (open field, clutter, "
                                            "indoor room) and of the camera pipeline per 640x480 RGB-D frame, on frames "
                                            "recorded in the simulator, one core")
    bp.add_argument("--scenario", action="append", default=None, metavar="NAME|FILE",
                    help="scene to record (repeatable; default: the default scenario, clutter_walk and bench_room)")
    bp.add_argument("--frames", type=int, default=50, metavar="N", help="frames timed per scene, after the warm-up (default 50)")
    bp.add_argument("--warmup", type=int, default=5, metavar="K", help="first K frames of each scene not timed (default 5)")
    bp.add_argument("--json", action="store_true")
    add_config_args(bp)


def _resolve(args):
    from aprebot.cli import _config, _default_tree, _setup_logging

    cfg = _config(args)
    _setup_logging(args, cfg)
    tree = _default_tree(args.tree)
    if not Path(tree).is_file():
        raise _usage_error()(f"--tree {tree}: no such file")
    return cfg, tree


def _sim_errors():
    from aprebot.app import scenario_error_type
    from aprebot.perception.base import PerceptionModeError
    from aprebot.perception.detector import DetectorError
    from aprebot.robot import RobotError

    return (scenario_error_type(), RobotError, PerceptionModeError, DetectorError)


def _os_error(exc: OSError) -> str:
    """A file-system error as one line: the file and what went wrong with it."""
    what = exc.strerror or str(exc)
    return f"{exc.filename}: {what}" if exc.filename else what


def _clear_errors(handler):
    """The command ``handler``, with what a user can cause or mend (a bad scenario or suite, no
    MuJoCo or OpenGL, an unknown perception mode, another campaign in the folder, a file that
    cannot be written) raised as one :class:`aprebot.cli.UsageError` line instead of a traceback."""

    @functools.wraps(handler)
    def run(args) -> int:
        from aprebot.evaluate import CampaignError

        try:
            return handler(args)
        except BrokenPipeError:
            raise  # stdout closed by the reader (| head): aprebot.cli.main ends quietly
        except (CampaignError, *_sim_errors()) as exc:
            raise _usage_error()(str(exc)) from None
        except OSError as exc:
            raise _usage_error()(_os_error(exc)) from None

    return run


@_clear_errors
def cmd_run(args) -> int:
    from aprebot.app import TrialOptions, load_trial, progress_line, run_trial
    from aprebot.metrics import format_trial

    cfg, tree = _resolve(args)
    UsageError = _usage_error()
    if args.seed < 0 or args.index < 0:
        raise UsageError("--seed and --index must be >= 0")
    if args.index and not args.suite:
        raise UsageError("--index picks a trial of a --suite; give --suite S, or leave --index out")
    from aprebot.perception.base import check_mode

    check_mode(args.perception)  # before anything is printed or built
    trial = load_trial(args.scenario, args.suite, args.seed, args.index)
    out = args.out or str(Path("runs") / f"{trial.scenario}-s{trial.seed}")
    options = TrialOptions(tree=tree, perception=args.perception, out_dir=out, video=args.video,
                           plot=not args.no_plot)
    print(f"trial: {trial.scenario} seed {trial.seed}, {trial.duration_s:.1f} s, primary threat from "
          f"the {trial.direction}; perception {args.perception}; tree {Path(tree).name}", file=sys.stderr)
    metrics = run_trial(trial, cfg, options, progress=progress_line())
    if args.json:
        print(json.dumps(metrics))
    else:
        print(format_trial(metrics))
        files = ["log.jsonl", "perception.jsonl", "metrics.json", "trial.json"]
        files += [] if args.no_plot else ["trajectory.png"]
        files += ["video.mp4"] if args.video else []
        print(f"wrote {out}/: " + ", ".join(f for f in files if (Path(out) / f).exists()))
    return 0


def _campaign_workers(args) -> int:
    """Check a campaign's --trials, --seed and --workers; the worker count (default: CPU count)."""
    import os

    UsageError = _usage_error()
    if args.trials < 1:
        raise UsageError("--trials must be >= 1")
    if args.seed < 0:
        raise UsageError("--seed must be >= 0")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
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


@_clear_errors
def cmd_eval(args) -> int:
    from aprebot.evaluate import run_campaign
    from aprebot.metrics import format_summary

    cfg, tree = _resolve(args)
    workers = _campaign_workers(args)
    out = args.out or str(Path("runs") / f"eval-{args.suite}-{args.perception}-{Path(tree).stem}")
    summary = run_campaign(suite=args.suite, trials=args.trials, base_seed=args.seed, workers=workers,
                           perception=args.perception, tree=tree, config=cfg, config_files=args.config,
                           sets=args.sets, out_dir=out, keep_logs=args.keep_logs)
    return _report_campaign(args, summary, format_summary(summary, f"{args.suite} x{args.trials}, perception "
                                                                   f"{args.perception}, tree {Path(tree).name}"),
                            f"results: {out}/results.jsonl")


@_clear_errors
def cmd_eval_perception(args) -> int:
    import math

    from aprebot.perception_eval import format_score, run_perception_campaign

    cfg, tree = _resolve(args)
    workers = _campaign_workers(args)
    for name, value in (("--range-m", args.range_m), ("--match-m", args.match_m)):
        if not (math.isfinite(value) and value > 0):
            raise _usage_error()(f"{name} must be a number > 0, found {value}")
    out = args.out or str(Path("runs") / f"evalperc-{args.suite}-{args.perception}")
    scores = run_perception_campaign(suite=args.suite, trials=args.trials, base_seed=args.seed, workers=workers,
                                     perception=args.perception, tree=tree, config=cfg,
                                     config_files=args.config, sets=args.sets, out_dir=out,
                                     range_m=args.range_m, match_m=args.match_m)
    return _report_campaign(args, scores, format_score(scores, f"perception {args.perception} on {args.suite} "
                                                                f"x{args.trials} (seed {args.seed}), tree {Path(tree).name}"),
                            f"frames: {out}/frames.jsonl")


@_clear_errors
def cmd_scenarios(args) -> int:
    from aprebot.app import scenario_catalog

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


@_clear_errors
def cmd_bench_sim(args) -> int:
    from aprebot.bench_sim import bench_sim, format_bench_sim

    cfg, tree = _resolve(argparse.Namespace(**{**vars(args), "tree": None}))
    res = bench_sim(cfg, tree, scenario=args.scenario, seconds=args.seconds)
    print(json.dumps(res) if args.json else format_bench_sim(res))
    return 0


@_clear_errors
def cmd_bench_locomotion(args) -> int:
    from aprebot.app import locomotion_bench

    measure_tracking, format_report = locomotion_bench()
    res = measure_tracking()
    print(json.dumps(res) if args.json else format_report(res))
    return 0


@_clear_errors
def cmd_bench_perception(args) -> int:
    from aprebot.bench_perception import bench_perception, format_bench_perception

    if args.frames < 1 or args.warmup < 0:
        raise _usage_error()("--frames must be >= 1 and --warmup >= 0")
    cfg, _ = _resolve(argparse.Namespace(**{**vars(args), "tree": None}))
    res = bench_perception(cfg, scenarios=args.scenario, frames=args.frames, warmup=args.warmup)
    print(json.dumps(res) if args.json else format_bench_perception(res))
    return 0


def _detector_command(args) -> str:
    """The canonical command line of a training run (what the model card records)."""
    parts = ["aprebot", "train", "detector", "--images", str(args.images), "--val-images", str(args.val_images),
             "--epochs", str(args.epochs), "--seed", str(args.seed)]
    parts += [x for f in args.config for x in ("--config", f)] + [x for kv in args.sets for x in ("--set", kv)]
    return " ".join(parts)


@_clear_errors
def cmd_train(args) -> int:
    import os

    from aprebot.perception.detector import DetectorError

    UsageError = _usage_error()
    cfg, _ = _resolve(argparse.Namespace(**{**vars(args), "tree": None}))
    for name, value, low in (("--images", args.images, 1), ("--val-images", args.val_images, 1),
                             ("--epochs", args.epochs, 1), ("--seed", args.seed, 0)):
        if value < low:
            raise UsageError(f"{name} must be >= {low}, found {value}")
    if args.model and not args.eval_only:
        raise UsageError("--model goes with --eval-only (training writes --out)")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise UsageError("--workers must be >= 1")
    try:
        return _train_detector(args, cfg, workers)
    except DetectorError as exc:
        raise UsageError(str(exc)) from None


def _train_detector(args, cfg, workers: int) -> int:
    from aprebot import detector_train as dt
    from aprebot.app import render_detector_data
    from aprebot.perception.detector import DetectorError, builtin_model_path

    UsageError = _usage_error()

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    data = Path(args.data)
    if args.eval_only:
        model = Path(args.model) if args.model else None
        if model is None:
            model = builtin_model_path() if cfg.detector.model == "builtin" else Path(cfg.detector.model)
        if not model.is_file():
            hint = f"; `{'aprebot train detector'}` makes it" if model == builtin_model_path() else ""
            raise DetectorError(f"{model}: no such detector model file{hint}")
    else:
        try:
            import onnx  # noqa: F401
            import torch  # noqa: F401
        except ImportError as exc:
            raise UsageError(f"training the detector needs torch and onnx ({exc}); pip install onnx") from None
    val_info = render_detector_data(data / f"val-s{args.seed}", args.val_images, config=cfg, seed=args.seed, split=1,
                                    workers=workers, progress=say)
    try:
        val = dt.load_dataset(val_info["folder"], args.val_images)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.eval_only:
        say(f"scoring {model} on {len(val)} held-out renders (seed {args.seed})")
        score = dt.evaluate_model(model, val, cfg.detector.class_map, nms_iou=cfg.detector.nms_iou)
        score["model"] = str(model)
        score["latency_one_core"] = dt.measure_latency(model, dt.latency_images(val))
        text = dt.format_score(score) + "\n" + dt.format_latency(score["latency_one_core"])
        print(json.dumps(score) if args.json else text)
        return 0
    train_info = render_detector_data(data / f"train-s{args.seed}", args.images, config=cfg, seed=args.seed, split=0,
                                      workers=workers, progress=say)
    try:
        train = dt.load_dataset(train_info["folder"], args.images)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out) if args.out else builtin_model_path()
    settings = dt.TrainSettings(epochs=args.epochs, seed=args.seed)
    data_info = {"train": {k: train_info[k] for k in ("folder", "images", "rendered", "seconds")},
                 "val": {k: val_info[k] for k in ("folder", "images", "rendered", "seconds")},
                 "generator": train_info["meta"]["generator"]}
    card = dt.train_detector(train, val, out, settings=settings, command=_detector_command(args), data_info=data_info,
                             progress=say, nms_iou=cfg.detector.nms_iou)
    if args.json:
        print(json.dumps(card))
    else:
        print(dt.format_score(card["evaluation"]))
        print(dt.format_latency(card["latency_one_core"]))
        print(f"wrote {out} ({card['file_bytes'] / 1e6:.2f} MB, {card['parameters']} parameters) and "
              f"{dt.model_card_path(out)}; trained {card['train_seconds'] / 60:.1f} min")
    return 0


HANDLERS = {"run": cmd_run, "eval": cmd_eval, "eval-perception": cmd_eval_perception,
            "scenarios": cmd_scenarios, "train": cmd_train}
BENCH_HANDLERS = {"sim": cmd_bench_sim, "locomotion": cmd_bench_locomotion, "perception": cmd_bench_perception}
