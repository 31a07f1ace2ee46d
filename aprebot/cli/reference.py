"""The command-line reference (``docs/cli.md``) rendered from the real parser: every command,
subcommand and option of ``aprebot`` as :func:`aprebot.cli.main._parser` builds it, so the page
cannot drift from the code (``tests/test_docs.py`` checks that it is what this module makes now).

    python -m aprebot.cli.reference            # print the page
    python -m aprebot.cli.reference --write    # regenerate docs/cli.md
    python -m aprebot.cli.reference --check    # exit 1 when docs/cli.md differs

:func:`commands` also serves the docs test: each command path with the options it accepts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

__all__ = ["CLI_DOC", "REGENERATE", "commands", "render", "main"]

#: The generated page, relative to the repository root.
CLI_DOC = Path("docs") / "cli.md"
#: The command that regenerates it (named by the test that fails when it is stale).
REGENERATE = ".venv/bin/python -m aprebot.cli.reference --write"

_ROOT = Path(__file__).resolve().parents[2]


class _Captured(Exception):
    def __init__(self, parser: argparse.ArgumentParser):
        super().__init__(parser.prog)
        self.parser = parser


def _finetune_parser() -> argparse.ArgumentParser | None:
    """``aprebot train detector-finetune`` parses its own options inside its ``main``; capture that
    parser at its ``parse_args`` (nothing runs). None when the training wing cannot be imported."""
    try:
        from aprebot.train.detector import finetune
    except ImportError:
        return None
    original = argparse.ArgumentParser.parse_args

    def capture(self, *args, **kwargs):
        raise _Captured(self)

    argparse.ArgumentParser.parse_args = capture
    try:
        finetune.main([])
    except _Captured as captured:
        return captured.parser
    finally:
        argparse.ArgumentParser.parse_args = original
    return None


#: Commands whose options another parser holds (the top-level parser passes them on unparsed).
_DELEGATED = {("train", "detector-finetune"): _finetune_parser}


def _root_parser() -> argparse.ArgumentParser:
    from aprebot.cli.main import _parser

    return _parser()


def _subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """(name, one-line help, parser) of each subcommand, in the order they were added."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, sub in action.choices.items():
                out.append((name, helps.get(name, ""), sub))
    return out


def _walk(parser: argparse.ArgumentParser, path: tuple[str, ...] = (), help_text: str = ""):
    """Yield (command path, help, parser) depth-first, delegated parsers in place of their stubs."""
    delegated = _DELEGATED.get(path)
    if delegated is not None:
        parser = delegated() or parser
    yield path, help_text, parser
    for name, sub_help, sub in _subcommands(parser):
        yield from _walk(sub, path + (name,), sub_help)


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions
            if not isinstance(a, (argparse._SubParsersAction, argparse._HelpAction)) and a.help != argparse.SUPPRESS]


def commands() -> dict[tuple[str, ...], set[str]]:
    """Every command path (``()`` is ``aprebot`` itself) with the option strings it accepts."""
    out = {}
    for path, _, parser in _walk(_root_parser()):
        out[path] = {s for a in parser._actions for s in a.option_strings}
    return out


def _metavar(action: argparse.Action) -> str:
    if action.nargs == 0:
        return ""
    if action.metavar is not None:
        name = action.metavar if isinstance(action.metavar, str) else " ".join(action.metavar)
    elif action.choices is not None:
        name = "{" + ",".join(map(str, action.choices)) + "}"
    elif action.option_strings:
        name = action.dest.upper()
    else:
        name = action.dest
    if action.nargs == "?":
        return f"[{name}]"
    if action.nargs in ("*",):
        return f"[{name} ...]"
    if action.nargs == "+":
        return f"{name} [{name} ...]"
    if isinstance(action.nargs, int) and action.nargs > 1:
        return " ".join([name] * action.nargs)
    return name


def _default(action: argparse.Action) -> str:
    """The default when it is a plain value that reads the same on every machine, else ""."""
    value = action.default
    if action.nargs == 0 or value is None or value is argparse.SUPPRESS or isinstance(value, bool):
        return ""
    if isinstance(value, str) and (value == "" or Path(value).is_absolute()):
        return ""
    if isinstance(value, (int, float, str)):
        return f"`{value}`"
    return ""


def _cell(text: str) -> str:
    text = " ".join(text.split()).replace("|", "\\|")
    return text.replace("<", "&lt;").replace(">", "&gt;")


_USAGE_WIDTH = 100


def _usage_item(action: argparse.Action) -> str:
    meta = _metavar(action)
    if not action.option_strings:
        return meta
    flag = action.option_strings[-1] if action.option_strings[-1].startswith("--") else action.option_strings[0]
    item = f"{flag} {meta}".strip()
    return item + ("..." if isinstance(action, argparse._AppendAction) else "")


def _usage(path: tuple[str, ...], parser: argparse.ArgumentParser) -> str:
    """The usage line: options in declaration order, a mutually exclusive group as ``[a | b]``
    (``(a | b)`` when one is required) where its first member stands, repeatable options with ``...``."""
    words = ["aprebot", *path]
    groups = {id(a): g for g in parser._mutually_exclusive_groups for a in g._group_actions}
    done = set()
    for action in _options(parser):
        group = groups.get(id(action))
        if group is not None:
            if id(group) in done:
                continue
            done.add(id(group))
            members = [a for a in group._group_actions if a.help != argparse.SUPPRESS]
            inner = " | ".join(_usage_item(a) for a in members)
            words.append(f"({inner})" if group.required else f"[{inner}]")
            continue
        item = _usage_item(action)
        words.append(item if action.required or not action.option_strings else f"[{item}]")
    if _subcommands(parser):
        words.append("COMMAND")
    lines, line = [], ""
    for word in words:  # wrapped between options, never inside one
        if line and len(line) + 1 + len(word) > _USAGE_WIDTH:
            lines.append(line)
            line = "    " + word
        else:
            line = f"{line} {word}" if line else word
    return "\n".join([*lines, line])


def render() -> str:
    """The whole Markdown page."""
    lines = ["# The `aprebot` command", "",
             f"<!-- Generated from the argparse parser by aprebot/cli/reference.py; do not edit: {REGENERATE} -->",
             "",
             "Every command, subcommand and option, as the parser declares them. `aprebot COMMAND --help` says "
             "the same on the command line. Exit codes: 0 success, 2 invalid input or a missing extra (one line on "
             "stderr), 1 an internal error, 130 Ctrl-C, 143 SIGTERM.", ""]
    entries = list(_walk(_root_parser()))
    lines += ["| command | what it does |", "|---|---|"]
    for path, help_text, _ in entries[1:]:
        anchor = "-".join(("aprebot", *path))
        lines.append(f"| [`aprebot {' '.join(path)}`](#{anchor}) | {_cell(help_text)} |")
    lines.append("")
    for path, help_text, parser in entries:
        depth = min(2 + len(path), 4) if path else 2
        title = " ".join(("aprebot", *path))
        lines += [f"{'#' * depth} {title}", ""]
        text = help_text or parser.description  # a delegated parser's description is its module's docstring
        if text:
            lines += [" ".join(text.split()), ""]
        lines += ["```", _usage(path, parser), "```", ""]
        options = _options(parser)
        if options:
            lines += ["| option | argument | default | what it does |", "|---|---|---|---|"]
            for action in options:
                names = ", ".join(f"`{s}`" for s in action.option_strings) or f"`{action.dest}`"
                meta = _metavar(action)
                meta = f"`{meta}`" if meta else ""
                lines.append(f"| {names} | {_cell(meta)} | {_default(action)} | {_cell(action.help or '')} |")
            lines.append("")
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m aprebot.cli.reference", description="docs/cli.md from the parser")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help=f"write {CLI_DOC} (in the repository)")
    mode.add_argument("--check", action="store_true", help=f"exit 1 when {CLI_DOC} differs from what is made now")
    args = ap.parse_args(argv)
    text = render()
    target = _ROOT / CLI_DOC
    if args.write:
        target.write_text(text, encoding="utf-8")
        print(f"wrote {CLI_DOC}", file=sys.stderr)
        return 0
    if args.check:
        current = target.read_text(encoding="utf-8") if target.is_file() else ""
        if current != text:
            print(f"{CLI_DOC} is stale: run {REGENERATE}", file=sys.stderr)
            return 1
        return 0
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
