"""Load a behaviour tree from a YAML file, refusing a broken one with every problem it has.

A tree file names registered node types (:mod:`aprebot.decision.tree.registry`) and gives their
parameters; ``$dotted.key`` strings take the value of a config key and ``{type: Subtree, tree:
NAME}`` reuses an entry of ``subtrees``. ``extends: FILE`` (relative to the tree file) makes the
tree that file's tree, with this file's ``subtrees`` entries replacing its entries of the same
name (every reference to the name then takes this file's node), and this file's ``root`` and
``name`` (the root node's name), when given, replacing its own; each node's problems are reported
in the file it is written in. Loading runs in two passes: the file is validated as a
whole (every problem collected as ``FILE:LINE:COL: message``), then the py_trees nodes are built
(a constructor may raise :class:`NodeParamError`, reported at that parameter). Any problem raises
:class:`TreeError`, so a broken tree never runs. A string starting ``$$`` is the literal ``$...``.

Whole-tree checks on the nodes' declared ``READS``/``WRITES``: every key read is written by some
node; no two nodes that can run in the same tick write the same key (only alternatives under a
Selector, or a decorator and a node below it, may share one); and the keys the robot's command
is read from (``outputs``, by default :data:`ROBOT_COMMAND`) are written.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import py_trees

from aprebot.core import keys
from aprebot.config.params import REQUIRED, Param, describe_value, did_you_mean
from aprebot.config.schema import RENAMED, renamed_text
from aprebot.decision.reflex import REFLEX_POLICIES
from aprebot.decision.tree.nodes import REGISTRY
from aprebot.decision.tree.registry import BuildContext, NodeParamError, NodeSpec, node_spec
from aprebot.config.yamlpos import Located, Mark, YamlFileError, display_path, load_yaml_file

__all__ = [
    "tree_files",
    "TreeError",
    "NodeParamError",
    "TreeNodeInfo",
    "LoadedTree",
    "load_tree",
    "check_tree",
    "SUBTREE",
    "ROBOT_COMMAND",
]

SUBTREE = "Subtree"
TOP_KEYS = ("description", "name", "extends", "root", "subtrees")
#: Node types that are gone, and what a tree file uses instead (the hint of the error).
REPLACED_NODES = {"TTCBlend": ": it is now a BetaBlend whose child starts with a TTCSchedule leaf "
                              "(reflex_ttc_s), as trees/ablation_no_threat.yaml does"}
#: Parameters that moved to another node: (node type, key) → the hint of the error.
MOVED_PARAMS = {("BetaBlend", k): f": '{k}' moved to the BetaSchedule leaf that writes beta inside the blend "
                                  "(see trees/aprebot.yaml)" for k in ("schedule", "threat_low", "threat_high")}
#: The most files one tree may chain through ``extends``.
MAX_EXTENDS = 8
RESERVED = ("type", "name", "child", "children")
SUBTREE_KEYS = ("type", "name", "tree")

#: The blackboard keys the controller sends to the robot, with what they are: a tree must write both.
ROBOT_COMMAND = {
    keys.V_CMD: "planar velocity command (body, m/s)",
    keys.YAW_RATE: "yaw-rate command (rad/s)",
}


class TreeError(Exception):
    """A tree file that cannot be loaded; ``messages`` holds every ``FILE:LINE:COL: message``."""

    def __init__(self, messages: list[str]):
        self.messages = list(messages)
        super().__init__("\n".join(self.messages))


@dataclass
class TreeNodeInfo:
    """The validated description of one node: ``params`` maps name -> (value, source text)."""

    type_name: str
    name: str
    mark: Mark
    params: dict[str, tuple[Any, str]] = field(default_factory=dict)
    children: list[TreeNodeInfo] = field(default_factory=list)


@dataclass
class LoadedTree:
    """A built tree: ``root`` is ready to tick, ``info`` describes it for display; ``files`` are
    the tree file and those it ``extends``, nearest first (what a recording must keep to rebuild it)."""

    path: str
    description: str
    root: py_trees.behaviour.Behaviour
    info: TreeNodeInfo
    files: tuple[str, ...] = ()


@dataclass
class _Plan:
    """One validated (or partly validated) node, before it is built."""

    info: TreeNodeInfo
    path: tuple
    label: str
    spec: NodeSpec | None = None
    ok: bool = True  # its own type, child count and parameters are fine
    values: dict[str, Any] = field(default_factory=dict)
    marks: dict[str, Mark] = field(default_factory=dict)
    children: list[_Plan] = field(default_factory=list)
    subtree: str | None = None  # for a Subtree reference: the name it refers to
    rename: bool = False  # a Subtree reference with its own `name`


@dataclass
class _File:
    """One file of a tree (the tree file or one it extends), its top level checked."""

    loc: Located
    description: str = ""
    extends: str | None = None
    name: str | None = None
    subtrees: list[str] = field(default_factory=list)
    keys: dict[str, Any] = field(default_factory=dict)  # subtree name -> its key in the YAML


def load_tree(path: str | Path, ctx: BuildContext, *, outputs=ROBOT_COMMAND) -> LoadedTree:
    """Validate and build the tree in ``path``; raises :class:`TreeError` listing every problem.

    ``outputs``: the blackboard keys the tree's user reads (default: the robot's command); a
    tree in which no node writes one of them is refused. ``()`` for trees that drive nothing."""
    loaded, messages = _load(path, ctx, outputs)
    if messages:
        raise TreeError(messages)
    return loaded


def check_tree(path: str | Path, config: Any, *, outputs=ROBOT_COMMAND) -> list[str]:
    """Every problem of the tree file (empty when valid); builds the nodes to run their checks."""
    ctx = BuildContext(config=config, reflex_policies=dict(REFLEX_POLICIES))
    return _load(path, ctx, outputs)[1]


def tree_files(path: str | Path) -> list[Path]:
    """The tree file and the files it ``extends``, nearest first, as loading resolves them;
    empty when the chain has a problem (loading the tree reports it). Builds no nodes."""
    try:
        loc = load_yaml_file(path)
    except YamlFileError:
        return []
    return [Path(f.loc.file) for f in _Loader(loc, BuildContext(config=None)).chain()]


def _load(path: str | Path, ctx: BuildContext, outputs=ROBOT_COMMAND) -> tuple[LoadedTree | None, list[str]]:
    try:
        loc = load_yaml_file(path)
    except YamlFileError as exc:
        return None, [str(exc)]
    loader = _Loader(loc, ctx, outputs)
    loaded = loader.run()
    messages = list(dict.fromkeys(loader.errors))  # a subtree used twice reports once
    if loaded is not None and not loaded.description:
        loaded.description = _leading_comment(Path(path))
    return (None if messages else loaded), messages


def _leading_comment(path: Path) -> str:
    """The file's first comment lines, joined (the description when none is given)."""
    lines = []
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return ""
    for line in text.splitlines():
        s = line.strip()
        if not s.startswith("#"):
            break
        s = s.lstrip("#").strip()
        if s:
            lines.append(s)
    return " ".join(lines)


def _param_hint(p: Param) -> str:
    parts = []
    if p.unit and p.unit != "-":
        parts.append(f"[{p.unit}]")
    parts.append(p.description or p.expected())
    return " ".join(parts)


class _Loader:
    """One load: walks the file, collects problems, then builds the nodes."""

    def __init__(self, loc: Located, ctx: BuildContext, outputs=ROBOT_COMMAND):
        self.loc = loc
        self.ctx = ctx
        self.outputs = outputs  # keys -> what they are (or a plain sequence of keys)
        self.config = ctx.config
        self.errors: list[str] = []
        self.subtree_names: list[str] = []
        self.subplans: dict[str, _Plan | None] = {}
        self.refs: dict[str | None, list[tuple[str, Mark]]] = {}
        self.current: str | None = None  # subtree being walked; None for root
        self.unknown_types = False

    def err(self, mark: Mark, message: str) -> None:
        self.errors.append(f"{mark}: {message}")

    # ------------------------------------------------------------------ walking

    def run(self) -> LoadedTree | None:
        chain = self.chain()
        if not chain:
            return None
        main = chain[0]
        # the nearest file that gives each: a file's entries replace those of the file it extends
        root_file = next((f for f in chain if "root" in f.loc.data), None)
        name_file = next((f for f in chain if f.name is not None), None)
        owner: dict[str, _File] = {}
        for f in reversed(chain):
            for key in f.subtrees:
                owner[str(key)] = f
        self.subtree_names = list(owner)
        root_plan = None
        if root_file is None:
            self.err(main.loc.mark(()), "missing 'root' (the tree's top node)")
        else:
            self.loc = root_file.loc
            root_plan = self.node(("root",))
        for name, f in owner.items():
            self.loc, self.current = f.loc, name
            self.subplans[name] = self.node(("subtrees", f.keys[name]))
        self.current, self.loc = None, main.loc
        self.check_cycles()
        self.check_replacements(chain)
        if root_plan is None:
            return None
        if name_file is not None:
            root_plan.info.name, root_plan.rename = name_file.name, True
            root_plan.label = f"node '{name_file.name}' ({root_plan.info.type_name})"
        self.link_info(root_plan, ())
        self.check_wiring(root_plan)
        root = self.build(root_plan, ())
        if root is None:
            return None
        return LoadedTree(str(main.loc.file), main.description.strip(), root, root_plan.info,
                          tuple(str(f.loc.file) for f in chain))

    def chain(self) -> list[_File]:
        """The tree file and the files it ``extends``, nearest first (empty on a problem)."""
        out: list[_File] = []
        loc = self.loc
        seen: list[Path] = []
        while True:
            top = self.top_level(loc)
            if top is None:
                return []
            out.append(top)
            seen.append(Path(loc.file).resolve())
            if top.extends is None:
                return out
            mark = loc.mark(("extends",))
            path = Path(loc.file).parent / top.extends
            if path.resolve() in seen:
                text = " -> ".join([*(display_path(f.loc.file) for f in out), display_path(path)])
                self.err(mark, f"'extends' makes a cycle: {text}")
                return []
            if len(out) >= MAX_EXTENDS:
                self.err(mark, f"'extends' goes more than {MAX_EXTENDS} files deep")
                return []
            try:
                loc = load_yaml_file(path)
            except YamlFileError as exc:
                self.err(mark, f"extends '{top.extends}': {exc}")
                return []

    def top_level(self, loc: Located) -> _File | None:
        """Check one file's top-level keys; None (reported) when it is not a mapping."""
        data = loc.data
        if not isinstance(data, dict):
            found = "an empty file" if data is None else describe_value(data)
            self.err(loc.mark(()), f"a tree file must be a mapping with a 'root' node, found {found}")
            return None
        for key in data:
            if key not in TOP_KEYS:
                self.err(
                    loc.key_mark((key,)),
                    f"unknown top-level key '{key}'{did_you_mean(str(key), TOP_KEYS)}"
                    f" (allowed: {', '.join(TOP_KEYS)})",
                )
        top = _File(loc)
        description = data.get("description", "")
        if not isinstance(description, str):
            self.err(loc.mark(("description",)),
                     f"'description' must be a string, found {describe_value(description)}")
        else:
            top.description = description
        for key in ("extends", "name"):
            value = data.get(key)
            if key in data and (not isinstance(value, str) or not value.strip()):
                self.err(loc.mark((key,)), f"'{key}' must be a non-empty string, found {describe_value(value)}")
            elif key in data:
                setattr(top, key, value)
        subtrees = data.get("subtrees", {})
        if subtrees is None:
            subtrees = {}
        if not isinstance(subtrees, dict):
            self.err(loc.mark(("subtrees",)),
                     f"'subtrees' must be a mapping of name -> node, found {describe_value(subtrees)}")
            subtrees = {}
        for name in subtrees:
            if not isinstance(name, str):
                self.err(loc.key_mark(("subtrees", name)),
                         f"subtree name must be a string, found {describe_value(name)}")
            top.subtrees.append(str(name))
            top.keys[str(name)] = name
        return top

    def check_replacements(self, chain: list[_File]) -> None:
        """In a file that extends another, an entry of 'subtrees' replaces one of the other's or is used."""
        used = {target for refs in self.refs.values() for target, _ in refs}
        for i, f in enumerate(chain[:-1]):
            below = {n for g in chain[i + 1:] for n in g.subtrees}
            for name in f.subtrees:
                if name not in below and name not in used:
                    base = display_path(chain[i + 1].loc.file)
                    self.err(
                        f.loc.key_mark(("subtrees", f.keys[name])),
                        f"subtree '{name}' replaces none of {base}'s subtrees and nothing uses it"
                        f"{did_you_mean(name, sorted(below))}",
                    )

    def node(self, path: tuple) -> _Plan | None:
        """Validate the node at ``path`` and its children; ``None`` if it is not a mapping."""
        loc = self.loc
        data = _get(loc.data, path)
        mark = loc.mark(path)
        if not isinstance(data, dict):
            self.err(
                mark,
                f"expected a node (a mapping with a 'type'), found {describe_value(data)}",
            )
            return None
        ok = True
        type_name = data.get("type")
        name = data.get("name")
        if "name" in data and (not isinstance(name, str) or not name.strip()):
            self.err(
                loc.mark(path + ("name",)),
                f"node ({type_name if isinstance(type_name, str) else '?'}): "
                f"'name' must be a non-empty string, found {describe_value(name)}",
            )
            name = None
        shown = f"node '{name}'" if name else "node"
        if "type" not in data:
            self.err(
                mark,
                f"{shown}: missing 'type' (a registered node type or '{SUBTREE}';"
                " see `aprebot tree types`)",
            )
            type_name, ok = None, False
        elif not isinstance(type_name, str):
            self.err(
                loc.mark(path + ("type",)),
                f"{shown}: 'type' must be a string, found {describe_value(type_name)}",
            )
            type_name, ok = None, False
        display = name or type_name or "?"
        label = f"node '{display}' ({type_name or '?'})"
        if type_name == SUBTREE:
            return self.subtree_ref(path, data, name, mark)
        info = TreeNodeInfo(type_name or "?", display, mark)
        plan = _Plan(info, path, label, ok=ok)
        child_paths = self.child_paths(path, data, label)
        if type_name is not None:
            self.own_checks(plan, data, type_name, len(child_paths))
        else:
            self.unknown_types = True
        plan.children = [c for c in (self.node(p) for p in child_paths) if c is not None]
        if len(plan.children) != len(child_paths):
            plan.ok = False
        info.children = [c.info for c in plan.children]
        return plan

    def own_checks(self, plan: _Plan, data: dict, type_name: str, n_children: int) -> None:
        """Type, child count and parameters of one node (not its children)."""
        loc, path, label, mark = self.loc, plan.path, plan.label, plan.info.mark
        spec = node_spec(type_name)
        if spec is None:
            options = sorted(set(REGISTRY) | {SUBTREE})
            hint = REPLACED_NODES.get(type_name) or did_you_mean(type_name, options)
            self.err(loc.mark(path + ("type",)), f"unknown node type '{type_name}'{hint}")
            plan.ok = False
            self.unknown_types = True
            return
        plan.spec = spec
        if not spec.accepts_children(n_children):
            self.err(mark, f"{label} takes {spec.child_count_text}, found {n_children}")
            plan.ok = False
        for key in data:
            if key in RESERVED or spec.param(key) is not None:
                continue
            hint = MOVED_PARAMS.get((type_name, key)) or did_you_mean(str(key), spec.param_names) or (
                "" if spec.params else " (it takes no parameters)"
            )
            self.err(loc.key_mark(path + (key,)), f"{label}: unknown parameter '{key}'{hint}")
            plan.ok = False
        for p in spec.params:
            if not self.param(plan, p, data):
                plan.ok = False

    def child_paths(self, path: tuple, data: dict, label: str) -> list[tuple]:
        loc, out = self.loc, []
        if "child" in data and "children" in data:
            self.err(
                loc.key_mark(path + ("children",)),
                f"{label}: give 'child' (one node) or 'children' (a list), not both",
            )
        if "children" in data:
            kids = data["children"]
            if isinstance(kids, list):
                out += [path + ("children", i) for i in range(len(kids))]
            else:
                self.err(
                    loc.mark(path + ("children",)),
                    f"{label}: 'children' must be a list of nodes, found {describe_value(kids)}",
                )
        if "child" in data:
            if isinstance(data["child"], list):
                self.err(
                    loc.mark(path + ("child",)),
                    f"{label}: 'child' must be one node (a mapping); use 'children' for a list",
                )
            else:
                out.append(path + ("child",))
        return out

    def subtree_ref(self, path: tuple, data: dict, name: str | None, mark: Mark) -> _Plan:
        """Validate ``{type: Subtree, tree: NAME}``; the subtree itself is walked separately."""
        loc = self.loc
        target = data.get("tree")
        display = name or (target if isinstance(target, str) else SUBTREE)
        label = f"node '{display}' ({SUBTREE})"
        info = TreeNodeInfo(SUBTREE, display, mark)
        plan = _Plan(info, path, label, rename=bool(name))
        n_children = len(self.child_paths(path, data, label))
        if n_children:
            self.err(
                mark,
                f"{label} takes no children, found {n_children} (its nodes come from 'subtrees')",
            )
            plan.ok = False
        for key in data:
            if key not in SUBTREE_KEYS and key not in ("child", "children"):
                self.err(
                    loc.key_mark(path + (key,)),
                    f"{label}: unknown key '{key}'{did_you_mean(str(key), SUBTREE_KEYS)}"
                    f" (a {SUBTREE} takes 'tree' and 'name')",
                )
                plan.ok = False
        if "tree" not in data:
            self.err(mark, f"{label}: missing 'tree' (the name of an entry under 'subtrees')")
            plan.ok = False
        elif not isinstance(target, str):
            self.err(
                loc.mark(path + ("tree",)),
                f"{label}: 'tree' must be a string, found {describe_value(target)}",
            )
            plan.ok = False
        elif target not in self.subtree_names:
            hint = did_you_mean(target, self.subtree_names) or (
                "" if self.subtree_names else " (this tree has no 'subtrees')"
            )
            self.err(loc.mark(path + ("tree",)), f"unknown subtree '{target}'{hint}")
            plan.ok = False
        else:
            plan.subtree = target
            info.params["tree"] = (target, f"literal at {loc.mark(path + ('tree',))}")
            self.refs.setdefault(self.current, []).append((target, loc.mark(path + ("tree",))))
        return plan

    def param(self, plan: _Plan, p: Param, data: dict) -> bool:
        """Resolve one declared parameter into ``plan.values``; False (reported) on a problem."""
        label, loc = plan.label, self.loc
        where = f"{label}: parameter '{p.name}'"
        if p.name in data:
            raw = data[p.name]
            vmark = loc.mark(plan.path + (p.name,))
            plan.marks[p.name] = vmark
            if isinstance(raw, str) and raw.startswith("$") and not raw.startswith("$$"):
                key = raw[1:]
                if key in RENAMED:
                    self.err(vmark, f"{where}: config key {renamed_text(key)}")
                    return False
                if not key or not self.has(key):
                    hint = did_you_mean(key, self.config_keys()) if key else ""
                    self.err(vmark, f"{where}: unknown config key '{key}'{hint}")
                    return False
                return self.take(
                    plan,
                    p,
                    self.config.get(key),
                    f"config ${key}{self.source(key)}",
                    vmark,
                    f"{where}: config key '{key}'",
                )
            if isinstance(raw, str) and raw.startswith("$$"):
                raw = raw[1:]  # '$$text' is the literal string '$text'
            return self.take(plan, p, raw, f"literal at {vmark}", vmark, where)
        if p.config is not None:
            if self.has(p.config):
                value = self.config.get(p.config)
                return self.take(
                    plan,
                    p,
                    value,
                    f"config {p.config}{self.source(p.config)}",
                    plan.info.mark,
                    f"{where} (from config key '{p.config}')",
                )
            if p.default is REQUIRED:
                self.err(
                    plan.info.mark,
                    f"{label}: missing parameter '{p.name}' ({_param_hint(p)});"
                    f" config key '{p.config}' is not set",
                )
                return False
        elif p.default is REQUIRED:
            self.err(plan.info.mark, f"{label}: missing parameter '{p.name}' ({_param_hint(p)})")
            return False
        try:
            value = p.coerce(p.default)
        except ValueError:
            value = p.default  # e.g. an optional parameter defaulting to None
        plan.values[p.name] = value
        plan.info.params[p.name] = (value, "default")
        return True

    def take(self, plan: _Plan, p: Param, value: Any, source: str, mark: Mark, where: str) -> bool:
        problem = p.check(value)
        if problem:
            self.err(mark, f"{where}: {problem}")
            return False
        value = p.coerce(value)
        plan.values[p.name] = value
        plan.info.params[p.name] = (value, source)
        return True

    # ------------------------------------------------------------------ config access

    def has(self, key: str) -> bool:
        return self.config is not None and bool(self.config.has(key))

    def config_keys(self) -> list[str]:
        return list(self.config.keys()) if self.config is not None else []

    def source(self, key: str) -> str:
        where = self.config.source(key)
        return f", from {where}" if where else ""

    # ------------------------------------------------------------------ whole-tree checks

    def check_cycles(self) -> None:
        """Report every subtree that (through others) includes itself, naming the chain."""
        seen: set[frozenset] = set()

        def visit(name: str, chain: tuple[str, ...]) -> None:
            for target, mark in self.refs.get(name, []):
                if target in chain:
                    cycle = chain[chain.index(target):] + (target,)
                    key = frozenset(cycle)
                    if key not in seen:
                        seen.add(key)
                        text = " -> ".join(cycle)
                        self.err(mark, f"subtree '{target}' includes itself: {text}")
                elif len(chain) < 100:
                    visit(target, chain + (target,))

        for name in self.subtree_names:
            visit(name, (name,))

    def link_info(self, plan: _Plan, stack: tuple[str, ...]) -> None:
        """Give each Subtree reference's info the subtree's root info as its one child."""
        for child in plan.children:
            self.link_info(child, stack)
        target = plan.subtree
        if target is not None and target not in stack:
            sub = self.subplans.get(target)
            if sub is not None:
                self.link_info(sub, stack + (target,))
                plan.info.children = [sub.info]

    def reachable(self, root: _Plan) -> list[_Plan]:
        """Every node definition the root uses, each subtree's nodes once."""
        out: list[_Plan] = []
        used: set[str] = set()

        def walk(plan: _Plan) -> None:
            out.append(plan)
            for c in plan.children:
                walk(c)
            t = plan.subtree
            if t is not None and t not in used and self.subplans.get(t) is not None:
                used.add(t)
                walk(self.subplans[t])

        walk(root)
        return out

    def check_wiring(self, root: _Plan) -> None:
        """Every blackboard key a node reads must be written by some node of the tree."""
        if self.unknown_types:
            return  # an unknown node's writes are unknown: its typo is reported instead
        plans = self.reachable(root)
        written = {k for p in plans if p.spec for k in p.spec.writes}
        for p in plans:
            for key in p.spec.reads if p.spec else ():
                if key not in written:
                    self.err(
                        p.info.mark,
                        f"{p.label} reads '{key}' but no node in this tree writes it",
                    )
        for key in self.outputs:
            if key not in written:
                what = self.outputs[key] if isinstance(self.outputs, dict) else "command"
                self.err(
                    root.info.mark,
                    f"{root.label}: no node in this tree writes '{key}', the {what} the robot reads",
                )
        self.check_concurrent_writes(root)

    def instances(self, root: _Plan) -> list[tuple[_Plan, tuple]]:
        """Every node as it runs (a subtree's nodes once per use), each with its ancestry: the
        ``(node, index of the child taken)`` pairs from the root down."""
        out: list[tuple[_Plan, tuple]] = []

        def walk(plan: _Plan, chain: tuple, stack: tuple[str, ...]) -> None:
            if plan.subtree is not None:
                sub = self.subplans.get(plan.subtree)
                if sub is not None and plan.subtree not in stack:
                    walk(sub, chain + ((plan, 0),), stack + (plan.subtree,))
                return
            out.append((plan, chain))
            for i, child in enumerate(plan.children):
                walk(child, chain + ((plan, i),), stack)

        walk(root, (), ())
        return out

    def check_concurrent_writes(self, root: _Plan) -> None:
        """Refuse two writers of one key that can run in the same tick.

        Two nodes can both run in one tick unless their lowest common ancestor is a Selector
        (they are then alternatives: the first that succeeds or runs wins, and its write is the
        last). Under a Parallel or a Sequence both run and one silently overwrites the other. A
        decorator that rewrites what a node below it wrote is a filter, not a second writer.
        """
        writers: dict[str, list[tuple[_Plan, tuple]]] = {}
        for plan, chain in self.instances(root):
            for key in plan.spec.writes if plan.spec else ():
                writers.setdefault(key, []).append((plan, chain))
        for key, found in writers.items():
            for j in range(1, len(found)):
                b, chain_b = found[j]
                for a, chain_a in found[:j]:
                    lca = _diverging_ancestor(chain_a, chain_b)
                    if lca is None or (lca.spec and issubclass(lca.spec.cls, py_trees.composites.Selector)):
                        continue
                    if a is b:
                        self.err(
                            b.info.mark,
                            f"{b.label} writes '{key}' twice in one tick: it is in a subtree used twice"
                            f" under {lca.label}, whose children all run (only alternatives under a"
                            " Selector may write the same key)",
                        )
                    else:
                        self.err(
                            b.info.mark,
                            f"{b.label} and {a.label} at {a.info.mark} both write '{key}' and can run"
                            f" in the same tick under {lca.label} (only alternatives under a Selector"
                            " may write the same key)",
                        )
                    break  # one report per writer and key

    # ------------------------------------------------------------------ building

    def build(self, plan: _Plan, stack: tuple[str, ...]) -> py_trees.behaviour.Behaviour | None:
        """Construct the py_trees node (fresh per use of a subtree); None where it cannot be."""
        if plan.info.type_name == SUBTREE:
            target = plan.subtree
            sub = self.subplans.get(target) if target else None
            if sub is None or target in stack:
                return None
            node = self.build(sub, stack + (target,))
            if node is not None and plan.rename:
                node.name = plan.info.name
            return node
        kids = [self.build(c, stack) for c in plan.children]
        if not plan.ok or plan.spec is None or any(k is None for k in kids):
            return None
        try:
            return plan.spec.cls(
                name=plan.info.name,
                params=dict(plan.values),
                ctx=self.ctx,
                children=kids,
            )
        except NodeParamError as exc:
            mark = plan.marks.get(exc.param, plan.info.mark)
            self.err(mark, f"{plan.label}: parameter '{exc.param}': {exc.message}")
        except Exception as exc:  # a constructor's refusal becomes a load error, not a crash
            self.err(plan.info.mark, f"{plan.label}: cannot build: {type(exc).__name__}: {exc}")
        return None


def _diverging_ancestor(chain_a: tuple, chain_b: tuple) -> _Plan | None:
    """The node under which two ancestries part (their lowest common ancestor), or None when one
    node is an ancestor of the other."""
    for (pa, ia), (pb, ib) in zip(chain_a, chain_b):
        if pa is not pb:
            return None  # cannot happen for two chains from one root
        if ia != ib:
            return pa
    return None


def _get(data: Any, path: tuple) -> Any:
    for key in path:
        data = data[key]
    return data
