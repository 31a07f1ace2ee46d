"""Readable text renderings of a loaded tree (``aprebot tree show``) and of the node types.

Nodes are shown by their readable names (the file's ``name`` or the type name), never by
py_trees ids; each parameter shows its value, unit and where the value came from.
"""

from __future__ import annotations

from typing import Any

from aprebot.config.params import REQUIRED, Param, describe_value
from aprebot.decision.tree.loader import SUBTREE, LoadedTree, TreeNodeInfo
from aprebot.decision.tree.registry import REGISTRY, KINDS, node_spec

__all__ = ["render_tree", "render_info", "render_types", "format_value"]


def format_value(value: Any) -> str:
    """YAML-like rendering: true/false, null, 0.5, 'text', [1.0, 2.0]."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {format_value(v)}" for k, v in value.items()) + "}"
    return describe_value(value)


def render_tree(loaded: LoadedTree) -> str:
    """The tree as box-drawn text: description, then one line per node and one per parameter."""
    head = [f"{loaded.path}"]
    if loaded.description:
        head.append(loaded.description)
    return "\n".join(head + [""] + render_info(loaded.info)) + "\n"


def render_info(info: TreeNodeInfo) -> list[str]:
    """Lines for a node description (see :func:`render_tree`)."""
    lines: list[str] = []
    _render(info, "", "", lines)
    return lines


def _unit(type_name: str, param: str) -> str:
    spec = REGISTRY.get(type_name)
    p = spec.param(param) if spec else None
    return p.unit if p is not None and p.unit and p.unit != "-" else ""


def _render(info: TreeNodeInfo, first: str, rest: str, lines: list[str]) -> None:
    """``first`` prefixes the node's own line, ``rest`` the lines under it."""
    lines.append(f"{first}{info.name} [{info.type_name}]")
    bar = "│   " if info.children else "    "
    params = [(k, v) for k, v in info.params.items()]
    width = max((len(k) for k, _ in params), default=0)
    for key, (value, source) in params:
        unit = "" if info.type_name == SUBTREE else _unit(info.type_name, key)
        text = format_value(value) + (f" {unit}" if unit else "")
        lines.append(f"{rest}{bar}  {key.ljust(width)} = {text}  ({source})")
    for i, child in enumerate(info.children):
        last = i == len(info.children) - 1
        _render(child, rest + ("└── " if last else "├── "), rest + ("    " if last else "│   "), lines)


def _param_line(p: Param) -> str:
    if p.config is not None:
        default = f"config {p.config}" + (
            f", else {_default_text(p)}" if p.default is not REQUIRED else ""
        )
    else:
        default = "required" if p.default is REQUIRED else _default_text(p)
    unit = f" [{p.unit}]" if p.unit and p.unit != "-" else ""
    desc = f" - {p.description}" if p.description else ""
    return f"    {p.name}{unit}: {p.expected()}; {default}{desc}"


def _default_text(p: Param) -> str:
    return f"default {format_value(p.default)}"


def render_types() -> str:
    """Every registered node type with its kind, text, parameters and blackboard keys."""
    lines: list[str] = []
    order = {k: i for i, k in enumerate(KINDS)}
    for spec in sorted(REGISTRY.values(), key=lambda s: (order[s.kind], s.type_name)):
        lines.append(f"{spec.type_name}  ({spec.kind}: {spec.child_count_text})")
        if spec.description:
            lines.append(f"    {spec.description}")
        if spec.reads:
            lines.append(f"    reads: {', '.join(spec.reads)}")
        if spec.writes:
            lines.append(f"    writes: {', '.join(spec.writes)}")
        lines += [_param_line(p) for p in spec.params] or ["    (no parameters)"]
        lines.append("")
    lines.append(f"{SUBTREE}  (reference: no children)")
    lines.append("    Insert a fresh copy of an entry of the file's 'subtrees' (or, in a file that")
    lines.append("    'extends' another, of that file's, unless this file replaces it).")
    lines.append("    tree: the subtree's name")
    return "\n".join(lines) + "\n"
