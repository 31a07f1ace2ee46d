"""Controllers by name (``--method``): APREBot's behaviour tree and the paper's baselines.

A method is a pair (perception source, controller) the mission loop runs: the source turns the
robot's frames into a :class:`~aprebot.core.messages.Perception`, the controller's
``step(frame) -> Decision`` turns that into the command. ``--method`` picks the controller,
``--perception`` its input where the method takes one:

- ``aprebot`` (default): the tree file (``--tree``) over the perception mode ``--perception``
  (``lidar+camera`` by default; ``privileged`` makes it the oracle upper bound);
- ``raycast``, ``fapp``, ``omni``: the baselines of the paper's Table I (Sec. V-A). Each sees only
  what its own paper says it sees — the raw MID-360 frames and the odometry, never the camera —
  so their perception is fixed (``--perception`` is refused unless it names that input).

Baselines register with :func:`register_method`; importing this package registers them all
(their modules import only numpy, scipy, filterpy and onnxruntime: the runtime's own).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

__all__ = ["MethodError", "MethodInfo", "METHODS", "DEFAULT_METHOD", "register_method", "available_methods",
           "check_method", "method_perception", "build_method"]

#: The method ``aprebot run``/``eval`` use when ``--method`` is not given.
DEFAULT_METHOD = "aprebot"
#: The perception mode of APREBot when ``--perception`` is not given (Alg. 1 + 2).
DEFAULT_PERCEPTION = "lidar+camera"
#: The fixed input of the LiDAR-only baselines (what ``--perception`` may name for them).
RAW_LIDAR = "lidar-raw"


class MethodError(ValueError):
    """An unknown method, or a perception mode the method does not take."""


@dataclass(frozen=True)
class MethodInfo:
    """``factory(config, rig) -> source`` builds a baseline: one object that is both the
    perception source (``update``) and the controller (``step``). ``perception`` is its fixed
    input (None: the method takes ``--perception``, as APREBot's tree does)."""

    name: str
    description: str
    factory: Callable | None
    perception: str | None
    #: ``fingerprint(config) -> str`` of what the method loads besides the config (a learned
    #: method's model file), so a campaign made with another model is not resumed as this one
    fingerprint: Callable | None = None


METHODS: dict[str, MethodInfo] = {
    DEFAULT_METHOD: MethodInfo(DEFAULT_METHOD, "APREBot's behaviour tree (--tree) over --perception (default "
                               f"{DEFAULT_PERCEPTION}; privileged: the oracle upper bound)", None, None),
}

#: Modules whose import registers a baseline (loaded on first use: config loading stays light).
_BASELINE_MODULES = ("aprebot.methods.raycast", "aprebot.methods.fapp", "aprebot.methods.omni")
_loaded = False


def register_method(name: str, description: str, *, perception: str = RAW_LIDAR, fingerprint=None):
    """Register ``factory(config, rig)`` as baseline ``name`` reading ``perception``
    (``fingerprint``: see :class:`MethodInfo`)."""
    def deco(factory):
        METHODS[name] = MethodInfo(name, description, factory, perception, fingerprint)
        return factory
    return deco


def _load() -> None:
    global _loaded
    if _loaded:
        return
    for mod in _BASELINE_MODULES:
        try:
            importlib.import_module(mod)
        except ModuleNotFoundError as exc:
            if exc.name != mod:  # the module exists but needs something missing: say so
                raise
    _loaded = True


def available_methods() -> dict[str, str]:
    """{method name: description}: APREBot's tree, then the baselines in :data:`_BASELINE_MODULES`
    order, then any other registered method, whatever order their modules were imported in."""
    _load()

    def rank(m: MethodInfo) -> tuple[int, str]:
        module = getattr(m.factory, "__module__", "") if m.factory is not None else ""
        base = next((i for i, b in enumerate(_BASELINE_MODULES) if module.startswith(b)), len(_BASELINE_MODULES))
        return (-1 if m.factory is None else base, m.name)

    return {m.name: m.description for m in sorted(METHODS.values(), key=rank)}


def check_method(name: str) -> MethodInfo:
    """The method's :class:`MethodInfo`; :class:`MethodError` listing the methods when unknown."""
    _load()
    if name not in METHODS:
        raise MethodError(f"unknown method {name!r}; available: {', '.join(sorted(METHODS))}")
    return METHODS[name]


def method_perception(name: str, perception: str | None) -> str:
    """The perception mode (or fixed input) method ``name`` runs on, given ``--perception``
    (None: not given). A baseline refuses any input but its own, naming it."""
    info = check_method(name)
    if info.perception is None:
        return perception or DEFAULT_PERCEPTION
    if perception not in (None, info.perception):
        raise MethodError(f"--method {name} reads {info.perception} only (its paper's input); "
                          f"--perception {perception} is for --method {DEFAULT_METHOD}")
    return info.perception


def build_method(name: str, config, rig, *, perception: str | None = None, tree=None, oracle=None):
    """``(source, controller)`` of method ``name`` for one mission: for ``aprebot`` the
    perception mode (``oracle`` reaches only an oracle mode) and a
    :class:`~aprebot.decision.controller.Controller` on ``tree``; for a baseline the one object
    that is both."""
    info = check_method(name)
    mode = method_perception(name, perception)
    if info.factory is None:
        from aprebot.decision.controller import Controller
        from aprebot.perception.modes import build_perception

        if tree is None:
            raise MethodError(f"--method {name} needs a tree file")
        return build_perception(mode, config, rig, oracle=oracle), Controller(tree, config)
    source = info.factory(config, rig)
    return source, source
