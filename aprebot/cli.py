"""The ``aprebot`` command: missions and evaluation in the simulator, tree and config tools, benchmarks.

Exit codes: 0 success, 2 invalid input (tree, config, tick file: messages on stderr),
1 an unexpected internal error (set ``APREBOT_DEBUG=1`` for its traceback).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from aprebot import cli_sim

__all__ = ["main"]


class UsageError(Exception):
    """Invalid input named by the message; exit code 2."""


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", action="append", default=[], metavar="FILE",
                   help="config overlay over config/default.yaml (repeatable, applied in order)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets",
                   help="override one config key, e.g. --set threat.alpha=0.4 (repeatable, applied last)")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="aprebot", description="APREBot: active perception and reflexive evasion for the Unitree Go2.")
    ap.add_argument("--log-level", choices=("debug", "info", "warning", "error"),
                    help="log level (default: the config's logging.level)")
    ap.add_argument("--log-json", action="store_true", help="log JSON lines (default: the config's logging.json)")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    tree = sub.add_parser("tree", help="validate, show, list node types or replay behaviour trees")
    tsub = tree.add_subparsers(dest="tree_command", required=True, metavar="TREE_COMMAND")
    v = tsub.add_parser("validate", help="check tree files; exit 2 with FILE:LINE:COL messages if any is broken")
    v.add_argument("files", nargs="+", metavar="FILE")
    _add_config_args(v)
    s = tsub.add_parser("show", help="print a tree with each node's parameters")
    s.add_argument("file", metavar="FILE")
    _add_config_args(s)
    tsub.add_parser("types", help="list the node types a tree file may use, with their parameters")
    r = tsub.add_parser("replay", help="tick a tree on scripted perception (JSONL), one JSON decision per line")
    r.add_argument("--tree", required=True, metavar="FILE")
    r.add_argument("--ticks", required=True, metavar="IN.jsonl", help="input ticks ('-' for stdin)")
    _add_config_args(r)

    cfg = sub.add_parser("config", help="show the effective config or check config files")
    csub = cfg.add_subparsers(dest="config_command", required=True, metavar="CONFIG_COMMAND")
    cs = csub.add_parser("show", help="print the effective config with units and where each value came from")
    _add_config_args(cs)
    cc = csub.add_parser("check", help="validate config overlay files")
    cc.add_argument("files", nargs="+", metavar="FILE")

    bench = sub.add_parser("bench", help="benchmarks that print figures")
    bsub = bench.add_subparsers(dest="bench_command", required=True, metavar="BENCH")
    bt = bsub.add_parser("tick", help="time one full tree tick with N LiDAR tracks and a camera track, on one core")
    bt.add_argument("--tracks", type=int, default=20, help="LiDAR tracks per frame (default 20)")
    bt.add_argument("--ticks", type=int, default=3000, help="timed ticks (default 3000)")
    bt.add_argument("--tree", default=None, metavar="FILE", help="tree file (default trees/aprebot.yaml)")
    bt.add_argument("--json", action="store_true", help="print one JSON object")
    _add_config_args(bt)
    cli_sim.add_bench_commands(bsub, _add_config_args)

    demo = sub.add_parser("demo", help="validate the shipped trees and rehearse scripted scenarios in closed loop (no simulator)")
    demo.add_argument("--tree", default=None, metavar="FILE", help="tree file (default trees/aprebot.yaml)")
    demo.add_argument("--scenario", action="append", default=[], help="scenario name (repeatable; default all)")
    demo.add_argument("--write-ticks", metavar="DIR", help="also write each scenario's frames as replay input")
    _add_config_args(demo)
    cli_sim.add_commands(sub, _add_config_args)
    return ap


def _config(args):
    from aprebot.config import load_config

    return load_config(files=args.config, sets=args.sets)


def _setup_logging(args, cfg=None) -> None:
    from aprebot.log import configure_logging

    level = args.log_level or (cfg.get("logging.level") if cfg is not None else "warning")
    as_json = args.log_json or (bool(cfg.get("logging.json")) if cfg is not None else False)
    configure_logging(level, as_json)


def _default_tree(path: str | None) -> str:
    from aprebot.paths import default_tree_path

    return path or str(default_tree_path())


def cmd_tree(args) -> int:
    from aprebot.tree.display import render_tree, render_types
    from aprebot.tree.loader import check_tree

    if args.tree_command == "types":
        print(render_types())
        return 0
    cfg = _config(args)
    _setup_logging(args, cfg)
    if args.tree_command == "validate":
        bad = 0
        for f in args.files:
            problems = check_tree(f, cfg)
            if problems:
                bad += 1
                for m in problems:
                    print(m, file=sys.stderr)
            else:
                print(f"{f}: ok")
        return 2 if bad else 0
    if args.tree_command == "show":
        from aprebot.controller import Controller

        print(render_tree(Controller(args.file, cfg).tree))
        return 0
    return _replay(args, cfg)


def _replay(args, cfg) -> int:
    from aprebot.controller import Controller
    from aprebot.replay import ReplayProblem, read_ticks

    ctrl = Controller(args.tree, cfg)
    name = "<stdin>" if args.ticks == "-" else args.ticks
    try:
        # binary, decoded per line by read_ticks: a non-UTF-8 line is reported, not a crash
        stream = getattr(sys.stdin, "buffer", sys.stdin) if args.ticks == "-" else open(args.ticks, "rb")
    except OSError as exc:
        raise UsageError(f"{name}: cannot read: {exc.strerror}") from None
    problems = 0
    with stream:
        for _, item in read_ticks(stream):
            if isinstance(item, ReplayProblem):
                problems += 1
                print(item.format(name), file=sys.stderr)
                continue
            print(json.dumps(ctrl.step(item).to_json()), flush=True)
    if problems:
        print(f"{name}: {problems} malformed line(s) skipped", file=sys.stderr)
    return 2 if problems else 0


def cmd_config(args) -> int:
    from aprebot.config import load_config, render_config

    if args.config_command == "show":
        print(render_config(_config(args)), end="")
        return 0
    load_config(files=args.files)  # raises ConfigError with every problem
    for f in args.files:
        print(f"{f}: ok")
    return 0


def cmd_bench(args) -> int:
    from aprebot.bench import bench_tick

    if args.bench_command in cli_sim.BENCH_HANDLERS:
        return cli_sim.BENCH_HANDLERS[args.bench_command](args)
    cfg = _config(args)
    _setup_logging(args, cfg)
    if args.tracks < 0 or args.ticks < 1:
        raise UsageError("--tracks must be >= 0 and --ticks >= 1")
    res = bench_tick(_default_tree(args.tree), cfg, n_tracks=args.tracks, n_ticks=args.ticks)
    if args.json:
        print(json.dumps(res))
    else:
        print(
            f"tree tick, {res['lidar_tracks']} LiDAR tracks + 1 camera track, {res['ticks']} ticks on core "
            f"{res['core']}: median {res['median_ms']:.3f} ms, p95 {res['p95_ms']:.3f} ms, max {res['max_ms']:.3f} ms"
        )
        print("behaviours: " + ", ".join(f"{k} {v}" for k, v in sorted(res["behaviours"].items())))
    return 0


def cmd_demo(args) -> int:
    from aprebot.demo import run_demo

    cfg = _config(args)
    _setup_logging(args, cfg)
    return run_demo(cfg, _default_tree(args.tree), args.scenario, args.write_ticks)


def main(argv: list[str] | None = None) -> int:
    from aprebot.config import ConfigError
    from aprebot.tree.loader import TreeError
    from aprebot.yamlpos import YamlFileError

    args = _parser().parse_args(argv)
    handlers = {"tree": cmd_tree, "config": cmd_config, "bench": cmd_bench, "demo": cmd_demo, **cli_sim.HANDLERS}
    try:
        return handlers[args.command](args)
    except (ConfigError, TreeError, YamlFileError, UsageError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        return 0
    except Exception as exc:  # never a bare traceback for a user
        if os.environ.get("APREBOT_DEBUG"):
            raise
        print(f"aprebot: internal error: {type(exc).__name__}: {exc} (set APREBOT_DEBUG=1 for the traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    # run as `python -m aprebot.cli`, this file is __main__ and a second copy is aprebot.cli:
    # use that copy's main so that the errors its commands raise are the ones caught
    from aprebot.cli import main as _main

    sys.exit(_main())
