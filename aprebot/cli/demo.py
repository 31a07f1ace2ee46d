"""``aprebot demo``: validate the shipped trees and rehearse scripted scenarios on a point robot (no simulator)."""

from __future__ import annotations

from aprebot.cli.common import add_config_args, default_tree, load_cfg, setup_logging

__all__ = ["add_parser", "HANDLERS"]


def add_parser(sub) -> None:
    demo = sub.add_parser("demo", help="validate the shipped trees and rehearse scripted scenarios in closed loop "
                                       "(no simulator)")
    demo.add_argument("--tree", default=None, metavar="FILE", help="tree file (default trees/aprebot.yaml)")
    demo.add_argument("--scenario", action="append", default=[], help="scenario name (repeatable; default all)")
    demo.add_argument("--write-ticks", metavar="DIR", help="also write each scenario's frames as replay input")
    add_config_args(demo)


def cmd_demo(args) -> int:
    from aprebot.eval.rehearsal.demo import run_demo

    cfg = load_cfg(args)
    setup_logging(args, cfg)
    return run_demo(cfg, default_tree(args.tree), args.scenario, args.write_ticks)


HANDLERS = {"demo": cmd_demo}
