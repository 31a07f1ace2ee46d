"""The node registry: every node type a tree file may name, with its declared parameters.

Each node class declares, as class attributes,

- ``KIND``: ``"leaf"``, ``"decorator"`` (exactly one child) or ``"composite"`` (one or more);
- ``PARAMS``: a tuple of :class:`aprebot.config.params.Param` (type, default, unit, range, text);
- ``READS`` / ``WRITES``: the blackboard keys (``aprebot.core.keys``) it reads and writes;
- a docstring whose first line describes it.

Those declarations drive load-time validation, ``aprebot tree show`` and the docs. A class is
built with ``cls(name=..., params=..., ctx=..., children=[...])`` (see :class:`BuildContext`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from aprebot.config.params import Param

__all__ = ["NodeSpec", "BuildContext", "NodeParamError", "register", "REGISTRY", "node_spec"]


class NodeParamError(Exception):
    """Raised by a node constructor to refuse a parameter value (the loader reports it at its mark)."""

    def __init__(self, param: str, message: str):
        self.param = param
        self.message = message
        super().__init__(f"parameter '{param}': {message}")

KINDS = ("leaf", "decorator", "composite")


@dataclass(frozen=True)
class NodeSpec:
    """What the registry knows of a node type."""

    type_name: str
    cls: type
    kind: str
    params: tuple[Param, ...]
    description: str
    reads: tuple[str, ...]
    writes: tuple[str, ...]

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.params)

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)

    @property
    def child_count_text(self) -> str:
        return {"leaf": "no children", "decorator": "exactly one child", "composite": "one or more children"}[
            self.kind
        ]

    def accepts_children(self, n: int) -> bool:
        if self.kind == "leaf":
            return n == 0
        if self.kind == "decorator":
            return n == 1
        return n >= 1


@dataclass
class BuildContext:
    """What node constructors may use: the validated config and injected services.

    ``config`` is an :class:`aprebot.config.Config`; ``reflex_policies`` maps policy names to
    factories ``f(config) -> ReflexPolicy``; ``perception`` returns the latest
    :class:`aprebot.core.messages.Perception` (read by the ``ReadPerception`` adapter, which also
    publishes the frame's own time ``t`` s as ``keys.TIME``: that is the tree's injected clock,
    and no node reads the wall clock);
    ``namespace`` sandboxes this tree's blackboard keys, so several controllers can coexist.
    """

    config: Any
    reflex_policies: dict[str, Callable[[Any], Any]] = field(default_factory=dict)
    perception: Callable[[], Any] | None = None
    namespace: str = "/aprebot"


REGISTRY: dict[str, NodeSpec] = {}


def register(cls: type | None = None, *, type_name: str | None = None):
    """Class decorator adding a node type to :data:`REGISTRY` under its class name (or ``type_name``)."""

    def wrap(c: type) -> type:
        name = type_name or c.__name__
        kind = getattr(c, "KIND", None)
        if kind not in KINDS:
            raise TypeError(f"{c.__name__}.KIND must be one of {KINDS}, found {kind!r}")
        doc = (c.__doc__ or "").strip().splitlines()
        if name in REGISTRY and REGISTRY[name].cls is not c:
            raise TypeError(f"node type '{name}' registered twice ({REGISTRY[name].cls} and {c})")
        REGISTRY[name] = NodeSpec(
            type_name=name,
            cls=c,
            kind=kind,
            params=tuple(getattr(c, "PARAMS", ())),
            description=doc[0] if doc else "",
            reads=tuple(getattr(c, "READS", ())),
            writes=tuple(getattr(c, "WRITES", ())),
        )
        return c

    return wrap(cls) if cls is not None else wrap


def node_spec(type_name: str) -> NodeSpec | None:
    """The spec of a registered type (the built-in ones register when
    :mod:`aprebot.decision.tree.nodes` is imported, as the loader does)."""
    return REGISTRY.get(type_name)
