"""The docs name only what exists: the generated command reference is current, and README.md and
docs/*.md name no `aprebot` command or option the parser lacks, no config key the schema lacks,
no repository file that is not there, and tell no history (issue numbers, "this round")."""

from __future__ import annotations

import difflib
import re
from functools import lru_cache
from pathlib import Path

import pytest

from aprebot.cli.reference import CLI_DOC, REGENERATE, commands, render

REPO = Path(__file__).resolve().parents[1]
#: Generated pages: docs/cli.md by aprebot/cli/reference.py, docs/results.md by the results writer.
GENERATED = {"cli.md", "results.md"}
#: Generated pages that a checkout may lack until their commands have run (links to them are kept).
MAY_BE_ABSENT = {REPO / "docs" / "results.md"}
DOCS = [REPO / "README.md", *sorted(p for p in (REPO / "docs").glob("*.md") if p.name not in GENERATED)]

#: Options of other tools that the docs quote on their own in backticks.
FOREIGN_OPTIONS = {"--no-deps"}
#: Top-level folders whose paths are checked; `aprebot_sim/…` is the installed name of `sim/…`.
CHECKED_ROOTS = ("aprebot/", "aprebot_sim/", "sim/", "trees/", "config/", "docs/", "tests/", "ros/")
FILE_SUFFIXES = {"json", "jsonl", "md", "onnx", "npz", "yaml", "yml", "py", "mcap", "png", "mp4", "rrd", "xml",
                 "csv", "txt", "toml", "bag", "msg"}
HISTORY = re.compile(r"\bissues?\s+#?\d+|(?<![\w/.-])#\d+\b|\buntil issue|\b(?:this|last|previous|next|that) round\b"
                     r"|\b(?:next|this|previous|the) issue(?:'s)?\b|\bround \d+", re.IGNORECASE)
COMMAND = re.compile(r"(?:(?<=^)|(?<=[\s;|&(`]))(?:\.venv/bin/)?aprebot(?= +\S)")
SEGMENT_END = re.compile(r"\s(?:&&|\|\|?|;|#)\s|`|\)\s|$")
OPTION = re.compile(r"--[a-z][a-z0-9-]*")
WORD = re.compile(r"[a-z][a-z0-9-]*")
CONFIG_KEY = re.compile(r"\$?([a-z_][a-z0-9_]*)\.([a-z_][a-z0-9_]*)")
PLACEHOLDER = re.compile(r"[<>*…]|\.\.\.|\b[A-Z][A-Z0-9_]+\b")


@lru_cache(maxsize=1)
def _commands() -> dict[tuple[str, ...], set[str]]:
    return commands()


@lru_cache(maxsize=1)
def _config_keys() -> tuple[frozenset[str], frozenset[str]]:
    import aprebot.config  # noqa: F401  (discovers every section, dormant ones included)
    from aprebot.config.schema import dormant_keys, flat_schema

    keys = frozenset(flat_schema()) | dormant_keys()
    return keys, frozenset(k.split(".")[0] for k in keys)


def _split(text: str) -> tuple[list[tuple[int, str]], str]:
    """(line number, code) of every checked fenced-block line and every inline code span (which may
    wrap), and the prose: the text with code blocks blanked and code spans removed. A block whose
    info string is ``text`` (program output, diagrams, a user's example file) is not checked."""
    out, prose, fence = [], [], None
    for n, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fence = line.strip()[3:].strip() if fence is None else None
            prose.append("")
            continue
        if fence is not None:
            if fence != "text":
                out.append((n, line))
            prose.append("")
        else:
            prose.append(line)
    joined = "\n".join(prose)
    for m in re.finditer(r"(`+)(.+?)\1", joined, re.DOTALL):
        if "\n\n" not in m.group(2):
            out.append((joined.count("\n", 0, m.start()) + 1, " ".join(m.group(2).split())))
    blank = re.sub(r"(`+)(.+?)\1", lambda m: "\n" * m.group(0).count("\n"), joined, flags=re.DOTALL)
    return out, blank


def _links(text: str) -> list[tuple[int, str]]:
    return [(text.count("\n", 0, m.start()) + 1, m.group(1)) for m in re.finditer(r"\]\(([^)\s]+)\)", text)]


def _token(word: str) -> str:
    return word.strip("[](){},;:'\"").split("=", 1)[0]


def _starts_command(before: str) -> bool:
    """Whether the word after ``before`` begins a shell command (not an option's value)."""
    before = before.rstrip()
    return (not before or before.endswith(("&&", "||", "|", ";", "(", "`", "$"))
            or re.search(r"(?:^|\s)[A-Z_][A-Z0-9_]*=\S*$", before) is not None)


def _check_command(segment: str) -> list[str]:
    """Problems with one ``aprebot …`` invocation (the text after the word ``aprebot``)."""
    table = _commands()
    words = segment.split()
    path: tuple[str, ...] = ()
    problems = []
    i = 0
    while i < len(words) and words[i] in ("--log-level", "--log-json"):  # the global options
        i += 2 if words[i] == "--log-level" else 1
    while i < len(words):
        word = words[i]
        if path + (word,) in table:
            path += (word,)
            i += 1
            continue
        has_sub = any(len(p) == len(path) + 1 and p[:len(path)] == path for p in table)
        if has_sub and WORD.fullmatch(word):
            subs = sorted(p[-1] for p in table if len(p) == len(path) + 1 and p[:len(path)] == path)
            hint = difflib.get_close_matches(word, subs, n=1)
            problems.append(f"no command `aprebot {' '.join(path + (word,))}`"
                            + (f" (did you mean `{hint[0]}`?)" if hint else f" (there are: {', '.join(subs)})"))
            return problems
        break
    allowed = table[path] | table[()]
    for word in words[i:]:
        option = _token(word)
        if OPTION.fullmatch(option) and option not in allowed:
            hint = difflib.get_close_matches(option, sorted(allowed), n=1)
            problems.append(f"`{' '.join(('aprebot', *path))}` has no option `{option}`"
                            + (f" (did you mean `{hint[0]}`?)" if hint else ""))
    return problems


def _check_path(token: str, base: Path) -> str | None:
    """A problem when ``token`` names a repository path (relative to ``base``) that does not exist."""
    token = token.split("#", 1)[0].rstrip(".,;:")
    if not token or "://" in token or token.startswith("mailto:"):
        return None
    if token.startswith("aprebot_sim/"):
        token = "sim/" + token[len("aprebot_sim/"):]
    parts = Path(token).parts
    kept = []
    for part in parts:
        if PLACEHOLDER.search(part):
            break
        kept.append(part)
    if not kept:
        return None
    target = (base / Path(*kept)).resolve()
    if not target.exists() and target not in MAY_BE_ABSENT:
        try:
            shown = target.relative_to(REPO)
        except ValueError:
            shown = target
        return f"names `{token}`, but there is no {shown}"
    return None


def _problems(doc: Path) -> list[str]:
    text = doc.read_text(encoding="utf-8")
    name = doc.relative_to(REPO) if REPO in doc.resolve().parents else doc.name
    keys, sections = _config_keys()
    all_options = set().union(*_commands().values())
    out = []
    code_parts, prose = _split(text)
    for n, line in enumerate(prose.splitlines(), 1):
        for m in HISTORY.finditer(line):
            out.append(f"{name}:{n}: history narration {m.group(0)!r}: say what is, not when it changed")
    for n, code in code_parts:
        for m in COMMAND.finditer(code):
            if not _starts_command(code[:m.start()]):
                continue  # a value, such as `--only aprebot`
            segment = SEGMENT_END.split(code[m.end():], maxsplit=1)[0]
            out += [f"{name}:{n}: {p}" for p in _check_command(segment)]
        if OPTION.fullmatch(code.split(" ", 1)[0]) and not COMMAND.search(code):
            option = code.split(" ", 1)[0]
            if option not in all_options and option not in FOREIGN_OPTIONS:
                out.append(f"{name}:{n}: no `aprebot` command has the option `{option}`")
        candidates = [code] if CONFIG_KEY.fullmatch(re.split(r"[:= ]", code, maxsplit=1)[0]) else []
        candidates += re.findall(r"--set\s+(\S+)", code) + re.findall(r"\$[a-z_][a-z0-9_]*\.[a-z_][a-z0-9_]*", code)
        for cand in candidates:
            key = CONFIG_KEY.match(cand)
            if not key or key.group(2) in FILE_SUFFIXES:
                continue
            dotted = f"{key.group(1)}.{key.group(2)}"
            near = difflib.get_close_matches(dotted, sorted(keys), n=1, cutoff=0.9)
            if key.group(1) not in sections and not near:
                continue  # not a config key at all (a JSON field, a module)
            if dotted not in keys:
                hint = difflib.get_close_matches(dotted, sorted(keys), n=1)
                out.append(f"{name}:{n}: no config key `{dotted}`"
                           + (f" (did you mean `{hint[0]}`?)" if hint else ""))
        for word in code.split():
            word = word.strip("[](){},;'\"")
            if word.startswith(CHECKED_ROOTS) or re.fullmatch(r"(?:README\.md|pyproject\.toml|Makefile)", word):
                problem = _check_path(word, REPO)
                if problem:
                    out.append(f"{name}:{n}: {problem}")
    for n, target in _links(text):
        problem = _check_path(target, doc.parent)
        if problem:
            out.append(f"{name}:{n}: link {problem}")
    return out


def test_cli_reference_is_current():
    current = (REPO / CLI_DOC).read_text(encoding="utf-8") if (REPO / CLI_DOC).is_file() else ""
    assert current == render(), f"{CLI_DOC} is not what the parser makes now: run {REGENERATE}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(REPO)))
def test_doc_names_only_what_exists(doc):
    problems = _problems(doc)
    assert not problems, "\n".join(problems)


def test_every_doc_is_reachable_from_the_readme():
    seen, todo = set(), [REPO / "README.md"]
    while todo:
        doc = todo.pop()
        if doc in seen or not doc.is_file():
            continue
        seen.add(doc)
        for _, target in _links(doc.read_text(encoding="utf-8")):
            path = (doc.parent / target.split("#", 1)[0]).resolve()
            if path.suffix == ".md" and REPO in path.parents:
                todo.append(path)
    missing = sorted(str(p.relative_to(REPO)) for p in (REPO / "docs").glob("*.md") if p.resolve() not in seen)
    assert not missing, f"docs pages no link from README.md leads to: {', '.join(missing)}"


def test_checker_catches_what_it_should(tmp_path):
    doc = tmp_path / "bad.md"
    doc.write_text("Run `aprebot evl --suite paper` and `aprebot run --no-such-flag`,\n"
                   "set `threat.alhpa` and `retreet.standoff_m`,\n"
                   "read `trees/nothing.yaml` and [this](nowhere.md); fixed until issue 12 (#12).\n")
    problems = "\n".join(_problems(doc))
    for expected in ("bad.md:1: no command `aprebot evl`", "has no option `--no-such-flag`",
                     "bad.md:2: no config key `threat.alhpa`", "no config key `retreet.standoff_m`",
                     "bad.md:3: names `trees/nothing.yaml`", "link names `nowhere.md`", "'until issue'", "'#12'"):
        assert expected in problems, problems


def test_readme_stays_an_overview():
    lines = (REPO / "README.md").read_text(encoding="utf-8").count("\n")
    assert lines <= 250, f"README.md has {lines} lines (at most 250): move the detail into a docs/ page"
