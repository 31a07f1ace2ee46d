"""Declared ports of APREBot's tree nodes: parameters, blackboard reads and writes, orderings.

Every node class declares ``PARAMS`` (:class:`aprebot.config.params.Param`), ``READS`` and
``WRITES`` (keys of :mod:`aprebot.core.keys`) and ``ORDER`` statically; the loader checks a tree
file against them and ``aprebot tree types`` prints them.
"""

from __future__ import annotations

import py_trees

from aprebot.config.params import REQUIRED, Param
from aprebot.decision.tree.registry import NodeParamError

__all__ = ["Ports"]


_STORAGE = py_trees.blackboard.Blackboard.storage


class Ports:
    """Declared ports for APREBot's leaves and decorators (mixed into a py_trees Behaviour).

    ``attach_ports`` gives the node its resolved params, context and a blackboard client that
    registers the declared keys and access, so py_trees' blackboard displays (e.g.
    ``py_trees.display.unicode_blackboard``) list each key with its readers and writers. Per-tick
    ``read``/``write`` go straight to the absolute keys in the blackboard's storage, and only to
    declared ones (another key raises KeyError), without the client's per-access overhead: so
    py_trees' activity stream does *not* see this traffic (the controller's decision log and
    ``aprebot tree replay`` are the record of what each tick read and wrote).
    """

    PARAMS: tuple[Param, ...] = ()
    #: Orderings between parameters, ``(a, "<" | "<=", b)``, refused at load time when broken.
    ORDER: tuple[tuple[str, str, str], ...] = ()
    READS: tuple[str, ...] = ()
    WRITES: tuple[str, ...] = ()
    LABEL: str | None = None

    def attach_ports(self, params, ctx) -> None:
        # the loader gives every parameter; a node built by hand (a test) gets the ones it leaves
        # out from their config key, else their declared default
        missing = [p for p in self.PARAMS if p.name not in params and (p.config or p.default is not REQUIRED)]
        if missing:
            params = {**{p.name: ctx.config.get(p.config) if p.config else p.default for p in missing}, **params}
        for a, op, b in self.ORDER:
            va, vb = params[a], params[b]
            if op == "<" and not va < vb:
                raise NodeParamError(b, f"{b} ({vb}) must exceed {a} ({va})")
            if op == "<=" and not va <= vb:
                raise NodeParamError(a, f"{a} ({va}) must not exceed {b} ({vb})")
        self.params = dict(params)
        self.ctx = ctx
        self.engaged = False
        self.bb = self.attach_blackboard_client(name=self.name, namespace=ctx.namespace)
        for key in self.READS:
            self.bb.register_key(key, access=py_trees.common.Access.READ)
        for key in self.WRITES:
            self.bb.register_key(key, access=py_trees.common.Access.WRITE)
        ns = ctx.namespace.rstrip("/")
        self._reads = {k: f"{ns}/{k}" for k in (*self.READS, *self.WRITES)}
        self._writes = {k: f"{ns}/{k}" for k in self.WRITES}

    def read(self, key: str):
        return _STORAGE[self._reads[key]]

    def write(self, key: str, value) -> None:
        _STORAGE[self._writes[key]] = value
