"""``aprebot tree``: validate, show, list node types, replay a tree on scripted perception (runtime only)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from aprebot.cli.common import UsageError, add_config_args, load_cfg, setup_logging

__all__ = ["add_parser", "HANDLERS"]


def add_parser(sub) -> None:
    tree = sub.add_parser("tree", help="validate, show, list node types or replay behaviour trees")
    tsub = tree.add_subparsers(dest="tree_command", required=True, metavar="TREE_COMMAND")
    v = tsub.add_parser("validate", help="check tree files; exit 2 with FILE:LINE:COL messages if any is broken")
    v.add_argument("files", nargs="+", metavar="FILE")
    add_config_args(v)
    s = tsub.add_parser("show", help="print a tree with each node's parameters")
    s.add_argument("file", metavar="FILE")
    add_config_args(s)
    tsub.add_parser("types", help="list the node types a tree file may use, with their parameters")
    e = tsub.add_parser("export", help="write a tree as BehaviorTree.CPP v4 XML with its ports (Groot2 opens it)")
    e.add_argument("file", metavar="TREE", nargs="?", help="tree file (default trees/aprebot.yaml)")
    e.add_argument("--groot", required=True, metavar="FILE.xml", help="the XML file to write ('-': stdout)")
    add_config_args(e)
    r = tsub.add_parser("replay", help="tick a tree on scripted perception (JSONL), one JSON decision per line")
    r.add_argument("--tree", required=True, metavar="FILE")
    r.add_argument("--ticks", required=True, metavar="IN.jsonl", help="input ticks ('-' for stdin)")
    add_config_args(r)


def cmd_tree(args) -> int:
    from aprebot.decision.tree.display import render_tree, render_types
    from aprebot.decision.tree.loader import check_tree

    if args.tree_command == "types":
        print(render_types())
        return 0
    cfg = load_cfg(args)
    setup_logging(args, cfg)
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
    if args.tree_command == "export":
        from aprebot.cli.common import default_tree
        from aprebot.decision.controller import Controller
        from aprebot.decision.tree.groot import to_groot_xml

        path = default_tree(args.file)
        if not Path(path).is_file():
            raise UsageError(f"{path}: no such tree file")
        xml = to_groot_xml(Controller(path, cfg).tree)
        if args.groot == "-":
            sys.stdout.write(xml)
        else:
            try:
                Path(args.groot).write_text(xml)
            except OSError as exc:
                raise UsageError(f"--groot {args.groot}: cannot write ({exc.strerror or exc})") from None
            print(f"wrote {args.groot}: {xml.count('name=')} nodes of {path}")
        return 0
    if args.tree_command == "show":
        from aprebot.decision.controller import Controller

        print(render_tree(Controller(args.file, cfg).tree))
        return 0
    return _replay(args, cfg)


def _replay(args, cfg) -> int:
    from aprebot.core.codec import ReplayProblem, read_ticks
    from aprebot.decision.controller import Controller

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


HANDLERS = {"tree": cmd_tree}
