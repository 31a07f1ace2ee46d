"""Rendering configurations as commented YAML: the effective config, and the defaults files.

``config/default.yaml``, ``config/sim.yaml`` and ``config/train.yaml`` are generated from the schema by
:func:`render_defaults` (a test keeps them equal); ``python -m aprebot.config`` rewrites them.
"""

from __future__ import annotations

from typing import Any

import yaml

from aprebot.config.loader import Config
from aprebot.config.schema import DEFAULTS_FILE, SCHEMA, Section, discover

__all__ = ["render_config", "render_defaults"]


def _scalar(value: Any) -> str:
    """One value as YAML flow text that reads back to the same value."""
    if isinstance(value, tuple):
        value = list(value)
    text = yaml.safe_dump(value, default_flow_style=True, allow_unicode=True, width=10_000)
    return text.removesuffix("\n").removesuffix("\n...").strip()


_COMMENT_COLUMN = 41  #: where the comments of a rendered config start


def _render(rows_by_section: list[tuple[Section, list[tuple[str, str]]]], header: list[str]) -> str:
    lines = list(header)
    # comments line up in one column, except after the rare key whose value is too long for it
    width = max((len(kv) for _, rows in rows_by_section for kv, _ in rows if len(kv) <= _COMMENT_COLUMN - 2),
                default=0) + 2
    for section, rows in rows_by_section:
        lines += ["", f"# {section.description}", f"{section.name}:"]
        lines += [f"{kv.ljust(width)}{'' if len(kv) < width else '  '}# {comment}".rstrip() for kv, comment in rows]
    return "\n".join(lines) + "\n"


def render_config(cfg: Config) -> str:
    """YAML text of the effective config; each key line ends ``# [unit] description (from SRC)``."""
    groups: list[tuple[Section, list[tuple[str, str]]]] = []
    for name in cfg.sections():
        rows = []
        for dotted in cfg.keys():
            if not dotted.startswith(name + "."):
                continue
            p = cfg.param(dotted)
            kv = f"  {dotted.split('.', 1)[1]}: {_scalar(cfg.get(dotted))}"
            rows.append((kv, f"[{p.unit}] {p.description} (from {cfg.source(dotted)})"))
        section = SCHEMA.get(name) or Section(name, "", {})
        groups.append((section, rows))
    return _render(groups, ["# effective APREBot configuration (aprebot config show)"])


_DEFAULTS_HEADER = [
    "# APREBot controller configuration: every parameter the controller reads, with its unit.",
    "#",
    "# This file is loaded and validated at start: every key must be present here, and an",
    "# unknown key, a wrong type or an out-of-range value is refused with FILE:LINE:COL.",
    "# Do not edit it to tune a run; override instead, later layers winning:",
    "#   aprebot ... --config mine.yaml          # a partial file with only the keys you change",
    "#   aprebot ... --set threat.alpha=0.4      # one key, the value read as YAML",
    "# Each line reads `key: value  # [unit] description`; [-] means dimensionless.",
    "# Generated from the schema: `python -m aprebot.config` rewrites it.",
]

#: A wing's defaults file: (what it configures, who reads it, its extra).
_WINGS = {"sim.yaml": ("simulator", "the MuJoCo world", "sim"),
          "train.yaml": ("training", "`aprebot train`", "train")}
_WING_HEADER = [
    "# APREBot {title} configuration ({name}): the parameters only {reader} reads",
    "# (installed with the [{extra}] extra; a runtime-only install neither needs nor refuses them).",
    "#",
    "# Loaded after config/default.yaml and validated the same way; override with --config or",
    "# --set like any other key. Each line reads `key: value  # [unit] description`.",
    "# Generated from the schema: `python -m aprebot.config` rewrites it.",
]


def render_defaults(defaults: str = DEFAULTS_FILE) -> str:
    """The text of ``config/<defaults>`` generated from :data:`SCHEMA` and the declared defaults."""
    discover()
    groups = []
    for section in SCHEMA.values():
        keys = section.keys_in(defaults)
        if not keys:
            continue
        rows = [(f"  {k}: {_scalar(section.params[k].default)}",
                 f"[{section.params[k].unit}] {section.params[k].description}") for k in keys]
        note = section.notes.get(defaults, section.description)
        groups.append((Section(section.name, note, {}), rows))
    title, reader, extra = _WINGS.get(defaults, ("wing", "its wing", defaults.removesuffix(".yaml")))
    header = _DEFAULTS_HEADER if defaults == DEFAULTS_FILE else [
        h.format(name=defaults, title=title, reader=reader, extra=extra) for h in _WING_HEADER]
    return _render(groups, header)
