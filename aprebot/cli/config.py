"""``aprebot config``: the effective config with units and sources, and checking overlay files (runtime only)."""

from __future__ import annotations

from aprebot.cli.common import add_config_args, load_cfg

__all__ = ["add_parser", "HANDLERS"]


def add_parser(sub) -> None:
    cfg = sub.add_parser("config", help="show the effective config or check config files")
    csub = cfg.add_subparsers(dest="config_command", required=True, metavar="CONFIG_COMMAND")
    cs = csub.add_parser("show", help="print the effective config with units and where each value came from")
    add_config_args(cs)
    cc = csub.add_parser("check", help="validate config overlay files")
    cc.add_argument("files", nargs="+", metavar="FILE")


def cmd_config(args) -> int:
    from aprebot.config import load_config, render_config

    if args.config_command == "show":
        print(render_config(load_cfg(args)), end="")
        return 0
    load_config(files=args.files)  # raises ConfigError with every problem
    for f in args.files:
        print(f"{f}: ok")
    return 0


HANDLERS = {"config": cmd_config}
