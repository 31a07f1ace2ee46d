"""The behaviour tree: node registry, YAML loader and text display."""

from aprebot.decision.tree.loader import (
    LoadedTree,
    NodeParamError,
    TreeError,
    TreeNodeInfo,
    check_tree,
    load_tree,
)

__all__ = ["LoadedTree", "NodeParamError", "TreeError", "TreeNodeInfo", "check_tree", "load_tree"]
