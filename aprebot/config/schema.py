"""The config schema: sections of declared parameters, registered by the packages that own them.

Each package of the runtime (and each installed wing, such as the simulator) declares its
sections in a ``settings`` module with :func:`register_section`, and names that module under the
``aprebot.config`` entry-point group of its distribution. :func:`discover` imports them all the
first time :mod:`aprebot.config` is imported. A wing's settings module names the extra it needs
(``EXTRA = "sim"`` in ``aprebot_sim.settings``): while that extra is not installed the wing's parameters are
*dormant*: an overlay may still set them (they are checked, so a typo is caught) but they are
left out of the effective config, and their defaults file is not needed.

Every parameter belongs to one defaults file in ``config/`` (``default.yaml`` for the runtime,
``sim.yaml`` for the simulator), which must hold a value for it. A section may be spread over
two files (``mission``: the runtime's stale-odometry limit, the simulator's scoring settings).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import operator
import re
from dataclasses import dataclass, field
from typing import Sequence

from aprebot.config.extras import missing_requirements
from aprebot.config.params import Param, did_you_mean

__all__ = [
    "SCHEMA",
    "CONSTRAINTS",
    "DEFAULTS_FILE",
    "Section",
    "register_section",
    "register_constraints",
    "register_renamed",
    "RENAMED",
    "MOVED_KEYS",
    "unknown_key_text",
    "float_param",
    "int_param",
    "vec3_param",
    "discover",
    "dormant_keys",
    "defaults_files",
    "flat_schema",
    "config_param",
]

#: The runtime's defaults file (in ``config/``).
DEFAULTS_FILE = "default.yaml"

#: Entry-point group naming the modules that declare config sections.
ENTRY_POINT_GROUP = "aprebot.config"


@dataclass(frozen=True)
class Section:
    """A named group of parameters; ``params`` maps key name to :class:`Param` in file order,
    ``files`` each key to the defaults file that holds its value, ``notes`` the description of
    the part of the section each defaults file holds (when a section spans two files)."""

    name: str
    description: str
    params: dict[str, Param]
    files: dict[str, str] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)

    def keys_in(self, defaults: str) -> list[str]:
        """The keys whose default value lives in the file ``defaults``."""
        return [k for k in self.params if self.files.get(k, DEFAULTS_FILE) == defaults]


SCHEMA: dict[str, Section] = {}

_OPS = {"<": operator.lt, "<=": operator.le}

#: Cross-field constraints ``(a, op, b)`` meaning ``a op b``, checked after all layers (a
#: constraint on a key that is not in the schema, or is dormant, is skipped).
CONSTRAINTS: list[tuple[str, str, str]] = []

#: Renamed keys, old dotted key to new dotted key: a file or ``--set`` naming the old key is
#: refused with an error naming the new one (see :func:`register_renamed`).
RENAMED: dict[str, str] = {}

#: Keys that moved to another section: the old name's error names the new one.
MOVED_KEYS = {
    **{f"go2.{k}": f"envelope.{k}" for k in ("max_vx_forward_m_s", "max_vx_backward_m_s", "max_vy_m_s",
                                             "max_yaw_rate_rad_s", "max_yaw_accel_rad_s2")},
    "go2.max_accel_m_s2": "envelope.max_accel_x_m_s2 and envelope.max_accel_y_m_s2",
    "locomotion.max_command": "envelope.max_vx_forward_m_s, max_vy_m_s and max_yaw_rate_rad_s",
    "locomotion.min_vx_m_s": "envelope.max_vx_backward_m_s (a positive speed)",
    "locomotion.slew_per_tick": "envelope.max_accel_x_m_s2, max_accel_y_m_s2 and max_yaw_accel_rad_s2 (per second)",
}


def renamed_text(dotted: str) -> str:
    """The error text for a renamed key: ``old was renamed: use new``."""
    return f"{dotted} was renamed: use {RENAMED[dotted]}"


def unknown_key_text(dotted: str, keys: Sequence[str]) -> str:
    """The error text for a key that is not declared: its new name when it was renamed or moved,
    else a did-you-mean among ``keys``."""
    if dotted in RENAMED:
        return renamed_text(dotted)
    if dotted in MOVED_KEYS:
        return (f"unknown key '{dotted}': it moved to {MOVED_KEYS[dotted]} (one speed envelope for the simulator "
                "and the robot)")
    return f"unknown key '{dotted}'{did_you_mean(dotted, list(keys))}"


_RESERVED = {"get", "has", "param", "source", "keys", "sections", "to_dict", "with_sets"}

_DORMANT: set[str] = set()


def register_section(name: str, description: str, params: Sequence[Param], *,
                     defaults: str = DEFAULTS_FILE) -> None:
    """Add a section to :data:`SCHEMA`, its default values held by ``config/<defaults>``.

    Re-registering identical parameters is a no-op; registering new keys under an existing name
    extends that section (``description`` then describes the added part); redeclaring a key
    differently raises ``ValueError``. Names must be identifiers and not clash with
    :class:`aprebot.config.Config` methods; every parameter needs a valid default (it is what
    ``render_defaults`` writes).
    """
    if not name.isidentifier() or name.startswith("_") or name in _RESERVED:
        raise ValueError(f"section name {name!r} must be an identifier not in {sorted(_RESERVED)}")
    if not re.fullmatch(r"[\w.-]+\.yaml", defaults):
        raise ValueError(f"section {name!r}: defaults file {defaults!r} must be a plain NAME.yaml")
    table: dict[str, Param] = {}
    for p in params:
        if not p.name.isidentifier() or p.name.startswith("_"):
            raise ValueError(f"{name}.{p.name}: key names must be identifiers")
        if p.name in table:
            raise ValueError(f"{name}.{p.name}: declared twice")
        if f"{name}.{p.name}" in RENAMED:
            raise ValueError(f"{name}.{p.name}: was renamed to {RENAMED[f'{name}.{p.name}']}; it cannot be declared")
        problem = p.check(p.default)
        if problem:
            raise ValueError(f"{name}.{p.name}: default {problem}")
        table[p.name] = p
    old = SCHEMA.get(name)
    if old is None:
        SCHEMA[name] = Section(name, description, table, {k: defaults for k in table}, {defaults: description})
        return
    same = [k for k in table if k in old.params]
    if same:
        if len(same) == len(table) and old.notes.get(defaults) == description and all(
                old.params[k] == table[k] and old.files.get(k) == defaults for k in same):
            return
        raise ValueError(f"section '{name}' is already registered with different parameters")
    notes = dict(old.notes)
    notes.setdefault(defaults, description)
    SCHEMA[name] = Section(name, old.description, {**old.params, **table},
                           {**old.files, **{k: defaults for k in table}}, notes)


def register_constraints(*constraints: tuple[str, str, str]) -> None:
    """Add cross-field constraints ``(a, "<" | "<=", b)`` between dotted keys."""
    for a, op, b in constraints:
        if op not in _OPS:
            raise ValueError(f"constraint {a} {op} {b}: the operator must be '<' or '<='")
        if (a, op, b) not in CONSTRAINTS:
            CONSTRAINTS.append((a, op, b))


def register_renamed(old: str, new: str) -> None:
    """Record that the dotted key ``old`` is now ``new``: a config file, ``--set`` or
    :meth:`aprebot.config.Config.get` naming ``old`` is refused with ``old was renamed: use new``.

    Registering the same pair again is a no-op; ``old`` must not be a declared key, and may not be
    renamed to two different keys (``ValueError``).
    """
    for key in (old, new):
        parts = key.split(".")
        if len(parts) != 2 or not all(p.isidentifier() for p in parts):
            raise ValueError(f"renamed key {key!r} must be a dotted section.key")
    if old == new:
        raise ValueError(f"{old}: renamed to itself")
    if RENAMED.get(old, new) != new:
        raise ValueError(f"{old}: already renamed to {RENAMED[old]}, not {new}")
    section, key = old.split(".")
    if section in SCHEMA and key in SCHEMA[section].params:
        raise ValueError(f"{old}: is a declared key; remove its declaration to rename it to {new}")
    RENAMED[old] = new


def float_param(name, default, unit, description, lo=None, hi=None, lo_open=False, hi_open=False) -> Param:
    """A float parameter in ``[lo, hi]`` (either bound open or absent)."""
    return Param(name, float, default, unit, description, lo, hi, lo_open, hi_open)


def int_param(name, default, unit, description, lo=None, hi=None) -> Param:
    """An int parameter in ``[lo, hi]``."""
    return Param(name, int, default, unit, description, lo, hi)


def vec3_param(name, default, unit, description) -> Param:
    """A list of three floats (an x, y, z or roll, pitch, yaw triple)."""
    return Param(name, list, list(default), unit, description, item_type=float, length=3)


def flat_schema() -> dict[str, Param]:
    """Every declared parameter by dotted key, in schema order."""
    return {f"{s.name}.{k}": p for s in SCHEMA.values() for k, p in s.params.items()}


def dormant_keys() -> frozenset[str]:
    """Dotted keys declared by a wing whose extra is not installed (accepted, not loaded)."""
    return frozenset(_DORMANT)


def defaults_files() -> list[str]:
    """The defaults files the active parameters live in, ``default.yaml`` first."""
    out = [DEFAULTS_FILE]
    for s in SCHEMA.values():
        for k, f in s.files.items():
            if f not in out and f"{s.name}.{k}" not in _DORMANT:
                out.append(f)
    return out


_DISCOVERED = False


def config_param(key: str, name: str | None = None, **changes) -> Param:
    """A tree node's parameter declared as the config key ``key`` (``section.key``) is: its type,
    unit, bounds and description, named ``name`` (the key's name by default), defaulting to the
    key (``config=key``); ``changes`` replace fields (a node's own description)."""
    import dataclasses

    from aprebot.config.params import REQUIRED

    discover()
    section, _, k = key.partition(".")
    return dataclasses.replace(SCHEMA[section].params[k], name=name or k, default=REQUIRED, config=key, **changes)


def discover() -> None:
    """Import every installed ``aprebot.config`` entry point once, in the order its distribution
    lists them, registering their sections; a wing whose extra is missing registers dormant keys.

    Raises ``RuntimeError`` when no entry point is installed at all (the package was not
    installed: ``pip install -e .``).
    """
    global _DISCOVERED
    if _DISCOVERED:
        return
    eps = [ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)]
    if not eps:
        raise RuntimeError("no config sections are installed (entry points 'aprebot.config'): install the "
                           "package with `pip install -e .` (or `make install`)")
    _DISCOVERED = True
    seen = set()
    for ep in eps:
        if ep.value in seen:
            continue  # the same distribution visible twice on sys.path
        seen.add(ep.value)
        before = set(flat_schema())
        name = ep.value.partition(":")[0].strip()
        try:
            module = importlib.import_module(name)
        except ImportError as exc:
            dist = ep.dist.metadata["Name"] if ep.dist is not None else "?"
            raise RuntimeError(f"the config sections of '{ep.name}' ({name}, declared by the installed {dist}) cannot "
                               f"be imported: {exc}; if the code changed since it was installed, reinstall it "
                               f"(`make install` or `pip install -e .`)") from exc
        extra = getattr(module, "EXTRA", None)
        if extra and (ep.dist is None or missing_requirements(extra, ep.dist)):
            _DORMANT.update(set(flat_schema()) - before)
