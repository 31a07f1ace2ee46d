"""``aprebot tree export --groot FILE.xml``: a tree as BehaviorTree.CPP v4 XML, which Groot2 opens.

The structure is the loaded tree's, node for node, under each node's readable name. Control
nodes map to BehaviorTree.CPP's own (``Sequence``, ``Selector`` → ``Fallback``, ``Parallel``);
every APREBot node type is declared in ``<TreeNodesModel>`` as an ``Action`` (leaf),
``Decorator`` or ``Control`` with its ports: each parameter an ``input_port`` (its type, default
and unit in the description) set on the node to the value the tree resolved, each blackboard key
it reads an ``input_port``, each it writes an ``output_port`` (one it reads and rewrites, as a
filtering decorator does, an ``inout_port``), remapped to the blackboard
entry ``{key}`` (port names are the keys with ``/`` → ``_``, as BehaviorTree.CPP allows letters,
digits and ``_`` only). A ``Subtree`` becomes a ``<SubTree ID=...>`` with its own
``<BehaviorTree>``. The XML is for viewing and editing the layout in Groot2; APREBot runs the
YAML (a Groot2 edit does not flow back).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

from aprebot.decision.tree.loader import SUBTREE, LoadedTree, TreeNodeInfo
from aprebot.decision.tree.registry import REGISTRY

__all__ = ["to_groot_xml", "BUILTIN"]

#: APREBot's control nodes → BehaviorTree.CPP's built-ins (their parameters do not map one to one:
#: they are kept as attributes with the ``_aprebot_`` prefix, which Groot2 shows and ignores)
BUILTIN = {"Sequence": "Sequence", "Selector": "Fallback", "Parallel": "Parallel"}
_MODEL_TAG = {"leaf": "Action", "decorator": "Decorator", "composite": "Control"}
_PY_TYPE = {bool: "bool", int: "int", float: "double", str: "std::string"}


def _port(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", key)


def _text(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ";".join(_text(v) for v in value)
    return "" if value is None else str(value)


def to_groot_xml(loaded: LoadedTree, main_id: str | None = None) -> str:
    """The BehaviorTree.CPP v4 XML of ``loaded`` (a string, UTF-8, indented)."""
    main_id = _port(main_id or loaded.info.name or "APREBot")
    root = ET.Element("root", BTCPP_format="4", main_tree_to_execute=main_id)
    trees: list[tuple[str, TreeNodeInfo]] = [(main_id, loaded.info)]
    used: set[str] = set()
    done: set[str] = set()
    while trees:
        tid, info = trees.pop(0)
        if tid in done:
            continue
        done.add(tid)
        bt = ET.SubElement(root, "BehaviorTree", ID=tid)
        if loaded.description and tid == main_id:
            ET.SubElement(bt, "Metadata").append(ET.Element("item", key="description", value=loaded.description))
        _node(bt, info, trees, used)
    model = ET.SubElement(root, "TreeNodesModel")
    for type_name in sorted(used):
        spec = REGISTRY[type_name]
        el = ET.SubElement(model, _MODEL_TAG[spec.kind], ID=type_name)
        if spec.description:
            el.set("description", spec.description)
        for p in spec.params:
            port = ET.SubElement(el, "input_port", name=_port(p.name), type=_PY_TYPE.get(p.type, "std::string"))
            if not _required(p):
                port.set("default", _text(p.default))
            unit = f" [{p.unit}]" if p.unit and p.unit != "-" else ""
            port.text = (p.description or p.name) + unit
        for key in dict.fromkeys(spec.reads + spec.writes):  # a filter reads and rewrites a key: one inout_port
            tag = "inout_port" if key in spec.reads and key in spec.writes else (
                "input_port" if key in spec.reads else "output_port")
            ET.SubElement(el, tag, name=_port(key), default="{" + key + "}").text = f"blackboard {key}"
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def _required(p) -> bool:
    from aprebot.config.params import REQUIRED

    return p.default is REQUIRED


def _node(parent: ET.Element, info: TreeNodeInfo, trees: list, used: set) -> None:
    if info.type_name == SUBTREE:
        sid = _port(info.name)
        ET.SubElement(parent, "SubTree", ID=sid, name=info.name)
        for child in info.children:  # the subtree's root, described in its own BehaviorTree
            trees.append((sid, child))
        return
    builtin = BUILTIN.get(info.type_name)
    el = ET.SubElement(parent, builtin or info.type_name, name=info.name)
    if builtin is None:
        used.add(info.type_name)
        spec = REGISTRY[info.type_name]
        for key in dict.fromkeys(spec.reads + spec.writes):
            el.set(_port(key), "{" + key + "}")
    for key, (value, _source) in info.params.items():
        el.set(_port(key) if builtin is None else f"_aprebot_{_port(key)}", _text(value))
    if builtin == "Parallel":  # BehaviorTree.CPP's Parallel needs its thresholds
        n = len(info.children)
        policy = info.params.get("policy", ("all", ""))[0]
        el.set("success_count", str(n if policy == "all" else 1))
        el.set("failure_count", "1")
    for child in info.children:
        _node(el, child, trees, used)
